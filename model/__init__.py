"""The robot model shared by the simulator (its plant, with true parameters) and the
controllers (their internal model, with perturbed parameters): one physics implementation.

- :mod:`powerbot.model.robot`: physical parameters, presets, identification from seed 000,
  kinematics and the Euler-Lagrange dynamics (pure, floats; no I/O).
- :mod:`powerbot.model.errors`: :class:`ModelError`, the root of this package's errors.

Imports: numpy and the standard library only.
"""
