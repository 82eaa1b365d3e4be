"""Closed triangle meshes: which way they face.

The library's builders emit closed surfaces whose winding follows their
construction; `outward` flips them, where needed, so every normal points out of
the material (a positive volume), as renderers and the labeller expect.
"""

from __future__ import annotations

import numpy as np


def signed_volume(v: np.ndarray, f: np.ndarray) -> float:
    """Volume enclosed by faces `f` over vertices `v` (divergence theorem): negative when they face inwards."""
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def outward(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """The faces, reversed if they enclose a negative volume."""
    return f[:, ::-1] if signed_volume(v, f) < 0 else f
