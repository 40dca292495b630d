"""Unit conversions at the library's edges (CLI, figures, reports).

Everything inside neuromotor is SI (m, s, rad, N). Degrees and millimetres appear only where a
person reads or types numbers, and they are converted here.
"""

from __future__ import annotations

import math

__all__ = ["DEG", "MM", "deg_to_rad", "rad_to_deg", "m_to_mm", "mm_to_m"]

DEG = math.pi / 180.0
"""One degree in radians."""

MM = 1e-3
"""One millimetre in metres."""


def deg_to_rad(x):
    """Degrees to radians (works on floats, arrays and tensors)."""
    return x * DEG


def rad_to_deg(x):
    """Radians to degrees (works on floats, arrays and tensors)."""
    return x / DEG


def m_to_mm(x):
    """Metres to millimetres (works on floats, arrays and tensors)."""
    return x / MM


def mm_to_m(x):
    """Millimetres to metres (works on floats, arrays and tensors)."""
    return x * MM
