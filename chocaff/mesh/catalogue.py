"""The catalogue of the 48 bundled containers: one parameter row per CHOC object id, and its material.

Why a table of parameters: CHOC's own meshes come from ShapeNet and cannot be
redistributed, so chocaff ships stand-ins built from these rows
(`chocaff.mesh.library.generate`). A row's shape decides its category (box and
gable: box, cup: nonstem, stem: stem); the ids agree with the CHOC-AFF splits of
`manifests/choc_aff.toml` (tests/test_library.py checks them against that file):
each held-out split has two containers of every category, and the 36 training
ids, in ascending order, cycle box, nonstem, stem (which makes 29 a nonstem, as
in CHOC).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from chocaff.core.classes import Category
from chocaff.core.vectors import vec3

#: The category each builder's shape makes.
SHAPE_CATEGORY: dict[str, Category] = {
    "box": Category.BOX, "gable": Category.BOX, "cup": Category.NONSTEM, "stem": Category.STEM,
}


@dataclass(frozen=True)
class ContainerSpec:
    """The parameters of one bundled container (lengths in metres).

    `params` is a sorted tuple of (name, value) pairs so the record stays frozen
    and hashable; `param(name)` reads one. `shape` selects the builder
    (box, gable, cup, stem); `kind` is the everyday type (mug, flute, ...).
    """

    object_id: int
    name: str
    category: Category
    kind: str
    shape: str
    params: tuple[tuple[str, float], ...]
    material_kind: str
    colour: tuple[float, float, float]
    opacity: float = 1.0
    pattern: str | None = None
    pattern_colours: tuple[tuple[float, float, float], ...] = ()

    def param(self, name: str, default: float | None = None) -> float:
        for k, v in self.params:
            if k == name:
                return v
        if default is None:
            raise KeyError(f"{self.name}: no parameter {name!r}")
        return default

    @property
    def has_handle(self) -> bool:
        return self.param("handle", 0.0) > 0

    @property
    def wall_thickness(self) -> float | None:
        """Designed wall thickness of open containers (None for boxes)."""
        return None if self.shape in ("box", "gable") else self.param("t")

    def material(self) -> dict[str, Any]:
        """The material dict of INTERFACES.md (a fresh dict: callers may mutate it)."""
        base = _MATERIAL_BASE[self.material_kind]
        out: dict[str, Any] = {
            "kind": self.material_kind,
            "base_color": [round(c, 4) for c in self.colour],
            "opacity": round(self.opacity, 4),
            "roughness": base["roughness"],
            "metallic": base["metallic"],
            "ior": base["ior"],
        }
        if self.pattern is not None:
            out["texture"] = {
                "pattern": self.pattern,
                "seed": 1000 + self.object_id,
                "colors": [[round(c, 4) for c in col] for col in (self.colour, *self.pattern_colours)],
            }
        return out


_MATERIAL_BASE: dict[str, dict[str, float]] = {
    "glass": {"roughness": 0.05, "metallic": 0.0, "ior": 1.5},
    "ceramic": {"roughness": 0.25, "metallic": 0.0, "ior": 1.5},
    "plastic": {"roughness": 0.45, "metallic": 0.0, "ior": 1.46},
    "metal": {"roughness": 0.3, "metallic": 1.0, "ior": 1.5},
    "cardboard": {"roughness": 0.85, "metallic": 0.0, "ior": 1.5},
}

#: Procedural texture patterns used on cardboard, as chocaff.scene.materials draws them: colours are
#: [base, pattern, band]; "noise" is plain card fibre, "label" a printed band, "package" a grocery package's
#: whole print on every face (chocaff.scene.printed: title band, product picture, logo, small print, bar code).
TEXTURE_PATTERNS: tuple[str, ...] = ("stripes", "checker", "dots", "label", "noise", "package")


def file_name(spec: ContainerSpec) -> str:
    """Bundled file name, `<id:04d>_<name>.usdc`."""
    return f"{spec.object_id:04d}_{spec.name}.usdc"

# ---------------------------------------------------------------------- spec table


def _p(**kw: float) -> tuple[tuple[str, float], ...]:
    return tuple(sorted((k, float(v)) for k, v in kw.items()))


def _hex(s: str) -> tuple[float, float, float]:
    s = s.lstrip("#")
    return vec3(round(int(s[i : i + 2], 16) / 255.0, 4) for i in (0, 2, 4))


# Rows: id -> (kind, shape, params, material kind, colour, opacity, pattern, pattern colours).
# Box params: w (x), d (y), h (z, body), roof (gable rise). Cup params: h, rb, rt (outer radii at
# bottom and rim), t (wall), b (base thickness), bulge, flare, foot (foot-ring recess), handle
# (1/0), hlo/hhi (handle ends as height fractions), hreach, ha/hb (tube semi-axes).
# Stem params: fr, ft, frise (foot radius, edge thickness, rise to the stem), sr, sh (stem radius,
# visible stem height), knob (radius of a knop on the stem), bowl (0 ellipse: wine, flute, goblet;
# 1 cone: martini; 2 half ellipse: coupe), A, B (cavity semi-axes: radial, vertical), cut (rim
# height above the ellipse's widest point as a fraction of B: > 0 narrows the rim, a tulip), t.
_ROWS: dict[int, tuple] = {
    # ---- boxes (closed, all graspable; cardboard with a procedural print)
    4: ("cereal box", "box", _p(w=0.150, d=0.055, h=0.200), "cardboard", "#f2c12e", 1.0, "package", ("#c8102e", "#ffffff")),
    21: ("shoe box", "box", _p(w=0.200, d=0.120, h=0.090), "cardboard", "#c49a6c", 1.0, "noise", ("#8a6a45", "#e0c9a6")),
    10: ("tea box", "box", _p(w=0.075, d=0.075, h=0.120), "cardboard", "#2f6b3a", 1.0, "package", ("#e9d8a6", "#1d3b22")),
    32: ("milk carton", "gable", _p(w=0.070, d=0.070, h=0.160, roof=0.025), "cardboard", "#f4f4f0", 1.0, "package", ("#2a5db0", "#9ac1e8")),
    0: ("cereal box", "box", _p(w=0.140, d=0.050, h=0.190), "cardboard", "#1f5fa8", 1.0, "package", ("#f4d03f", "#e03c31")),
    6: ("tea box", "box", _p(w=0.070, d=0.070, h=0.110), "cardboard", "#7b2d43", 1.0, "package", ("#f0d9b5", "#4a1a28")),
    9: ("shoe box", "box", _p(w=0.180, d=0.110, h=0.080), "cardboard", "#3e4a5c", 1.0, "stripes", ("#e85d2a", "#2b3440")),
    14: ("juice carton", "box", _p(w=0.095, d=0.060, h=0.190), "cardboard", "#f39c12", 1.0, "package", ("#27ae60", "#fdebd0")),
    17: ("cereal box", "box", _p(w=0.130, d=0.045, h=0.180), "cardboard", "#e8e0c8", 1.0, "package", ("#6b8e23", "#8b4513")),
    20: ("milk carton", "gable", _p(w=0.060, d=0.060, h=0.130, roof=0.020), "cardboard", "#fdfefe", 1.0, "package", ("#c0392b", "#1f4e9c")),
    25: ("tea box", "box", _p(w=0.120, d=0.065, h=0.070), "cardboard", "#1b3a5c", 1.0, "package", ("#d4af37", "#f4efe1")),
    28: ("shoe box", "box", _p(w=0.210, d=0.130, h=0.100), "cardboard", "#b9a37e", 1.0, "noise", ("#6e5a3c", "#d7c8a9")),
    31: ("juice carton", "box", _p(w=0.070, d=0.045, h=0.120), "cardboard", "#f7d038", 1.0, "package", ("#2e8b57", "#ffffff")),
    36: ("cereal box", "box", _p(w=0.160, d=0.060, h=0.195), "cardboard", "#c0392b", 1.0, "package", ("#f5e6c8", "#f1c40f")),
    40: ("juice carton", "box", _p(w=0.090, d=0.090, h=0.150), "cardboard", "#6c1d45", 1.0, "package", ("#f5eef8", "#2e7d32")),
    43: ("milk carton", "gable", _p(w=0.075, d=0.075, h=0.190, roof=0.030), "cardboard", "#eaf2f8", 1.0, "package", ("#2874a6", "#f2f2f2")),
    # ---- nonstem: cups, mugs (with handles), tumblers, tapered glasses
    29: ("cup", "cup", _p(h=0.1185, rb=0.0265, rt=0.033, t=0.0015, b=0.004), "glass", "#f2f4f4", 0.25, None, ()),
    1: ("mug", "cup", _p(h=0.095, rb=0.041, rt=0.041, t=0.003, b=0.008, foot=0.002, handle=1, hlo=0.22, hhi=0.80, hreach=0.030, ha=0.007, hb=0.0045), "ceramic", "#f7f9f9", 1.0, None, ()),
    46: ("tapered glass", "cup", _p(h=0.150, rb=0.030, rt=0.043, t=0.0025, b=0.010), "glass", "#eef6f5", 0.18, None, ()),
    37: ("mug", "cup", _p(h=0.100, rb=0.035, rt=0.045, t=0.003, b=0.008, foot=0.002, handle=1, hlo=0.25, hhi=0.82, hreach=0.032, ha=0.0075, hb=0.0045), "ceramic", "#f5f2eb", 1.0, None, ()),
    45: ("tumbler", "cup", _p(h=0.100, rb=0.034, rt=0.036, t=0.002, b=0.012), "glass", "#f4f6f7", 0.15, None, ()),
    3: ("mug", "cup", _p(h=0.120, rb=0.038, rt=0.038, t=0.003, b=0.009, foot=0.002, handle=1, hlo=0.20, hhi=0.78, hreach=0.034, ha=0.007, hb=0.005), "ceramic", "#c0392b", 1.0, None, ()),
    7: ("cup", "cup", _p(h=0.095, rb=0.029, rt=0.040, t=0.0012, b=0.003), "plastic", "#e74c3c", 1.0, None, ()),
    12: ("tumbler", "cup", _p(h=0.085, rb=0.041, rt=0.042, t=0.0025, b=0.015), "glass", "#fbfcfc", 0.2, None, ()),
    15: ("mug", "cup", _p(h=0.100, rb=0.036, rt=0.039, t=0.003, b=0.008, bulge=0.006, foot=0.002, handle=1, hlo=0.25, hhi=0.78, hreach=0.030, ha=0.0065, hb=0.0045), "ceramic", "#3d5a45", 1.0, None, ()),
    18: ("tapered glass", "cup", _p(h=0.170, rb=0.028, rt=0.040, t=0.002, b=0.009, flare=1.8), "glass", "#f0f3f4", 0.22, None, ()),
    22: ("tumbler", "cup", _p(h=0.150, rb=0.032, rt=0.033, t=0.002, b=0.010), "glass", "#f3f6f6", 0.16, None, ()),
    26: ("cup", "cup", _p(h=0.130, rb=0.027, rt=0.041, t=0.0012, b=0.003), "plastic", "#f2efe8", 1.0, None, ()),
    34: ("mug", "cup", _p(h=0.070, rb=0.028, rt=0.046, t=0.0025, b=0.006, flare=0.6, foot=0.0015, handle=1, hlo=0.30, hhi=0.80, hreach=0.024, ha=0.0055, hb=0.0035), "ceramic", "#f8f8f6", 1.0, None, ()),
    38: ("tapered glass", "cup", _p(h=0.120, rb=0.030, rt=0.047, t=0.0015, b=0.004), "plastic", "#2e2e30", 1.0, None, ()),
    41: ("mug", "cup", _p(h=0.130, rb=0.045, rt=0.044, t=0.003, b=0.010, foot=0.0025, handle=1, hlo=0.18, hhi=0.82, hreach=0.036, ha=0.008, hb=0.005), "ceramic", "#6e2c00", 1.0, None, ()),
    44: ("cup", "cup", _p(h=0.092, rb=0.040, rt=0.043, t=0.0025, b=0.007, flare=0.7), "ceramic", "#d5dbdb", 1.0, None, ()),
    # ---- stem: wine glasses, flutes, goblets, cocktail glasses
    33: ("wine glass", "stem", _p(fr=0.036, ft=0.003, frise=0.006, sr=0.0035, sh=0.080, bowl=0, A=0.043, B=0.070, cut=0.55, t=0.0015), "glass", "#f8f9f9", 0.15, None, ()),
    23: ("cocktail glass", "stem", _p(fr=0.038, ft=0.003, frise=0.006, sr=0.0035, sh=0.085, bowl=1, A=0.058, B=0.070, t=0.0018), "glass", "#f4f6f6", 0.18, None, ()),
    11: ("flute", "stem", _p(fr=0.034, ft=0.003, frise=0.005, sr=0.003, sh=0.075, bowl=0, A=0.030, B=0.080, cut=0.60, t=0.0012), "glass", "#fdfefe", 0.12, None, ()),
    2: ("goblet", "stem", _p(fr=0.040, ft=0.004, frise=0.008, sr=0.006, sh=0.050, knob=0.010, bowl=0, A=0.046, B=0.055, cut=0.15, t=0.0025), "metal", "#b7950b", 1.0, None, ()),
    5: ("cocktail glass", "stem", _p(fr=0.040, ft=0.003, frise=0.006, sr=0.0035, sh=0.090, bowl=1, A=0.062, B=0.068, t=0.0018), "glass", "#f5f7f7", 0.16, None, ()),
    8: ("wine glass", "stem", _p(fr=0.038, ft=0.003, frise=0.006, sr=0.0035, sh=0.085, bowl=0, A=0.047, B=0.072, cut=0.50, t=0.0015), "glass", "#fdedec", 0.2, None, ()),
    13: ("flute", "stem", _p(fr=0.035, ft=0.003, frise=0.005, sr=0.003, sh=0.070, bowl=0, A=0.032, B=0.075, cut=0.55, t=0.0012), "glass", "#fef9e7", 0.14, None, ()),
    16: ("goblet", "stem", _p(fr=0.042, ft=0.004, frise=0.008, sr=0.0055, sh=0.045, knob=0.009, bowl=0, A=0.048, B=0.050, cut=0.10, t=0.0025), "glass", "#ebf5fb", 0.28, None, ()),
    19: ("wine glass", "stem", _p(fr=0.040, ft=0.003, frise=0.006, sr=0.004, sh=0.075, bowl=0, A=0.049, B=0.078, cut=0.45, t=0.0016), "glass", "#f5eef8", 0.16, None, ()),
    24: ("cocktail glass", "stem", _p(fr=0.037, ft=0.003, frise=0.006, sr=0.0035, sh=0.080, bowl=2, A=0.055, B=0.040, t=0.0018), "glass", "#f2f3f4", 0.2, None, ()),
    27: ("goblet", "stem", _p(fr=0.038, ft=0.005, frise=0.008, sr=0.0065, sh=0.040, knob=0.011, bowl=0, A=0.044, B=0.052, cut=0.20, t=0.003), "glass", "#f4f6f6", 0.2, None, ()),
    30: ("flute", "stem", _p(fr=0.033, ft=0.003, frise=0.005, sr=0.003, sh=0.065, bowl=0, A=0.029, B=0.085, cut=0.60, t=0.0015), "glass", "#fdfbf2", 0.14, None, ()),
    35: ("wine glass", "stem", _p(fr=0.037, ft=0.003, frise=0.006, sr=0.0035, sh=0.078, bowl=0, A=0.040, B=0.068, cut=0.60, t=0.0015), "glass", "#e8f8f5", 0.1, None, ()),
    39: ("cocktail glass", "stem", _p(fr=0.036, ft=0.003, frise=0.006, sr=0.0035, sh=0.075, bowl=1, A=0.055, B=0.062, t=0.002), "plastic", "#dfe4e6", 1.0, None, ()),
    42: ("goblet", "stem", _p(fr=0.041, ft=0.004, frise=0.007, sr=0.0055, sh=0.050, knob=0.0095, bowl=0, A=0.045, B=0.056, cut=0.25, t=0.0025), "metal", "#aab7b8", 1.0, None, ()),
    47: ("wine glass", "stem", _p(fr=0.035, ft=0.0035, frise=0.005, sr=0.0045, sh=0.070, bowl=0, A=0.042, B=0.065, cut=0.50, t=0.002), "plastic", "#e6e1da", 1.0, None, ()),
}


def _build_specs() -> tuple[ContainerSpec, ...]:
    specs = []
    counters: dict[str, int] = {}
    for oid in range(48):
        kind, shape, params, mkind, colour, opacity, pattern, pcols = _ROWS[oid]
        counters[kind] = counters.get(kind, 0) + 1
        name = f"{kind.replace(' ', '_')}_{counters[kind]}"
        spec = ContainerSpec(
            object_id=oid,
            name=name,
            category=SHAPE_CATEGORY[shape],
            kind=kind,
            shape=shape,
            params=params,
            material_kind=mkind,
            colour=_hex(colour),
            opacity=float(opacity),
            pattern=pattern,
            pattern_colours=tuple(_hex(c) for c in pcols),
        )
        specs.append(spec)
    return tuple(specs)


SPECS: tuple[ContainerSpec, ...] = _build_specs()


def spec(object_id: int) -> ContainerSpec:
    """The spec of one bundled object; ValueError for an id outside 0..47."""
    if not isinstance(object_id, (int, np.integer)) or not 0 <= int(object_id) < len(SPECS):
        raise ValueError(f"no bundled container with id {object_id!r} (ids are 0..{len(SPECS) - 1})")
    return SPECS[int(object_id)]
