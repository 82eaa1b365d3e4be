"""Vectors and colours as the fixed-length float tuples records keep them in.

Records that cross modules hold plain Python floats (hashable, JSON-ready, equal by value), not arrays.
`tuple(float(v) for v in a)` has no length a type checker can see and takes any length; these check it,
so a 4-vector where a direction belongs fails where it is made, and `tuple[float, float, float]` holds.
"""

from __future__ import annotations

from typing import Iterable, SupportsFloat


def vec2(values: Iterable[SupportsFloat]) -> tuple[float, float]:
    """(x, y) as Python floats; ValueError for any other length."""
    x, y = values
    return float(x), float(y)


def vec3(values: Iterable[SupportsFloat]) -> tuple[float, float, float]:
    """(x, y, z) as Python floats; ValueError for any other length."""
    x, y, z = values
    return float(x), float(y), float(z)


def vec4(values: Iterable[SupportsFloat]) -> tuple[float, float, float, float]:
    """(a, b, c, d) as Python floats (a quaternion, wxyz); ValueError for any other length."""
    a, b, c, d = values
    return float(a), float(b), float(c), float(d)
