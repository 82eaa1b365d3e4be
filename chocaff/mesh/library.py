"""The bundled container library: 48 procedurally built containers with construction labels.

Why procedural: CHOC's own meshes come from ShapeNet and cannot be redistributed,
so chocaff ships stand-ins built from parameters in this file. Every mesh is a
pure function of its spec (no randomness at all), so `chocaff build-library`
rewrites byte-identical files and the tests can regenerate the ground truth.

Construction: cups and glasses are surfaces of revolution of one closed 2D
profile (underside, outer wall, rounded rim, inner wall, inner bottom), so they
are watertight with walls of a known thickness; the profile segment a face comes
from gives its ground-truth label. The rim is graspable (CHOC-FORMAT.md section 3:
a hand touches it), so the boundary is its inner edge: see `rim_boundary` for the
exact rule (cap segments whose material-outward normal is within 45 degrees of
the opening's axis are rim). From there the cavity, down the inner wall to the
inner bottom, is `contain`; the rest (rim, outer wall, underside, foot, stem,
handle) is `graspable`. Mug handles are a closed swept tube whose flat ends sit inside the
3 mm wall (a second watertight component, nothing pokes into the cavity).
Boxes are closed prisms (rectangle, or a pentagon for gable-top cartons) with
per-face UVs on an unfolded net, all graspable.

Frame: metres, z up, origin at the centre of the base (on the axis of
revolution; mug handles stick out along +x). Object ids and categories agree
with the CHOC-AFF splits (CHOC-FORMAT.md section 3); the 36 training ids, in
ascending order, cycle box, nonstem, stem (which makes 29 a nonstem, as in CHOC).
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import trimesh

from chocaff.core.classes import Affordance, Category
from chocaff.mesh.labelled import LabelledMesh

#: Bumped whenever a change to this file changes any generated mesh.
LIBRARY_VERSION = 2  # 2: the whole rim is graspable (labels only; meshes unchanged)

#: Angular sections of every surface of revolution (0.3% radial chord error).
SECTIONS = 40

#: Vertex coordinates are rounded to this many decimals (metres): hides last-ulp
#: differences of trigonometric functions between CPUs, so files are byte-identical.
_DECIMALS = 8

G = int(Affordance.GRASPABLE)
C = int(Affordance.CONTAIN)

# --------------------------------------------------------------------------- ids

VALIDATION_IDS: dict[Category, tuple[int, ...]] = {
    Category.BOX: (4, 21),
    Category.STEM: (33, 23),
    Category.NONSTEM: (1, 46),
}
TEST_INSTANCE_IDS: dict[Category, tuple[int, ...]] = {
    Category.BOX: (10, 32),
    Category.STEM: (11, 2),
    Category.NONSTEM: (37, 45),
}
_HELD_OUT = {i for d in (VALIDATION_IDS, TEST_INSTANCE_IDS) for ids in d.values() for i in ids}
TRAINING_IDS: tuple[int, ...] = tuple(i for i in range(48) if i not in _HELD_OUT)
_CYCLE = (Category.BOX, Category.NONSTEM, Category.STEM)


def _category_table() -> dict[int, Category]:
    table = {i: cat for d in (VALIDATION_IDS, TEST_INSTANCE_IDS) for cat, ids in d.items() for i in ids}
    for k, i in enumerate(TRAINING_IDS):
        table[i] = _CYCLE[k % 3]
    return table


CATEGORY_BY_ID: dict[int, Category] = _category_table()


# ------------------------------------------------------------------------- records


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


@dataclass(frozen=True)
class GeneratedContainer:
    """One generated container: its mesh and the labels implied by its construction."""

    spec: ContainerSpec
    mesh: trimesh.Trimesh
    truth_labels: np.ndarray  # (n_faces,) uint8 in {1, 2}
    material: dict[str, Any]

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def file_name(self) -> str:
        return file_name(self.spec)

    def extents(self) -> tuple[float, float, float]:
        """(width x, depth y, height z) of the bounding box, metres."""
        e = self.mesh.vertices.max(axis=0) - self.mesh.vertices.min(axis=0)
        return float(e[0]), float(e[1]), float(e[2])

    def mesh_sha256(self) -> str:
        return mesh_sha256(self.mesh)

    def to_labelled_mesh(self, labels: np.ndarray | None = None) -> LabelledMesh:
        """As a LabelledMesh (construction labels unless `labels` is given), material in meta."""
        return LabelledMesh(
            mesh=self.mesh,
            labels=self.truth_labels if labels is None else labels,
            category=self.spec.category,
            object_id=self.spec.object_id,
            name=self.spec.name,
            meta={"material": dict(self.material)},
        )


_MATERIAL_BASE: dict[str, dict[str, float]] = {
    "glass": {"roughness": 0.05, "metallic": 0.0, "ior": 1.5},
    "ceramic": {"roughness": 0.25, "metallic": 0.0, "ior": 1.5},
    "plastic": {"roughness": 0.45, "metallic": 0.0, "ior": 1.46},
    "metal": {"roughness": 0.3, "metallic": 1.0, "ior": 1.5},
    "cardboard": {"roughness": 0.85, "metallic": 0.0, "ior": 1.5},
}

#: Procedural texture patterns used on cardboard, as renderers/rgb_renderer.py draws them:
#: colours are [base, pattern, band]; "noise" is plain card fibre, "label" a printed band.
TEXTURE_PATTERNS: tuple[str, ...] = ("stripes", "checker", "dots", "label", "noise")


def file_name(spec: ContainerSpec) -> str:
    """Bundled file name, `<id:04d>_<name>.usdc`."""
    return f"{spec.object_id:04d}_{spec.name}.usdc"


def mesh_sha256(mesh: trimesh.Trimesh) -> str:
    """sha256 of the mesh bytes: float64 vertices then int64 faces, little-endian, C order."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype="<f8").tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype="<i8").tobytes())
    return h.hexdigest()


# ---------------------------------------------------------------------- spec table


def _p(**kw: float) -> tuple[tuple[str, float], ...]:
    return tuple(sorted((k, float(v)) for k, v in kw.items()))


def _hex(s: str) -> tuple[float, float, float]:
    s = s.lstrip("#")
    return tuple(round(int(s[i : i + 2], 16) / 255.0, 4) for i in (0, 2, 4))  # type: ignore[return-value]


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
    4: ("cereal box", "box", _p(w=0.150, d=0.055, h=0.200), "cardboard", "#d8a23a", 1.0, "stripes", ("#b52a1c", "#f2e8cf")),
    21: ("shoe box", "box", _p(w=0.200, d=0.120, h=0.090), "cardboard", "#c49a6c", 1.0, "noise", ("#8a6a45", "#e0c9a6")),
    10: ("tea box", "box", _p(w=0.075, d=0.075, h=0.120), "cardboard", "#2f6b3a", 1.0, "dots", ("#e9d8a6", "#1d3b22")),
    32: ("milk carton", "gable", _p(w=0.070, d=0.070, h=0.160, roof=0.025), "cardboard", "#f4f4f0", 1.0, "checker", ("#2a5db0", "#ffffff")),
    0: ("cereal box", "box", _p(w=0.140, d=0.050, h=0.190), "cardboard", "#e3c44b", 1.0, "label", ("#c0392b", "#f9e79f")),
    6: ("tea box", "box", _p(w=0.070, d=0.070, h=0.110), "cardboard", "#7b2d43", 1.0, "stripes", ("#f0d9b5", "#4a1a28")),
    9: ("shoe box", "box", _p(w=0.180, d=0.110, h=0.080), "cardboard", "#3e4a5c", 1.0, "stripes", ("#e85d2a", "#2b3440")),
    14: ("juice carton", "box", _p(w=0.095, d=0.060, h=0.190), "cardboard", "#f39c12", 1.0, "label", ("#27ae60", "#fdebd0")),
    17: ("cereal box", "box", _p(w=0.130, d=0.045, h=0.180), "cardboard", "#5dade2", 1.0, "label", ("#1b4f72", "#d6eaf8")),
    20: ("milk carton", "gable", _p(w=0.060, d=0.060, h=0.130, roof=0.020), "cardboard", "#fdfefe", 1.0, "stripes", ("#c0392b", "#fdfefe")),
    25: ("tea box", "box", _p(w=0.120, d=0.065, h=0.070), "cardboard", "#a93226", 1.0, "checker", ("#f5cba7", "#641e16")),
    28: ("shoe box", "box", _p(w=0.210, d=0.130, h=0.100), "cardboard", "#b9a37e", 1.0, "noise", ("#6e5a3c", "#d7c8a9")),
    31: ("juice carton", "box", _p(w=0.070, d=0.045, h=0.120), "cardboard", "#82e0aa", 1.0, "stripes", ("#f4d03f", "#196f3d")),
    36: ("cereal box", "box", _p(w=0.160, d=0.060, h=0.195), "cardboard", "#e74c3c", 1.0, "dots", ("#f7dc6f", "#78281f")),
    40: ("juice carton", "box", _p(w=0.090, d=0.090, h=0.150), "cardboard", "#8e44ad", 1.0, "noise", ("#f5eef8", "#4a235a")),
    43: ("milk carton", "gable", _p(w=0.075, d=0.075, h=0.190, roof=0.030), "cardboard", "#eaf2f8", 1.0, "label", ("#2874a6", "#eaf2f8")),
    # ---- nonstem: cups, mugs (with handles), tumblers, tapered glasses
    29: ("cup", "cup", _p(h=0.1185, rb=0.0265, rt=0.033, t=0.0015, b=0.004), "glass", "#f2f4f4", 0.25, None, ()),
    1: ("mug", "cup", _p(h=0.095, rb=0.041, rt=0.041, t=0.003, b=0.008, foot=0.002, handle=1, hlo=0.22, hhi=0.80, hreach=0.030, ha=0.007, hb=0.0045), "ceramic", "#f7f9f9", 1.0, None, ()),
    46: ("tapered glass", "cup", _p(h=0.150, rb=0.030, rt=0.043, t=0.0025, b=0.010), "glass", "#eef6f5", 0.18, None, ()),
    37: ("mug", "cup", _p(h=0.100, rb=0.035, rt=0.045, t=0.003, b=0.008, foot=0.002, handle=1, hlo=0.25, hhi=0.82, hreach=0.032, ha=0.0075, hb=0.0045), "ceramic", "#1f618d", 1.0, None, ()),
    45: ("tumbler", "cup", _p(h=0.100, rb=0.034, rt=0.036, t=0.002, b=0.012), "glass", "#f4f6f7", 0.15, None, ()),
    3: ("mug", "cup", _p(h=0.120, rb=0.038, rt=0.038, t=0.003, b=0.009, foot=0.002, handle=1, hlo=0.20, hhi=0.78, hreach=0.034, ha=0.007, hb=0.005), "ceramic", "#c0392b", 1.0, None, ()),
    7: ("cup", "cup", _p(h=0.095, rb=0.029, rt=0.040, t=0.0012, b=0.003), "plastic", "#e74c3c", 1.0, None, ()),
    12: ("tumbler", "cup", _p(h=0.085, rb=0.041, rt=0.042, t=0.0025, b=0.015), "glass", "#fbfcfc", 0.2, None, ()),
    15: ("mug", "cup", _p(h=0.100, rb=0.036, rt=0.039, t=0.003, b=0.008, bulge=0.006, foot=0.002, handle=1, hlo=0.25, hhi=0.78, hreach=0.030, ha=0.0065, hb=0.0045), "ceramic", "#27ae60", 1.0, None, ()),
    18: ("tapered glass", "cup", _p(h=0.170, rb=0.028, rt=0.040, t=0.002, b=0.009, flare=1.8), "glass", "#f0f3f4", 0.22, None, ()),
    22: ("tumbler", "cup", _p(h=0.150, rb=0.032, rt=0.033, t=0.002, b=0.010), "plastic", "#5499c7", 1.0, None, ()),
    26: ("cup", "cup", _p(h=0.130, rb=0.027, rt=0.041, t=0.0012, b=0.003), "plastic", "#f5f5dc", 1.0, None, ()),
    34: ("mug", "cup", _p(h=0.070, rb=0.028, rt=0.046, t=0.0025, b=0.006, flare=0.6, foot=0.0015, handle=1, hlo=0.30, hhi=0.80, hreach=0.024, ha=0.0055, hb=0.0035), "ceramic", "#f9e79f", 1.0, None, ()),
    38: ("tapered glass", "cup", _p(h=0.120, rb=0.030, rt=0.047, t=0.0015, b=0.004), "plastic", "#cb4335", 1.0, None, ()),
    41: ("mug", "cup", _p(h=0.130, rb=0.045, rt=0.044, t=0.003, b=0.010, foot=0.0025, handle=1, hlo=0.18, hhi=0.82, hreach=0.036, ha=0.008, hb=0.005), "ceramic", "#6e2c00", 1.0, None, ()),
    44: ("cup", "cup", _p(h=0.092, rb=0.040, rt=0.043, t=0.0025, b=0.007, flare=0.7), "ceramic", "#d5dbdb", 1.0, None, ()),
    # ---- stem: wine glasses, flutes, goblets, cocktail glasses
    33: ("wine glass", "stem", _p(fr=0.036, ft=0.003, frise=0.006, sr=0.0035, sh=0.080, bowl=0, A=0.043, B=0.070, cut=0.55, t=0.0015), "glass", "#f8f9f9", 0.15, None, ()),
    23: ("cocktail glass", "stem", _p(fr=0.038, ft=0.003, frise=0.006, sr=0.0035, sh=0.085, bowl=1, A=0.058, B=0.070, t=0.0018), "glass", "#f4f6f6", 0.18, None, ()),
    11: ("flute", "stem", _p(fr=0.034, ft=0.003, frise=0.005, sr=0.003, sh=0.075, bowl=0, A=0.030, B=0.080, cut=0.60, t=0.0012), "glass", "#fdfefe", 0.12, None, ()),
    2: ("goblet", "stem", _p(fr=0.040, ft=0.004, frise=0.008, sr=0.006, sh=0.050, knob=0.010, bowl=0, A=0.046, B=0.055, cut=0.15, t=0.0025), "metal", "#b7950b", 1.0, None, ()),
    5: ("cocktail glass", "stem", _p(fr=0.040, ft=0.003, frise=0.006, sr=0.0035, sh=0.090, bowl=1, A=0.062, B=0.068, t=0.0018), "plastic", "#48c9b0", 1.0, None, ()),
    8: ("wine glass", "stem", _p(fr=0.038, ft=0.003, frise=0.006, sr=0.0035, sh=0.085, bowl=0, A=0.047, B=0.072, cut=0.50, t=0.0015), "glass", "#fdedec", 0.2, None, ()),
    13: ("flute", "stem", _p(fr=0.035, ft=0.003, frise=0.005, sr=0.003, sh=0.070, bowl=0, A=0.032, B=0.075, cut=0.55, t=0.0012), "glass", "#fef9e7", 0.14, None, ()),
    16: ("goblet", "stem", _p(fr=0.042, ft=0.004, frise=0.008, sr=0.0055, sh=0.045, knob=0.009, bowl=0, A=0.048, B=0.050, cut=0.10, t=0.0025), "glass", "#ebf5fb", 0.28, None, ()),
    19: ("wine glass", "stem", _p(fr=0.040, ft=0.003, frise=0.006, sr=0.004, sh=0.075, bowl=0, A=0.049, B=0.078, cut=0.45, t=0.0016), "glass", "#f5eef8", 0.16, None, ()),
    24: ("cocktail glass", "stem", _p(fr=0.037, ft=0.003, frise=0.006, sr=0.0035, sh=0.080, bowl=2, A=0.055, B=0.040, t=0.0018), "glass", "#f2f3f4", 0.2, None, ()),
    27: ("goblet", "stem", _p(fr=0.038, ft=0.005, frise=0.008, sr=0.0065, sh=0.040, knob=0.011, bowl=0, A=0.044, B=0.052, cut=0.20, t=0.003), "ceramic", "#7d3c98", 1.0, None, ()),
    30: ("flute", "stem", _p(fr=0.033, ft=0.003, frise=0.005, sr=0.003, sh=0.065, bowl=0, A=0.029, B=0.085, cut=0.60, t=0.0015), "plastic", "#d4ac0d", 1.0, None, ()),
    35: ("wine glass", "stem", _p(fr=0.037, ft=0.003, frise=0.006, sr=0.0035, sh=0.078, bowl=0, A=0.040, B=0.068, cut=0.60, t=0.0015), "glass", "#e8f8f5", 0.1, None, ()),
    39: ("cocktail glass", "stem", _p(fr=0.036, ft=0.003, frise=0.006, sr=0.0035, sh=0.075, bowl=1, A=0.055, B=0.062, t=0.002), "plastic", "#ec7063", 1.0, None, ()),
    42: ("goblet", "stem", _p(fr=0.041, ft=0.004, frise=0.007, sr=0.0055, sh=0.050, knob=0.0095, bowl=0, A=0.045, B=0.056, cut=0.25, t=0.0025), "metal", "#aab7b8", 1.0, None, ()),
    47: ("wine glass", "stem", _p(fr=0.035, ft=0.0035, frise=0.005, sr=0.0045, sh=0.070, bowl=0, A=0.042, B=0.065, cut=0.50, t=0.002), "plastic", "#f1948a", 1.0, None, ()),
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
            category=CATEGORY_BY_ID[oid],
            kind=kind,
            shape=shape,
            params=params,
            material_kind=mkind,
            colour=_hex(colour),
            opacity=float(opacity),
            pattern=pattern,
            pattern_colours=tuple(_hex(c) for c in pcols),
        )
        expected = {"box": Category.BOX, "gable": Category.BOX, "cup": Category.NONSTEM, "stem": Category.STEM}[shape]
        if spec.category is not expected:
            raise AssertionError(f"object {oid}: shape {shape} but split category {spec.category.label}")
        specs.append(spec)
    return tuple(specs)


SPECS: tuple[ContainerSpec, ...] = _build_specs()


def spec(object_id: int) -> ContainerSpec:
    """The spec of one bundled object; ValueError for an id outside 0..47."""
    if not isinstance(object_id, (int, np.integer)) or not 0 <= int(object_id) < len(SPECS):
        raise ValueError(f"no bundled container with id {object_id!r} (ids are 0..{len(SPECS) - 1})")
    return SPECS[int(object_id)]


def generate(object_id: int) -> GeneratedContainer:
    """Build container `object_id` (0..47): mesh, construction labels and material."""
    s = spec(object_id)
    if s.shape in ("box", "gable"):
        vertices, faces, labels, uv = _box_mesh(s)
    elif s.shape == "cup":
        vertices, faces, labels = _cup_mesh(s)
        uv = None
    else:
        vertices, faces, labels = _stem_mesh(s)
        uv = None
    vertices = np.round(vertices, _DECIMALS) + 0.0  # + 0.0 turns -0.0 into 0.0
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces.astype(np.int64), process=False)
    if uv is not None:
        mesh.visual = trimesh.visual.TextureVisuals(uv=np.round(uv, 7) + 0.0)
    return GeneratedContainer(spec=s, mesh=mesh, truth_labels=labels.astype(np.uint8), material=s.material())


def profile(object_id: int) -> tuple[np.ndarray, np.ndarray]:
    """The closed (r, z) profile revolved for an open container, and each segment's label.

    The profile runs from the underside's centre to the inner bottom's centre
    (both on the axis); closing it along the axis gives a simple polygon, the
    cross-section of the material. Boxes have none (ValueError).
    """
    s = spec(object_id)
    if s.shape == "cup":
        pts, labels, _ = _cup_profile(s)
        return pts, labels
    if s.shape == "stem":
        return _stem_profile(s)
    raise ValueError(f"object {object_id} ({s.kind}) is not a surface of revolution")


# ------------------------------------------------------------------ 2D profiles


def _arc(centre: np.ndarray, radius: float, a0: float, a1: float, n: int) -> np.ndarray:
    t = np.linspace(a0, a1, n + 1)
    return np.stack([centre[0] + radius * np.cos(t), centre[1] + radius * np.sin(t)], axis=1)


def _offset(curve: np.ndarray, d: float) -> np.ndarray:
    """Offset a 2D (r, z) polyline by `d` along its right-hand normal (dz, -dr), mitred.

    For a wall drawn upwards the right-hand normal points away from the axis; for
    a cavity drawn from the axis outwards it points into the material.
    A first point on the axis moves straight down (the profile is mirror-symmetric there).
    """
    seg = np.diff(curve, axis=0)
    seg /= np.linalg.norm(seg, axis=1, keepdims=True)
    n_seg = np.stack([seg[:, 1], -seg[:, 0]], axis=1)
    normals = np.empty_like(curve)
    normals[0], normals[-1] = n_seg[0], n_seg[-1]
    mid = n_seg[:-1] + n_seg[1:]
    mid /= np.linalg.norm(mid, axis=1, keepdims=True)
    normals[1:-1] = mid / np.clip(np.sum(mid * n_seg[1:], axis=1), 0.5, None)[:, None]
    out = curve + d * normals
    if curve[0, 0] == 0.0:
        out[0] = (0.0, curve[0, 1] + d * -1.0 / max(abs(n_seg[0, 1]), 0.3))
    return out


def _interp_r(curve: np.ndarray, z: float) -> float:
    """Radius of a curve whose z increases, at height z."""
    return float(np.interp(z, curve[:, 1], curve[:, 0]))


def _level_top(curve: np.ndarray, z: float) -> np.ndarray:
    """Cut or extend a curve whose z increases so that it ends exactly at height z."""
    keep = curve[curve[:, 1] < z - 1e-6]
    a, b = (keep[-1], curve[len(keep)]) if len(keep) < len(curve) else (keep[-2], keep[-1])
    end = a + (b - a) * (z - a[1]) / (b[1] - a[1])
    return np.concatenate([keep, end[None]])


def _rim(outer_end: np.ndarray, inner_end: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Half-round rim from the outer wall's top to the inner wall's top, bulging along `up`.

    Three points: halfway to the apex, the apex (the rim's highest point, where a
    lid over the opening rests), halfway down to the inner wall.
    """
    centre = (outer_end + inner_end) / 2
    radius = float(np.linalg.norm(outer_end - centre))
    u = (outer_end - centre) / radius
    w = up - np.dot(up, u) * u
    w /= np.linalg.norm(w)
    apex = math.atan2(w[1], u[1]) % (2 * math.pi)
    ang = np.array([apex / 2, apex, (apex + math.pi) / 2])
    return centre + radius * (np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * w)


#: A rim-cap segment whose material-outward normal is within this angle of the opening's axis
#: (+z) is rim (graspable); the labeller uses the same angle (labeller.DEFAULTS["rim_max_angle_deg"]).
RIM_MAX_ANGLE_DEG = 45.0


def segment_normals(profile: np.ndarray) -> np.ndarray:
    """Material-outward unit normals (r, z) of the segments of a closed profile.

    Profiles run counter-clockwise in the (r, z) half-plane (out along the
    underside, up the outer wall, inwards over the rim, down the cavity), so the
    material is on the left and the outward normal of a step (dr, dz) is (dz, -dr).
    """
    d = np.diff(profile, axis=0)
    n = np.stack([d[:, 1], -d[:, 0]], axis=1)
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def rim_boundary(profile: np.ndarray, first_cap: int, n_cap: int) -> int:
    """Index of the first `contain` segment: the inner edge of the rim.

    The rim cap is the rounded top joining the outer and the inner wall, segments
    `first_cap .. first_cap + n_cap - 1` (outer to inner). The rim is the part of
    the cap a hand resting on the opening touches: its segments whose
    material-outward normal points within RIM_MAX_ANGLE_DEG (45 degrees) of the
    opening's axis (+z). Contain starts at the first cap segment after the last
    such segment, where the surface turns down into the cavity (on a half-round
    cap over a vertical wall: the segment from 45 to 90 degrees off the axis),
    and runs down the inner wall to the inner bottom. Cap segments on the outer
    side, before the rim, are outer wall and stay graspable.
    """
    cos_max = math.cos(math.radians(RIM_MAX_ANGLE_DEG))
    up = segment_normals(profile)[first_cap : first_cap + n_cap, 1] >= cos_max
    if not up.any():
        raise AssertionError("rim cap without an upward-facing segment")
    return first_cap + int(np.flatnonzero(up)[-1]) + 1


def _cup_profile(s: ContainerSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closed (r, z) profile of a cup/mug/tumbler/glass, per-segment labels, and its outer wall."""
    h, rb, rt, t, b = s.param("h"), s.param("rb"), s.param("rt"), s.param("t"), s.param("b")
    bulge, flare, foot = s.param("bulge", 0.0), s.param("flare", 1.0), s.param("foot", 0.0)
    chamfer = min(0.002, 0.5 * b)
    # Outer wall: from the chamfer at the base up to where the rim's half-round starts.
    top = h - t / 2
    q = np.linspace(0.0, 1.0, 15)
    z = chamfer + (top - chamfer) * q
    r = rb + (rt - rb) * q**flare + bulge * np.sin(math.pi * q)
    wall = np.stack([r, z], axis=1)
    inner = _level_top(_offset(wall, -t), top)
    # Underside: flat, or a foot ring with a recessed centre.
    if foot > 0:
        ring = max(0.006, 0.15 * rb)
        under = [(0.0, foot), (rb - ring, foot), (rb - ring + foot, 0.0), (rb - chamfer, 0.0)]
    else:
        under = [(0.0, 0.0), (rb - chamfer, 0.0)]
    # Level rim: a half-ellipse over the horizontal gap, t/2 high, so its top is exactly at h.
    half_gap = (wall[-1, 0] - inner[-1, 0]) / 2
    ang = np.linspace(0.0, math.pi, 5)[1:-1]
    rim = np.stack([wall[-1, 0] - half_gap * (1 - np.cos(ang)), top + t / 2 * np.sin(ang)], axis=1)
    # Inner wall from the rim down to the base, then a fillet into the inner bottom.
    fillet = min(0.004, 0.25 * rb)
    keep = inner[inner[:, 1] > b + fillet + 1e-4]
    r_f = _interp_r(inner, b + fillet)
    corner = _arc(np.array([r_f - fillet, b + fillet]), fillet, 0.0, -math.pi / 2, 3)
    inner_part = np.concatenate([keep[::-1], corner, [(0.0, b)]])
    profile = np.concatenate([np.array(under), wall, rim, inner_part])
    # The rim cap runs from the outer wall's top (wall[-1]) over rim[0..2] to the inner wall's top.
    first_cap = len(under) + len(wall) - 1
    labels = np.full(len(profile) - 1, G, dtype=np.uint8)
    labels[rim_boundary(profile, first_cap, len(rim) + 1):] = C
    return profile, labels, wall


def _stem_profile(s: ContainerSpec) -> tuple[np.ndarray, np.ndarray]:
    """Closed (r, z) profile of a stemmed glass: foot, stem, bowl, rim, cavity."""
    fr, ft, frise = s.param("fr"), s.param("ft"), s.param("frise")
    sr, sh, knob, t = s.param("sr"), s.param("sh"), s.param("knob", 0.0), s.param("t")
    bowl, A, B = int(s.param("bowl")), s.param("A"), s.param("B")
    z0 = ft + frise + sh + t  # lowest point of the cavity
    # Cavity curve from the axis up to the rim's inner edge.
    if bowl == 1:  # cocktail (martini) cone
        q = np.linspace(0.0, 1.0, 12)
        cavity = np.stack([A * q, z0 + B * q], axis=1)
    else:  # ellipse: wine (cut above the widest point: tulip), flute, goblet; coupe = shallow half
        cut = 0.0 if bowl == 2 else s.param("cut")
        phi = np.linspace(0.0, math.pi / 2 + math.asin(min(cut, 0.95)), 22)
        cavity = np.stack([A * np.sin(phi), z0 + B - B * np.cos(phi)], axis=1)
    outer = _offset(cavity, t)
    # Stem joins the bowl's outside where that reaches the stem radius.
    j = int(np.argmax(outer[:, 0] > sr))
    z_join = float(np.interp(sr, outer[j - 1 : j + 1, 0], outer[j - 1 : j + 1, 1]))
    e = ft / 2
    foot = [(0.0, 0.0), (fr - e, 0.0)]
    foot += [tuple(p) for p in _arc(np.array([fr - e, e]), e, -math.pi / 2, math.pi / 2, 4)[1:]]
    q = np.linspace(0.0, 1.0, 7)[1:]
    foot_top = np.stack([fr - e - (fr - e - sr - 0.004) * q, ft + frise * q**2.5], axis=1)
    neck = [(sr + 0.004 * (1 - math.sin(a)), ft + frise + 0.004 * (1 - math.cos(a))) for a in np.linspace(0, math.pi / 2, 4)[1:]]
    zs = ft + frise + 0.004
    stem_pts = []
    if knob > 0:
        zk = zs + 0.45 * (z_join - zs)
        for k in np.linspace(-1.0, 1.0, 7):
            stem_pts.append((sr + (knob - sr) * math.cos(k * math.pi / 2), zk + 0.6 * knob * k))
    stem_pts.append((sr, z_join))
    rim = _rim(outer[-1], cavity[-1], outer[-1] - outer[-2])
    profile = np.concatenate([np.array(foot), foot_top, np.array(neck), np.array(stem_pts), outer[j:], rim, cavity[::-1]])
    labels = np.full(len(profile) - 1, G, dtype=np.uint8)
    # The rim cap runs from the bowl's outer top (outer[-1]) over rim[0..2] to the cavity's top.
    first_cap = len(profile) - len(cavity) - len(rim) - 1
    labels[rim_boundary(profile, first_cap, len(rim) + 1):] = C
    return profile, labels


# ----------------------------------------------------------------- 3D builders


def _revolve(profile: np.ndarray, seg_labels: np.ndarray, sections: int = SECTIONS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Revolve a closed (r, z) profile (first and last point on the axis) about z.

    Axis points become single vertices (triangle fans), so the surface is watertight
    with no degenerate faces. Faces are oriented outwards (positive volume).
    """
    if profile[0, 0] != 0.0 or profile[-1, 0] != 0.0 or np.any(profile[1:-1, 0] <= 0):
        raise AssertionError("profile must start and end on the axis and stay off it in between")
    ang = 2 * math.pi * np.arange(sections) / sections
    cos, sin = np.cos(ang), np.sin(ang)
    verts = [np.array([[0.0, 0.0, profile[0, 1]]])]
    index = [np.array([0])]
    nxt = 1
    for r, z in profile[1:-1]:
        verts.append(np.stack([r * cos, r * sin, np.full(sections, z)], axis=1))
        index.append(np.arange(nxt, nxt + sections))
        nxt += sections
    verts.append(np.array([[0.0, 0.0, profile[-1, 1]]]))
    index.append(np.array([nxt]))
    k = np.arange(sections)
    k1 = (k + 1) % sections
    faces, labels = [], []
    for i in range(len(profile) - 1):
        a, b = index[i], index[i + 1]
        if len(a) == 1:
            f = np.stack([np.full(sections, a[0]), b[k1], b[k]], axis=1)
        elif len(b) == 1:
            f = np.stack([a[k], a[k1], np.full(sections, b[0])], axis=1)
        else:
            f = np.concatenate([np.stack([a[k], a[k1], b[k1]], axis=1), np.stack([a[k], b[k1], b[k]], axis=1)])
        faces.append(f)
        labels.append(np.full(len(f), seg_labels[i], dtype=np.uint8))
    v, f = np.concatenate(verts), np.concatenate(faces)
    if _signed_volume(v, f) < 0:
        f = f[:, ::-1]
    return v, f, np.concatenate(labels)


def _signed_volume(v: np.ndarray, f: np.ndarray) -> float:
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def _cup_mesh(s: ContainerSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    profile, seg_labels, wall = _cup_profile(s)
    v, f, lab = _revolve(profile, seg_labels)
    if not s.has_handle:
        return v, f, lab
    hv, hf = _handle(s, wall)
    return np.concatenate([v, hv]), np.concatenate([f, hf + len(v)]), np.concatenate([lab, np.full(len(hf), G, np.uint8)])


def _handle(s: ContainerSpec, wall: np.ndarray, n_path: int = 28, n_ring: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """A closed elliptical tube along a D-shaped Bezier loop in the x-z plane (+x side).

    Both ends run horizontally into the wall and are capped `inset` inside the
    outer surface, so they stay inside the wall material and the cavity is clean.
    """
    h, t = s.param("h"), s.param("t")
    zl, zh = s.param("hlo") * h, s.param("hhi") * h
    reach, ha, hb = s.param("hreach"), s.param("ha"), s.param("hb")
    inset = 0.45 * t

    def end(z: float, rise: float) -> tuple[np.ndarray, np.ndarray]:
        # The tube leaves the wall along the wall's normal, so its flat cap lies parallel to the wall.
        r = _interp_r(wall, z)
        slope = (_interp_r(wall, z + 1e-4) - _interp_r(wall, z - 1e-4)) / 2e-4
        n = np.array([1.0, -slope]) / math.hypot(1.0, slope)
        p = np.array([r, z]) - inset * n
        return p, p + n * (inset + reach) / n[0] + np.array([0.0, rise])

    p0, p1 = end(zl, -0.1 * (zh - zl))
    p3, p2 = end(zh, 0.1 * (zh - zl))
    u = np.linspace(0.0, 1.0, n_path)[:, None]
    path = (1 - u) ** 3 * p0 + 3 * (1 - u) ** 2 * u * p1 + 3 * (1 - u) * u**2 * p2 + u**3 * p3
    d = (1 - u) ** 2 * (p1 - p0) + 2 * (1 - u) * u * (p2 - p1) + u**2 * (p3 - p2)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    # Frame: tangent (dx, 0, dz); in-plane normal (-dz, 0, dx); y across the handle.
    centre = np.stack([path[:, 0], np.zeros(n_path), path[:, 1]], axis=1)
    nrm = np.stack([-d[:, 1], np.zeros(n_path), d[:, 0]], axis=1)
    ang = 2 * math.pi * np.arange(n_ring) / n_ring
    ring = hb * np.cos(ang)[None, :, None] * nrm[:, None, :] + ha * np.sin(ang)[None, :, None] * np.array([0.0, 1.0, 0.0])
    tube = (centre[:, None, :] + ring).reshape(-1, 3)
    verts = np.concatenate([tube, centre[[0, -1]]])
    k = np.arange(n_ring)
    k1 = (k + 1) % n_ring
    faces = []
    for i in range(n_path - 1):
        a, b = i * n_ring + k, i * n_ring + k1
        c, e = (i + 1) * n_ring + k, (i + 1) * n_ring + k1
        faces += [np.stack([a, b, e], axis=1), np.stack([a, e, c], axis=1)]
    c0, c1 = len(tube), len(tube) + 1
    last = (n_path - 1) * n_ring
    faces += [np.stack([np.full(n_ring, c0), k1, k], axis=1), np.stack([np.full(n_ring, c1), last + k, last + k1], axis=1)]
    f = np.concatenate(faces)
    if _signed_volume(verts, f) < 0:
        f = f[:, ::-1]
    return verts, f


def _stem_mesh(s: ContainerSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    profile, seg_labels = _stem_profile(s)
    return _revolve(profile, seg_labels)


def _box_mesh(s: ContainerSpec, max_edge: float = 0.03) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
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
    verts, uvs, faces = [], [], []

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
    if _signed_volume(v, f) < 0:
        f = f[:, ::-1]
    longest = float(np.max(np.linalg.norm(v[f[:, 1:]] - v[f[:, [0]]], axis=2)))
    levels = min(4, max(0, math.ceil(math.log2(longest / max_edge))))
    for _ in range(levels):
        v, f, attrs = trimesh.remesh.subdivide(v, f, vertex_attributes={"uv": uv})
        uv = attrs["uv"]
    return v, f, np.full(len(f), G, dtype=np.uint8), uv
