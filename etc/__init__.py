"""Shipped data of powerbot (package ``powerbot.etc``): robot parameter files, physics and
trajectory presets, the default daemon config. Edit the YAML files here; they reach the wheel
as package data and are found through ``powerbot.arcos.datafiles`` (never by path)."""
