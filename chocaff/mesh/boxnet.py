"""Boxes and cartons: closed prisms with per-face UVs on an unfolded net, all graspable.

A box is its x-z outline (a rectangle, or a pentagon for gable-top cartons)
extruded along y. Each face keeps its own vertices so the UVs can follow the
net, and the whole box is graspable (CHOC-FORMAT.md section 3: boxes are closed).
Frame: metres, z up, origin at the centre of the base.
"""

from __future__ import annotations

import math

import numpy as np
import trimesh

from chocaff.core.classes import Affordance
from chocaff.mesh.catalogue import ContainerSpec
from chocaff.mesh.solid import outward

G = int(Affordance.GRASPABLE)


def box_mesh(s: ContainerSpec, max_edge: float = 0.03) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A closed prism: its x-z outline (rectangle, or a gable-top pentagon) extruded along y.

    Each face has its own vertices so UVs can follow an unfolded net (side strip
    below, front and back above), scaled uniformly so a texture keeps its aspect.
    Midpoint subdivision keeps faces small enough for per-face labelling.
    """
    w, d, h = s.param("w"), s.param("d"), s.param("h")
    roof = s.param("roof", 0.0) if s.shape == "gable" else 0.0
    outline = [(-w / 2, 0.0), (w / 2, 0.0), (w / 2, h)]
    if roof > 0:
        outline.append((0.0, h + roof))
    outline.append((-w / 2, h))
    poly = np.array(outline)
    n = len(poly)
    verts: list[np.ndarray] = []
    uvs: list[tuple[float, float]] = []
    faces: list[tuple[int, int, int]] = []

    def quad(p: list[np.ndarray], uv: list[tuple[float, float]]) -> None:
        base = len(verts)
        verts.extend(p)
        uvs.extend(uv)
        faces.extend([(base, base + 1, base + 2), (base, base + 2, base + 3)])

    # Side strip: edge i of the outline swept along y; u runs along the perimeter.
    u0 = 0.0
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        L = float(np.linalg.norm(b - a))
        pa0, pb0 = np.array([a[0], -d / 2, a[1]]), np.array([b[0], -d / 2, b[1]])
        pa1, pb1 = pa0 + [0, d, 0], pb0 + [0, d, 0]
        quad([pa0, pb0, pb1, pa1], [(u0, 0.0), (u0 + L, 0.0), (u0 + L, d), (u0, d)])
        u0 += L
    # Front (y = -d/2) and back (y = +d/2) caps, fan-triangulated (the outline is convex).
    top = h + roof
    for side, y, du in ((0, -d / 2, 0.0), (1, d / 2, w * 1.05)):
        base = len(verts)
        for x, z in poly:
            verts.append(np.array([x, y, z]))
            uvs.append((du + (x + w / 2 if side == 0 else w / 2 - x), d * 1.05 + z))
        for i in range(1, n - 1):
            faces.append((base, base + i, base + i + 1) if side == 1 else (base, base + i + 1, base + i))
    v = np.array(verts, dtype=np.float64)
    f = np.array(faces, dtype=np.int64)
    uv = np.array(uvs, dtype=np.float64)
    uv /= max(u0, 2.05 * w, d * 1.05 + top)
    f = outward(v, f)
    longest = float(np.max(np.linalg.norm(v[f[:, 1:]] - v[f[:, [0]]], axis=2)))
    levels = min(4, max(0, math.ceil(math.log2(longest / max_edge))))
    for _ in range(levels):
        v, f, attrs = trimesh.remesh.subdivide(v, f, vertex_attributes={"uv": uv})
        uv = attrs["uv"]
    return v, f, np.full(len(f), G, dtype=np.uint8), uv
