"""The application: the ``powerbot`` entry point and its subcommands, the control daemon (the
composition root that wires a robot link, a controller, a velocity source and the field log),
its config, the JSON-lines field log, ``report`` and ``replay``.

Algorithms live in ``powerbot.control`` (references, controllers, safety gate, loop); this
package only composes and supervises them. Nothing outside ``app`` imports it.
"""
