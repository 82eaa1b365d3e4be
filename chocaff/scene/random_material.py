"""`render --materials random`: a per-frame material for every container, its scan texture ignored.

Why: domain randomisation. A detector trained on one mug's look learns the look; with `random` each
frame draws the held object's (and each other container's) material from the frame's own "material"
stream (`chocaff.scene.streams`), so turning it on moves no other draw. A draw picks one of `VARIANTS`
materials of the container's category (kind, colour and, for boxes, a printed or plain card), so a
worker's surface cache holds at most `VARIANTS` surfaces per container.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from chocaff.core.classes import Category

#: Materials a container may take in `random` mode (per category).
VARIANTS = 32
#: (kind, share of draws) per category: boxes are card; cups glaze, glass and plastic; stems mostly glass.
KINDS: dict[Category, tuple[tuple[str, float], ...]] = {
    Category.BOX: (("cardboard", 1.0),),
    Category.NONSTEM: (("ceramic", 0.4), ("glass", 0.3), ("plastic", 0.3)),
    Category.STEM: (("glass", 0.7), ("plastic", 0.2), ("metal", 0.1)),
}
BOX_PATTERNS = ("package", "package", "noise", "stripes", "label")


def variant_material(category: Category, variant: int) -> dict[str, Any]:
    """Material `variant` (0..VARIANTS-1) of a category: a pure function of both (the USD material dict layout)."""
    rng = np.random.default_rng(np.random.SeedSequence([int(category), int(variant) % VARIANTS, 0x3A7E]))
    kinds = KINDS[Category(category)]
    kind = kinds[int(rng.choice(len(kinds), p=[w for _, w in kinds]))][0]
    hue = rng.random()
    if kind == "glass":
        colour = [float(c) for c in np.clip(0.93 + 0.06 * rng.random(3), 0, 1)]
        return {"kind": "glass", "base_color": colour, "opacity": round(float(rng.uniform(0.12, 0.28)), 4),
                "roughness": 0.05, "metallic": 0.0, "ior": 1.5}
    if kind == "ceramic" and rng.random() < 0.5:  # white and cream glazes are the commonest
        colour = [float(c) for c in np.clip(0.9 + 0.08 * rng.random(3), 0, 1)]
    else:
        colour = _hsv(hue, rng.uniform(0.25, 0.85), rng.uniform(0.2, 0.9))
    out: dict[str, Any] = {"kind": kind, "base_color": colour, "opacity": 1.0,
                           "roughness": {"ceramic": 0.25, "plastic": 0.45, "metal": 0.3, "cardboard": 0.85}[kind],
                           "metallic": 1.0 if kind == "metal" else 0.0, "ior": 1.5}
    if kind == "cardboard":
        others = [_hsv((hue + rng.uniform(0.3, 0.7)) % 1.0, rng.uniform(0.4, 0.9), rng.uniform(0.3, 0.9)),
                  _hsv(rng.random(), rng.uniform(0.0, 0.5), rng.uniform(0.6, 1.0))]
        out["texture"] = {"pattern": BOX_PATTERNS[int(rng.integers(len(BOX_PATTERNS)))],
                          "seed": int(rng.integers(0, 2**31 - 1)), "colors": [colour, *others]}
    return out


def draw_material(rng: np.random.Generator, category: Category) -> dict[str, Any]:
    """One draw from the frame's material stream."""
    return variant_material(category, int(rng.integers(VARIANTS)))


def _hsv(h: float, s: float, v: float) -> list[float]:
    import colorsys

    return [round(float(c), 4) for c in colorsys.hsv_to_rgb(float(h), float(s), float(v))]
