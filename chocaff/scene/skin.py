"""The arm's look per frame: a skin tone from light to dark, skin texture, and sometimes a sleeve with a cuff.

Why: a forearm of one flat, pale colour per grasp is far from CHOC's real forearms (darker,
textured, often in a sleeve), and a model trained on it finds none of the arm in real photos.
Everything here is drawn per frame from its own generator (`skin_rng`: the run seed, the frame
index and a stream tag, so the pose, light and label draws of the frame's main generator are
untouched, and labels, mask and depth are the same bytes with or without sleeves) and applied by
pure functions.

How it is applied without UV seams: the colour that must be continuous over the skin (tone,
low-frequency blotches and redness, darker creases) is computed at the mesh's vertices from
object-space noise (a sum of random plane waves over the vertex positions: smooth, seamless, any
arm mesh) and interpolated across faces. Only fine detail (pores and hair for skin, weave or
print for cloth) comes from a small tiling texture on per-face box-projected UVs: statistically
uniform fine noise hides the seams where the projection axis changes.

The sleeve is appearance only: faces farther from the wrist along the grasp's forearm direction
than a drawn cut distance take a cloth texture (the tablecloth palette and patterns of
`chocaff.scene.tablecloth`), with an optional cuff band at its hand end. The mesh is unchanged, so
the label renderer draws the same arm (class 3, sleeve included).

The result crosses into `renderers/` (which imports nothing from chocaff) as plain arrays
(`ArmLook.arrays`): per face corner a linear RGB colour and a UV, per face a group (0 skin,
1 sleeve, 2 cuff), and per group a texture and a roughness; both RGB backends draw exactly that.
"""

from __future__ import annotations

import functools
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from chocaff.core.colour import srgb_to_linear
from chocaff.core.vectors import vec3

#: Skin tones (sRGB 0..1) from very light to very dark, as photographed forearms under room light;
#: a frame's tone is a random point on this polyline (plus a little hue jitter), light and dark alike.
SKIN_TONES_SRGB = ((0.90, 0.74, 0.64), (0.84, 0.65, 0.53), (0.76, 0.56, 0.43), (0.65, 0.45, 0.32),
                   (0.52, 0.34, 0.23), (0.38, 0.25, 0.17), (0.26, 0.17, 0.12))
#: Probability that a frame's arm wears a sleeve (when sleeves are on) and that the sleeve has a cuff band.
SLEEVE_PROBABILITY = 0.5
CUFF_PROBABILITY = 0.5
#: Where the sleeve starts: metres from the wrist along the forearm (a cuff at the wrist .. rolled to the elbow).
SLEEVE_CUT_M = (0.03, 0.24)
CUFF_WIDTH_M = (0.012, 0.03)
#: Tiling of the detail textures (metres per repeat) and their size in texels.
SKIN_TILE_M = 0.08
CLOTH_TILE_M = (0.05, 0.12)
DETAIL_SIZE = 128
CLOTH_SIZE = 64  # 1-2 mm per texel over a tile: what CHOC's resolution shows of a sleeve
SKIN_ROUGHNESS, CLOTH_ROUGHNESS = 0.55, 0.9
#: Concavity (chocaff.scene.skin.concavity) where creases start to darken, and the span to full darkening.
CREASE_FROM, CREASE_FULL = 0.03, 0.15
GROUP_SKIN, GROUP_SLEEVE, GROUP_CUFF = 0, 1, 2


def skin_rng(seed: int, index: "str | int") -> np.random.Generator:
    """The frame's skin generator (`chocaff.scene.streams`): a function of (run seed, frame index) only."""
    from chocaff.scene.streams import stream

    return stream(seed, index, "skin")


@dataclass(frozen=True)
class SleeveDraw:
    cut_m: float  # distance from the wrist along the forearm where the sleeve starts
    pattern: str
    colours: tuple[tuple[float, float, float], ...]  # sRGB 0..1 (the tablecloth palette)
    tile_m: float
    cuff_m: float  # cuff band width at the sleeve's hand end (0: none)
    cuff_colour: tuple[float, float, float]
    seed: int


@dataclass(frozen=True)
class SkinDraw:
    """One frame's arm look (recorded in the manifest row under `skin`)."""

    tone_t: float  # 0 very light .. 1 very dark along SKIN_TONES_SRGB
    tone_srgb: tuple[float, float, float]
    blotch: float  # amplitude of the low-frequency tone variation
    redness: float  # amplitude of the red/yellow balance variation
    crease: float  # darkening of concave creases and knuckles
    detail: float  # contrast of pores and hair
    seed: int
    sleeve: SleeveDraw | None
    sleeve_note: str | None = None  # why a drawn sleeve was not applied (sleeves off, forearm unknown)

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["tone_srgb"] = [round(c, 5) for c in self.tone_srgb]
        if self.sleeve is not None:
            d["sleeve"]["colours"] = [list(c) for c in self.sleeve.colours]
            d["sleeve"]["cuff_colour"] = list(self.sleeve.cuff_colour)
        return d


def tone_at(t: float) -> np.ndarray:
    """sRGB tone at position t (0..1) along SKIN_TONES_SRGB (piecewise linear)."""
    pts = np.asarray(SKIN_TONES_SRGB, np.float64)
    x = float(np.clip(t, 0.0, 1.0)) * (len(pts) - 1)
    i = min(int(x), len(pts) - 2)
    return pts[i] + (x - i) * (pts[i + 1] - pts[i])


def draw_skin(rng: np.random.Generator, *, sleeves: bool = True) -> SkinDraw:
    """The frame's draws in a fixed order (the sleeve is always drawn, then dropped when sleeves are off,
    so turning sleeves off changes nothing else)."""
    from chocaff.scene.tablecloth import CLOTH_COLOURS, CLOTH_PATTERNS

    t = float(rng.uniform(0.0, 1.0))
    jitter = rng.normal(0.0, 0.02, 3) * np.array([1.0, 0.8, 0.8])
    tone = vec3(np.clip(tone_at(t) + jitter, 0.05, 0.97))
    blotch, redness = float(rng.uniform(0.06, 0.16)), float(rng.uniform(0.03, 0.09))
    crease, detail = float(rng.uniform(0.15, 0.35)), float(rng.uniform(0.08, 0.16))
    seed = int(rng.integers(0, 2**31 - 1))
    wear = rng.uniform() < SLEEVE_PROBABILITY
    cut = float(rng.uniform(*SLEEVE_CUT_M))
    pattern = CLOTH_PATTERNS[int(rng.integers(len(CLOTH_PATTERNS)))]
    idx = rng.choice(len(CLOTH_COLOURS), size=3, replace=False)
    cols = tuple(vec3(CLOTH_COLOURS[int(i)]) for i in idx)
    tile = float(rng.uniform(*CLOTH_TILE_M))
    cuff = float(rng.uniform(*CUFF_WIDTH_M)) if rng.uniform() < CUFF_PROBABILITY else 0.0
    cuff_colour = vec3(CLOTH_COLOURS[int(rng.integers(len(CLOTH_COLOURS)))])
    sleeve_seed = int(rng.integers(0, 2**31 - 1))
    sleeve = SleeveDraw(cut, pattern, cols, tile, cuff, cuff_colour, sleeve_seed) if wear else None
    note = None
    if sleeve is not None and not sleeves:
        sleeve, note = None, "sleeves off"
    return SkinDraw(t, tone, blotch, redness, crease, detail, seed, sleeve, note)


# ----------------------------------------------------------------------------------- pure appearance


#: The arm's bank of plane waves (object-space noise): this many, wavelengths log-uniform in this range (metres).
WAVES = 96
WAVELENGTH_M = (0.012, 0.08)


def wave_bank(points: np.ndarray, n: int = WAVES) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """cos and sin of n plane waves (fixed directions, wavelengths log-uniform in WAVELENGTH_M) at `points`,
    (N, n) each, and the wavelengths: computed once per mesh, so a frame's noise costs one product."""
    rng = np.random.default_rng(0x3A7E)
    dirs = rng.normal(size=(n, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    lo, hi = np.log(WAVELENGTH_M)
    lam = np.exp(rng.uniform(lo, hi, n))
    arg = np.asarray(points, np.float64) @ (dirs * (2.0 * np.pi / lam)[:, None]).T
    return np.cos(arg), np.sin(arg), lam


def plane_wave_noise(bank, rng: np.random.Generator, scale_m: float) -> np.ndarray:
    """Smooth object-space noise at the bank's points: the bank's waves near wavelength `scale_m` (a
    log-normal weight, a factor 1.5 wide) with phases drawn from `rng`, normalised to unit variance.
    Seamless on any mesh (a function of the 3D positions only); cos(a + p) = cos a cos p - sin a sin p."""
    cos, sin, lam = bank
    w = np.exp(-0.5 * (np.log(lam / scale_m) / np.log(1.5)) ** 2)
    phase = rng.uniform(0.0, 2.0 * np.pi, len(lam))
    w = w / np.sqrt(max(float((w * w).sum()) / 2.0, 1e-12))
    return cos @ (w * np.cos(phase)) - sin @ (w * np.sin(phase))


def concavity(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Per vertex, how far it lies below the mean of its neighbours along its normal, over the mean edge
    length (> 0 in creases between fingers and at folded knuckles, < 0 on convex skin)."""
    import trimesh
    from scipy import sparse

    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    edges = np.concatenate([edges, edges[:, ::-1]])
    adj = sparse.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(len(v), len(v))).tocsr()
    adj.data[:] = 1.0
    deg = np.maximum(np.asarray(adj.sum(axis=1)).ravel(), 1.0)
    lap = adj @ v / deg[:, None] - v
    normals = trimesh.Trimesh(v, f, process=False).vertex_normals
    length = float(np.linalg.norm(v[edges[:, 0]] - v[edges[:, 1]], axis=1).mean()) or 1.0
    c = (lap * normals).sum(axis=1) / length
    for _ in range(2):  # triangulated quads alternate 4- and 6-neighbour vertices: smooth out that checkerboard
        c = 0.5 * c + 0.5 * (adj @ c) / deg
    return c


def box_uv(vertices: np.ndarray, faces: np.ndarray, tile_m: float) -> np.ndarray:
    """(F, 3, 2) UVs per face corner: each face projected along its dominant normal axis, in tiles."""
    v = np.asarray(vertices, np.float64)[np.asarray(faces)]  # (F, 3, 3)
    n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    axis = np.abs(n).argmax(axis=1)
    keep = np.array([[1, 2], [0, 2], [0, 1]])[axis]  # (F, 2) the two other axes
    uv = np.take_along_axis(v, np.broadcast_to(keep[:, None, :], (len(v), 3, 2)), axis=2)
    return (uv / tile_m).astype(np.float32)


#: Skin detail textures are drawn from this many cached variants (their contrast is applied per frame).
DETAIL_VARIANTS = 64


@functools.lru_cache(maxsize=DETAIL_VARIANTS)
def _detail_field(variant: int, size: int) -> np.ndarray:
    """The detail's relative variation (about zero mean, read-only): grain, minus spots and hair."""
    from scipy.ndimage import gaussian_filter

    rng = np.random.default_rng(int(variant))

    def field(sigma):
        f = gaussian_filter(rng.normal(size=(size, size)), sigma, mode="wrap")
        return f / max(f.std(), 1e-9)

    grain = field(1.0)
    spots = np.clip(-field(1.2) - 1.6, 0.0, None)  # sparse dark spots
    hair = np.clip(np.abs(field((0.6, 5.0))) - 1.9, 0.0, None)
    out = (0.5 * grain - 1.5 * spots - 1.0 * hair).astype(np.float32)
    out.flags.writeable = False
    return out


def skin_detail_texture(seed: int, contrast: float, size: int = DETAIL_SIZE) -> np.ndarray:
    """(size, size, 3) uint8 tiling grey texture (an sRGB-encoded multiplier, mean about 0.88 linear):
    grain, sparse dark freckles and pores, fine hair strokes, about a millimetre across: what a photo at CHOC's
    resolution resolves (a pixel is 1-2 mm on a forearm half a metre away). Coarser mottling is in the vertex
    colours: at this scale the seams between box-projected faces stay invisible."""
    lin = np.clip(0.88 * (1.0 + contrast * _detail_field(int(seed) % DETAIL_VARIANTS, size)), 0.3, 1.0)
    srgb = np.where(lin <= 0.0031308, 12.92 * lin, 1.055 * lin ** (1 / 2.4) - 0.055)
    return np.repeat(np.rint(srgb * 255.0).astype(np.uint8)[:, :, None], 3, axis=2)


@dataclass(frozen=True, eq=False)
class ArmGeometry:
    """What the look needs of one arm mesh, computed once per grasp (the mesh does not change per frame)."""

    vertices: np.ndarray
    faces: np.ndarray
    crease: np.ndarray  # per vertex 0..1 (concavity, clipped)
    wrist_distance: np.ndarray | None  # per vertex metres from the wrist along the forearm; None: unknown
    waves: tuple[np.ndarray, np.ndarray, np.ndarray]  # wave_bank of the vertices
    unit_uv: np.ndarray  # box_uv at a 1 m tile (a tile of t metres: unit_uv / t)


def arm_geometry(vertices: np.ndarray, faces: np.ndarray, wrist_distance: np.ndarray | None = None) -> ArmGeometry:
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    crease = np.clip((concavity(v, f) - CREASE_FROM) / CREASE_FULL, 0.0, 1.0)
    return ArmGeometry(v, f, crease,
                       None if wrist_distance is None else np.asarray(wrist_distance, np.float64), wave_bank(v),
                       box_uv(v, f, 1.0))


@dataclass(frozen=True, eq=False)
class ArmLook:
    """A frame's arm appearance as plain arrays (see the module docstring)."""

    corner_colour: np.ndarray  # (F, 3, 3) float32 linear RGB multiplier per face corner
    corner_uv: np.ndarray  # (F, 3, 2) float32
    face_group: np.ndarray  # (F,) int32: GROUP_SKIN / GROUP_SLEEVE / GROUP_CUFF
    textures: tuple[np.ndarray, ...]  # per group (size, size, 3) uint8 sRGB
    roughness: tuple[float, ...]  # per group

    def arrays(self) -> dict[str, Any]:
        return {"corner_colour": self.corner_colour, "corner_uv": self.corner_uv, "face_group": self.face_group,
                "textures": self.textures, "roughness": self.roughness}


def arm_look(geom: ArmGeometry, draw: SkinDraw) -> ArmLook:
    """The arm's appearance for this frame (pure); no sleeve where the wrist distance is unknown."""
    from chocaff.scene.tablecloth import cloth_texture

    f = geom.faces
    rng = np.random.default_rng(draw.seed)
    base = srgb_to_linear(draw.tone_srgb, np.float64)
    blotch = (0.5 * plane_wave_noise(geom.waves, rng, 0.05) + 0.35 * plane_wave_noise(geom.waves, rng, 0.025)
              + 0.3 * plane_wave_noise(geom.waves, rng, 0.014))
    red = plane_wave_noise(geom.waves, rng, 0.04)
    shade = np.exp(draw.blotch * blotch)[:, None] * (1.0 + draw.redness * red[:, None] * np.array([1.0, -0.4, -0.8]))
    shade = shade * (1.0 - draw.crease * geom.crease)[:, None]
    # the detail texture's mean (~0.88 linear) is divided out so the drawn tone is the skin's mean colour
    colour = np.clip(base[None, :] * shade / 0.85, 0.0, 1.0)
    corner = colour[f].astype(np.float32)
    group = np.zeros(len(f), np.int32)
    textures = [skin_detail_texture(draw.seed, draw.detail)]
    rough = [SKIN_ROUGHNESS]
    uv = geom.unit_uv / SKIN_TILE_M
    s = draw.sleeve
    if s is not None and geom.wrist_distance is not None:
        d = geom.wrist_distance[f].mean(axis=1)
        group[d >= s.cut_m] = GROUP_SLEEVE
        if s.cuff_m > 0:
            group[(d >= s.cut_m) & (d < s.cut_m + s.cuff_m)] = GROUP_CUFF
        folds = np.exp(0.12 * plane_wave_noise(geom.waves, rng, 0.03))[f].astype(np.float32)  # soft folds
        cloth = group > 0
        corner[cloth] = folds[cloth][:, :, None] * np.ones(3, np.float32)
        uv[cloth] = geom.unit_uv[cloth] / s.tile_m
        textures.append(cloth_texture(s.pattern, s.seed, s.colours, CLOTH_SIZE))
        rough.append(CLOTH_ROUGHNESS)
        if s.cuff_m > 0:  # a ribbed band
            textures.append(cloth_texture("stripes", s.seed, (s.cuff_colour, tuple(0.8 * c for c in s.cuff_colour)),
                                          CLOTH_SIZE, band=1))
            rough.append(CLOTH_ROUGHNESS)
    return ArmLook(corner, uv, group, tuple(textures), tuple(rough))


def wrist_distance(vertices: np.ndarray, forearm_direction, wrist_to_end_m: float) -> np.ndarray:
    """Per vertex, metres from the wrist along the forearm (pure): the arm's far end (its cut, the largest
    projection on the forearm direction) lies `wrist_to_end_m` from the wrist."""
    d = np.asarray(forearm_direction, np.float64)
    d = d / np.linalg.norm(d)
    s = np.asarray(vertices, np.float64) @ d
    return s - (s.max() - float(wrist_to_end_m))


def wrist_to_end(hand: dict) -> float | None:
    """Wrist-to-far-end distance along the forearm of a grasp table's arm (its `hand` record), or None when the
    table does not describe its arm (CHOC's own MANO grasps). The MakeHuman arm's upper arm is not in line
    with the forearm, so its extent along the forearm is measured on the bundled asset itself."""
    if "MPFB2" in str(hand.get("model", "")):
        from chocaff.hands.anatomy import read_asset

        asset = read_asset()
        e = np.asarray(asset["elbow"], np.float64)
        return float((np.asarray(asset["vertices"], np.float64) @ (e / np.linalg.norm(e))).max())
    length = hand.get("arm_length_m")
    return None if length is None else float(length)
