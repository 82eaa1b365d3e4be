"""Printed packages: the label art of a cereal box, a tea box or a carton, drawn procedurally (pattern "package").

Why: a plain or striped box reads as a toy; a grocery package has a title band, a product picture, a
logo, lines of small print and a bar code, and each face shows its whole print once (not a wallpaper
tile). `package_layers` draws that layout as colour indices (the caller colours them: base, picture,
band, white, ink) with a shade for the card's fibres; `face_fitted_uv` maps each face of a box onto the
whole image, upright as a person reading the face would see it. Deterministic in the seed.
"""

from __future__ import annotations

import functools

import numpy as np
import trimesh

#: Colour indices of a package print (the caller's colour table): 0 base, 1 picture, 2 band, 3 white, 4 ink.
BASE, PICTURE, BAND, WHITE, INK = range(5)
PACKAGE_SIZE = 512


@functools.lru_cache(maxsize=64)
def package_layers(seed: int, size: int = PACKAGE_SIZE) -> tuple[np.ndarray, np.ndarray]:
    """(shade (size, size) around 1, colour index (size, size) uint8) of one package print, row 0 at the top."""
    rng = np.random.default_rng(int(seed) + 7919)
    yy, xx = (np.mgrid[0:size, 0:size] + 0.5) / size  # yy: 0 at the top of the face
    idx = np.full((size, size), BASE, np.uint8)
    # a title band near the top with letter blocks, and a thin rule under it
    top = rng.uniform(0.06, 0.12)
    band = (yy > top) & (yy < top + rng.uniform(0.16, 0.22))
    idx[band] = BAND
    letters = int(rng.integers(5, 10))
    x0, x1 = 0.12, 0.88
    edges = np.sort(rng.uniform(x0, x1, letters * 2)).reshape(-1, 2)
    b0, b1 = top + 0.04, top + 0.13
    for a, b in edges:
        idx[(xx > a) & (xx < b) & (yy > b0) & (yy < b1)] = WHITE if rng.random() < 0.8 else INK
    idx[(yy > top + 0.225) & (yy < top + 0.235) & (xx > 0.1) & (xx < 0.9)] = INK
    # the product picture: a bowl, a cup, a fruit: an ellipse with a highlight, on a lighter plate
    cx, cy = rng.uniform(0.42, 0.58), rng.uniform(0.52, 0.6)
    rx, ry = rng.uniform(0.24, 0.32), rng.uniform(0.14, 0.2)
    plate = ((xx - cx) / (rx * 1.25)) ** 2 + ((yy - cy) / (ry * 1.35)) ** 2 < 1.0
    idx[plate] = WHITE
    food = ((xx - cx) / rx) ** 2 + ((yy - cy) / ry) ** 2 < 1.0
    idx[food] = PICTURE
    for _ in range(int(rng.integers(4, 9))):  # pieces on it
        px, py = cx + rng.uniform(-0.7, 0.7) * rx, cy + rng.uniform(-0.6, 0.3) * ry
        r = rng.uniform(0.02, 0.045)
        idx[((xx - px) ** 2 + (yy - py) ** 2 < r * r) & food] = BAND
    # a round logo in a top corner
    lx = 0.14 if rng.random() < 0.5 else 0.86
    idx[(xx - lx) ** 2 + (yy - (top + 0.11)) ** 2 < 0.065 ** 2] = PICTURE
    idx[(xx - lx) ** 2 + (yy - (top + 0.11)) ** 2 < 0.04 ** 2] = WHITE
    # small print: lines of words at the bottom, and a bar code
    for k in range(int(rng.integers(3, 6))):
        y = 0.8 + 0.03 * k
        words = np.cumsum(rng.uniform(0.03, 0.09, 12))
        for a, b in zip(words[:-1:2], words[1::2]):
            if 0.1 + b < 0.62:
                idx[(xx > 0.1 + a) & (xx < 0.1 + b) & (yy > y) & (yy < y + 0.012)] = INK
    bars = rng.random(48) < 0.5
    col = np.clip(((xx - 0.68) / 0.22 * 48).astype(int), 0, 47)
    idx[(xx > 0.68) & (xx < 0.9) & (yy > 0.8) & (yy < 0.92) & bars[col]] = INK
    idx[(xx > 0.68) & (xx < 0.9) & (yy > 0.8) & (yy < 0.92) & ~bars[col]] = WHITE
    # shade: a soft light falling across the print and a little card fibre
    from scipy.ndimage import gaussian_filter

    fibre = gaussian_filter(rng.normal(0.0, 1.0, (size, size)), sigma=(0.7, 3.0), mode="wrap")
    shade = 1.0 + 0.03 * fibre / max(float(fibre.std()), 1e-9) - 0.04 * (yy - 0.5)
    shade.setflags(write=False)
    idx.setflags(write=False)
    return shade, idx


def face_fitted_uv(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Unmerged copy of `mesh` whose every face (grouped by its dominant axis) spans the whole texture, upright
    for a reader facing it: u along the reader's right, v up (z up for the sides; +y up for the top)."""
    m = mesh.copy()
    m.unmerge_vertices()
    v = np.asarray(m.vertices, dtype=np.float64)
    normals = np.asarray(m.face_normals)
    axis = np.abs(normals).argmax(axis=1)
    sign = np.sign(normals[np.arange(len(normals)), axis])
    uv = np.zeros((len(v), 2))
    for ax in range(3):
        for s in (-1.0, 1.0):
            sel = (axis == ax) & (sign == s)
            if not sel.any():
                continue
            n = np.zeros(3)
            n[ax] = s
            up = np.array([0.0, 1.0, 0.0]) if ax == 2 else np.array([0.0, 0.0, 1.0])
            right = np.cross(up, n)
            corners = m.faces[sel].ravel()
            a, b = v @ right, v @ up  # the whole box's range: one face spans the image
            uv[corners, 0] = (a[corners] - a.min()) / max(np.ptp(a), 1e-12)
            uv[corners, 1] = (b[corners] - b.min()) / max(np.ptp(b), 1e-12)
    m.visual = trimesh.visual.TextureVisuals(uv=uv)
    return m
