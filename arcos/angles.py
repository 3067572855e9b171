"""Angles: the one wrapping function of the project.

Convention: an angle is wrapped to the half-open interval (-pi, pi], as ARIA's
``ArMath::fixAngle`` does in degrees ((-180, 180]); -pi itself maps to +pi. Every package
(``arcos``, ``sim``, ``observer``, ``control``) uses this function, so a heading, a heading
error and a reference angle never disagree at the seam.

Imports: stdlib only (a pure module: every package, ``observer`` included, may import it).
"""

from __future__ import annotations

import math

__all__ = ["wrap_angle"]


def wrap_angle(a_rad: float) -> float:
    """``a_rad`` wrapped to (-pi, pi] (exact: ``math.remainder`` by 2 pi).

    Raises:
        ValueError: ``a_rad`` is infinite (NaN stays NaN).
    """
    w = math.remainder(a_rad, math.tau)
    return math.pi if w == -math.pi else w
