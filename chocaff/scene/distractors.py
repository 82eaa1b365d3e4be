"""Clutter and context around the held container: a tablecloth on the support plane.

Why: the thesis traced real-image failures to what training never showed
(colourful tablecloths, cluttered tables). Everything here is drawn from the
frame's own generator (`draw_*`, recorded in the manifest) and applied by pure
functions, so a frame stays reproducible from (seed, index).

Tablecloth: a textured rectangle lying exactly on the background's support
plane, painted into the photo through the plane's perspective (every pixel's
ray meets the plane at a point whose texture coordinates are metres), so its
pattern shrinks with distance as a real cloth does. It ends at a far edge
(`far_m` ahead of the camera along the plane) and at the sides; beyond them the
photo shows. It lies below everything else in the frame, so painting it into
the photo before compositing is exact (no point above a plane seen from above
it can be hidden by the plane).

Distractors: simple everyday objects (a can, a book, a ball, a bottle, a carton)
standing upright on the support plane, placed from the same plane geometry as
table-top objects and kept at least `MIN_GAP_M` from the held object, the arm
and each other (closest distance between surface samples: they never
interpenetrate). They are drawn in the same z-buffer as the object and the arm
with the background class: they may hide part of the object, or be hidden by it,
and change no other label.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass

import cv2
import numpy as np

from chocaff.core.camera import Intrinsics
from chocaff.core.vectors import vec3

#: Texture patterns a tablecloth may have (chocaff.scene.materials.procedural_texture).
CLOTH_PATTERNS = ("checker", "stripes", "dots", "plain", "label")
#: Distinct noise fields (and stripe periods, checker and dot counts) a cloth texture is made from, tablecloth
#: and sleeve alike: its texture seed is the drawn seed mod this, so frames reuse a few cached texture layers
#: while colours, tile size, turn and offset stay per frame (as the skin's DETAIL_VARIANTS do for its pores).
CLOTH_VARIANTS = 16
#: Fabric colours (sRGB 0..1): white linen, reds, blues, greens, yellows, greys, wood-like browns.
CLOTH_COLOURS = ((0.93, 0.92, 0.88), (0.78, 0.12, 0.12), (0.15, 0.3, 0.65), (0.2, 0.5, 0.3), (0.9, 0.75, 0.2),
                 (0.45, 0.45, 0.47), (0.55, 0.36, 0.2), (0.85, 0.55, 0.6), (0.1, 0.1, 0.12), (0.35, 0.6, 0.75))


def clutter_stands(tablecloth: bool, distractors: bool, second_hand: bool, surface: str) -> bool:
    """Whether a frame gets clutter (everyday objects, other containers, a resting second arm).

    Clutter stands on a virtual support plane only, and only on its tablecloth: a virtual plane is a room
    photo's floor-level guess with no table in the picture, so without the cloth nothing visible holds the
    clutter up and it floats in mid-air. The CLI refuses `--no-tablecloth` with an explicit
    `--distractors` or `--second-hand` (`clutter_option_problem`)."""
    return (distractors or second_hand) and surface == "virtual" and tablecloth


def clutter_option_problem(tablecloth: bool, distractors_given: bool, second_hand_given: bool) -> "str | None":
    """The one-line refusal for clutter asked for explicitly together with --no-tablecloth (None: fine)."""
    if tablecloth or not (distractors_given or second_hand_given):
        return None
    flags = " and ".join(f for f, on in (("--distractors", distractors_given), ("--second-hand", second_hand_given)) if on)
    return (f"{flags} need the tablecloth: clutter stands on the cloth laid on a virtual support plane (a room "
            "photo shows no table), and without it would float in mid-air; drop --no-tablecloth or "
            f"{'them' if distractors_given and second_hand_given else 'it'}")


@dataclass(frozen=True)
class TableclothDraw:
    """One frame's tablecloth: pattern and colours, tile size (metres), turn on the plane, where it ends."""

    pattern: str
    colours: tuple[tuple[float, float, float], ...]
    tile_m: float
    angle_deg: float
    offset_m: tuple[float, float]
    far_m: float  # far edge, metres ahead of the camera's foot along the plane
    half_width_m: float
    shade: float  # overall brightness factor (the room's light on the cloth)
    seed: int

    def to_json(self) -> dict:
        d = asdict(self)
        d["colours"] = [list(c) for c in self.colours]
        d["offset_m"] = list(self.offset_m)
        return d


def draw_tablecloth(rng: np.random.Generator) -> TableclothDraw:
    """A random tablecloth; the draw order is fixed (reproducible from the generator state)."""
    pattern = CLOTH_PATTERNS[int(rng.integers(len(CLOTH_PATTERNS)))]
    idx = rng.choice(len(CLOTH_COLOURS), size=3, replace=False)
    cols = tuple(vec3(CLOTH_COLOURS[int(i)]) for i in idx)
    return TableclothDraw(
        pattern=pattern, colours=cols, tile_m=float(rng.uniform(0.12, 0.4)), angle_deg=float(rng.uniform(-30, 30)),
        offset_m=(float(rng.uniform(0, 1)), float(rng.uniform(0, 1))), far_m=float(rng.uniform(1.2, 2.2)),
        half_width_m=float(rng.uniform(0.6, 1.2)), shade=float(rng.uniform(0.75, 1.05)),
        seed=int(rng.integers(0, 2**31 - 1)))


def plane_frame(pitch_deg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit normal n (up), e_right and e_forward of the support plane in the CHOC world (camera at the
    origin looking along +y, z up, pitched down by `pitch_deg`); n . p = -camera_height on the plane."""
    from chocaff.scene.sampler import plane_normal

    n = plane_normal(pitch_deg)
    right = np.array([1.0, 0.0, 0.0])
    return n, right, np.cross(n, right)


def plane_coordinates(k: Intrinsics, camera_height_m: float, pitch_deg: float, scale: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per pixel (at `scale` x resolution): metres right and forward on the plane where the pixel's ray meets
    it, and whether it does (rays at or above the horizon never do)."""
    n, right, fwd = plane_frame(pitch_deg)
    u, v = np.meshgrid((np.arange(k.width * scale) + 0.5) / scale, (np.arange(k.height * scale) + 0.5) / scale)
    rays = np.stack([(u - k.cx) / k.fx, np.ones_like(u), -(v - k.cy) / k.fy], axis=-1)
    denom = rays @ n
    hits = denom < -1e-6
    t = np.where(hits, -camera_height_m / np.where(hits, denom, -1.0), 0.0)
    pts = rays * t[..., None]
    return pts @ right, pts @ fwd, hits


def far_edge_row(draw: TableclothDraw, k: Intrinsics, camera_height_m: float, pitch_deg: float) -> float:
    """Image row (0..height, fraction of it) of the cloth's far edge straight ahead (for table-top placement)."""
    n, _, fwd = plane_frame(pitch_deg)
    foot = -camera_height_m * n
    p = foot + draw.far_m * fwd  # CHOC world: y forward, z up
    if p[1] <= 1e-6:
        return 1.0
    v = k.cy - k.fy * p[2] / p[1]
    return float(np.clip(v / k.height, 0.0, 1.0))


@functools.lru_cache(maxsize=64)
def _plane_map(k: Intrinsics, camera_height_m: float, pitch_deg: float):
    x, y, hits = plane_coordinates(k, camera_height_m, pitch_deg)
    n, _, fwd = plane_frame(pitch_deg)
    foot_fwd = float((-camera_height_m * n) @ fwd)
    dist = np.sqrt(x * x + y * y + camera_height_m**2)
    arrays = tuple(np.ascontiguousarray(a, dtype=np.float32) for a in (x, y - foot_fwd, dist))
    return (*arrays, hits)


def cloth_texture(pattern: str, seed: int, colours, size: int, band: int = 0) -> np.ndarray:
    """(size, size, 3) uint8 cloth of a drawn pattern and seed, tablecloth and sleeve alike: "plain" is the fibre
    noise, the weave is variant seed mod CLOTH_VARIANTS; `band` > 0 picks another set of variants for a second
    texture of the same draw (a sleeve's cuff)."""
    from chocaff.scene.materials import procedural_texture

    variant = seed % CLOTH_VARIANTS + band * CLOTH_VARIANTS
    return procedural_texture("cardboard" if pattern == "plain" else pattern, variant, colours, size=size)


def _cloth_texture(pattern: str, seed: int, colours: tuple, size: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """The cloth texture (float 0..1) and a blurred copy (a cheap mip level for far texels), both tiling."""
    tex = cloth_texture(pattern, seed, colours, size).astype(np.float32) / 255.0
    pad = 16
    blurred = cv2.GaussianBlur(np.pad(tex, ((pad, pad), (pad, pad), (0, 0)), mode="wrap"), (0, 0), 3.0)
    return tex, np.ascontiguousarray(blurred[pad:-pad, pad:-pad])


def paint_tablecloth(photo: np.ndarray, draw: TableclothDraw, k: Intrinsics, camera_height_m: float,
                     pitch_deg: float) -> np.ndarray:
    """The photo with the cloth painted where the support plane lies inside the cloth. The cloth's edges
    are anti-aliased by a one-pixel ramp of the signed distance to the edge (in pixels)."""
    x, y, dist, hits = _plane_map(k, float(camera_height_m), float(pitch_deg))
    px_m = dist / k.fy  # metres per pixel on a surface facing the camera, at that distance
    edge = np.minimum(draw.half_width_m - np.abs(x), draw.far_m - y) / np.maximum(px_m, 1e-6)
    cover = np.where(hits, np.clip(edge + 0.5, 0.0, 1.0), 0.0).astype(np.float32)
    rows, cols = np.nonzero(cover.any(axis=1))[0], np.nonzero(cover.any(axis=0))[0]
    if len(rows) == 0:
        return photo
    win = (slice(int(rows[0]), int(rows[-1]) + 1), slice(int(cols[0]), int(cols[-1]) + 1))  # the cloth's box
    x, y, px_m, cover = x[win], y[win], px_m[win], cover[win]
    tex, soft = _cloth_texture(draw.pattern, draw.seed, draw.colours)
    size = tex.shape[0]
    a = math.radians(draw.angle_deg)
    tu = (math.cos(a) * x - math.sin(a) * y) / draw.tile_m + draw.offset_m[0]
    tv = (math.sin(a) * x + math.cos(a) * y) / draw.tile_m + draw.offset_m[1]
    map_x = ((tu % 1.0) * size).astype(np.float32)
    map_y = ((tv % 1.0) * size).astype(np.float32)
    sharp = cv2.remap(tex, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    blur = cv2.remap(soft, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    texels_per_px = px_m * (size / draw.tile_m)
    w = np.clip((texels_per_px - 1.0) / 3.0, 0.0, 1.0)[..., None]
    cloth = sharp + (blur - sharp) * w
    ref = float(np.clip(np.mean(photo) / 255.0 / 0.45, 0.55, 1.3))  # the room's exposure
    light = draw.shade * ref * (1.0 - 0.15 * np.clip(y / max(draw.far_m, 1e-6), 0.0, 1.0))
    part = photo[win].astype(np.float32)
    part += (np.clip(cloth * light[..., None], 0.0, 1.0) * 255.0 - part) * cover[..., None]
    out = photo.copy()
    out[win] = np.clip(np.rint(part), 0, 255).astype(np.uint8)
    return out


# ------------------------------------------------------------------------------------- distractors

#: Everyday objects: kind -> (size ranges in metres), built by `distractor_mesh`.
DISTRACTOR_KINDS = ("can", "book", "ball", "bottle", "carton")
MIN_GAP_M = 0.02  # closest approach to the object, arm or another distractor (> the sample spacing below)
SAMPLE_SPACING_M = 0.006
MAX_DISTRACTORS = 3


@dataclass(frozen=True)
class DistractorDraw:
    """One distractor: what it is, its size and colour, and where it stands (plane metres right / forward of
    the camera's foot, turn about the plane normal)."""

    kind: str
    size_m: tuple[float, float, float]  # kind-specific: (radius|width, depth, height)
    colour: tuple[float, float, float]
    right_m: float
    forward_m: float
    yaw_deg: float

    def to_json(self) -> dict:
        d = asdict(self)
        d["size_m"], d["colour"] = list(self.size_m), list(self.colour)
        return d


def distractor_mesh(d: DistractorDraw):
    """The distractor in its own frame: origin at the bottom centre, z up (as containers are)."""
    import trimesh

    a, b, h = d.size_m
    if d.kind in ("can", "bottle"):
        m = trimesh.creation.cylinder(radius=a, height=h * (0.65 if d.kind == "bottle" else 1.0), sections=32)
        m.apply_translation((0, 0, m.bounds[1][2]))
        if d.kind == "bottle":
            neck = trimesh.creation.cylinder(radius=0.35 * a, height=0.35 * h, sections=24)
            neck.apply_translation((0, 0, 0.65 * h + 0.175 * h))
            m = trimesh.util.concatenate([m, neck])
    elif d.kind == "ball":
        m = trimesh.creation.icosphere(subdivisions=3, radius=a)
        m.apply_translation((0, 0, a))
    else:  # book lies flat, carton stands
        m = trimesh.creation.box(extents=(a, b, h))
        m.apply_translation((0, 0, h / 2))
    return m


def _draw_one(rng: np.random.Generator) -> tuple[str, tuple[float, float, float], tuple[float, float, float]]:
    kind = DISTRACTOR_KINDS[int(rng.integers(len(DISTRACTOR_KINDS)))]
    u = rng.integers(0, 4, size=3) / 3.0  # four sizes per dimension: a bounded set of meshes for the GPU caches
    size = {"can": (0.03 + 0.015 * u[0], 0.0, 0.09 + 0.05 * u[1]),
            "book": (0.15 + 0.08 * u[0], 0.2 + 0.08 * u[1], 0.02 + 0.03 * u[2]),
            "ball": (0.03 + 0.04 * u[0], 0.0, 0.0),
            "bottle": (0.03 + 0.012 * u[0], 0.0, 0.2 + 0.1 * u[1]),
            "carton": (0.07 + 0.03 * u[0], 0.05 + 0.03 * u[1], 0.15 + 0.1 * u[2])}[kind]
    colour = CLOTH_COLOURS[int(rng.integers(len(CLOTH_COLOURS)))]  # a palette: bounded render caches
    return kind, size, colour


def surface_samples(mesh, spacing: float = SAMPLE_SPACING_M) -> np.ndarray:
    """Vertices plus even surface samples about `spacing` apart: two surfaces that touch or cross always have
    a pair of samples closer than MIN_GAP_M."""
    import trimesh

    count = int(np.clip(mesh.area / spacing**2 * 4, 200, 20_000))
    pts, _ = trimesh.sample.sample_surface(mesh, count, seed=7)
    return np.concatenate([np.asarray(pts), np.asarray(mesh.vertices)])


def world_from_distractor(d: DistractorDraw | ContainerDraw | SecondHandDraw, camera_height_m: float, pitch_deg: float) -> np.ndarray:
    """4x4 CHOC-world pose of a distractor standing on the plane."""
    n, right, fwd = plane_frame(pitch_deg)
    c, s = math.cos(math.radians(d.yaw_deg)), math.sin(math.radians(d.yaw_deg))
    x = c * right + s * fwd
    m = np.eye(4)
    m[:3, :3] = np.stack([x, np.cross(n, x), n], axis=1)
    m[:3, 3] = -camera_height_m * n + d.right_m * right + d.forward_m * fwd
    return m


@functools.lru_cache(maxsize=256)
def _shape(kind: str, size: tuple[float, float, float]):
    """Mesh, surface samples, centre and bounding radius of one (kind, size): the sizes are quantised, so a
    run builds each at most once per worker."""
    d = DistractorDraw(kind, size, (0.0, 0.0, 0.0), 0.0, 0.0, 0.0)
    mesh = distractor_mesh(d)
    centre = mesh.bounds.mean(axis=0)
    return mesh, surface_samples(mesh), centre, float(np.linalg.norm(mesh.vertices - centre, axis=1).max())


class _Placer:
    """Places shapes one by one on the plane, each at least MIN_GAP_M from the keep-out samples (held object
    and arm) and from everything placed before it; a candidate that does not fit is dropped, never pushed into
    something. A candidate whose bounding sphere is MIN_GAP_M clear of everything skips the sample test."""

    def __init__(self, keep_out_world: np.ndarray, k: Intrinsics, camera_height_m: float, pitch_deg: float,
                 rows: tuple[float, float], far_m: float | None) -> None:
        from scipy.spatial import cKDTree

        keep = np.asarray(keep_out_world, dtype=np.float64).reshape(-1, 3)
        self.tree = cKDTree(keep) if len(keep) else None
        self.placed: list[tuple[np.ndarray, float, np.ndarray]] = []  # centre, radius, samples (world)
        self.k, self.h, self.pitch, self.rows, self.far_m = k, camera_height_m, pitch_deg, rows, far_m

    def place(self, rng: np.random.Generator, samples: np.ndarray, centre0: np.ndarray, radius: float, make):
        """`make(right_m, forward_m, yaw_deg)` -> the draw; samples/centre0/radius in the shape's standing frame
        (origin on the plane, z up). Up to 12 positions are tried; returns the draw or None."""
        from scipy.spatial import cKDTree

        k, h = self.k, self.h
        n, right, fwd = plane_frame(self.pitch)
        for _try in range(12):
            u = rng.uniform(0, k.width)
            v = rng.uniform(self.rows[0] * k.height, self.rows[1] * k.height)
            yaw = float(rng.uniform(-180, 180))
            ray = np.array([(u - k.cx) / k.fx, 1.0, -(v - k.cy) / k.fy])
            denom = float(ray @ n)
            if denom >= -1e-6:
                continue
            p = ray * (-h / denom)
            d = make(float(p @ right), float(p @ fwd - (-h * n) @ fwd), yaw)
            if self.far_m is not None and d.forward_m > self.far_m - 0.05:
                continue
            pose = world_from_distractor(d, h, self.pitch)
            centre = pose[:3, :3] @ centre0 + pose[:3, 3]
            world = None
            if self.far_m is not None and centre @ fwd + radius > self.far_m - 0.02:
                # all of it on the cloth: a long item (the second arm) over the far edge floats in the room view
                world = samples @ pose[:3, :3].T + pose[:3, 3]
                if float((world @ fwd).max()) > self.far_m - 0.02:
                    continue
            if self.tree is not None and self.tree.query(centre)[0] < radius + MIN_GAP_M:
                world = samples @ pose[:3, :3].T + pose[:3, 3]
                if self.tree.query(world, k=1, distance_upper_bound=MIN_GAP_M)[0].min() < MIN_GAP_M:
                    continue
            clash = False
            for c2, r2, s2 in self.placed:
                if np.linalg.norm(centre - c2) < radius + r2 + MIN_GAP_M:
                    world = samples @ pose[:3, :3].T + pose[:3, 3] if world is None else world
                    if cKDTree(s2).query(world, k=1, distance_upper_bound=MIN_GAP_M)[0].min() < MIN_GAP_M:
                        clash = True
                        break
            if clash:
                continue
            self.placed.append((centre, radius, samples @ pose[:3, :3].T + pose[:3, 3] if world is None else world))
            return d
        return None

    def place_everyday(self, rng: np.random.Generator, count: int) -> list[DistractorDraw]:
        out = []
        for _ in range(count):
            kind, size, colour = _draw_one(rng)
            _, samples, centre0, radius = _shape(kind, size)
            d = self.place(rng, samples, centre0, radius,
                           lambda r, f, y: DistractorDraw(kind, size, colour, r, f, y))  # noqa: B023 - place() calls it now
            if d is not None:
                out.append(d)
        return out


def place_distractors(rng: np.random.Generator, keep_out_world: np.ndarray, k: Intrinsics, camera_height_m: float,
                      pitch_deg: float, rows: tuple[float, float], *, count: int | None = None,
                      far_m: float | None = None) -> tuple[DistractorDraw, ...]:
    """Up to `count` (else 0..MAX_DISTRACTORS drawn) everyday distractors on the plane inside the image rows
    `rows`, each at least MIN_GAP_M from `keep_out_world` (surface samples of the held object and the arm, CHOC
    world) and from the others (`_Placer`)."""
    n_want = int(rng.integers(0, MAX_DISTRACTORS + 1)) if count is None else int(count)
    return tuple(_Placer(keep_out_world, k, camera_height_m, pitch_deg, rows, far_m).place_everyday(rng, n_want))


# ------------------------------------------------------------- other containers and a second hand

MAX_CONTAINERS = 2  # other containers of the run's library per frame: 0..MAX_CONTAINERS drawn
SECOND_HAND_PROBABILITY = 0.35  # share of (virtual-plane) frames with a second arm resting on the plane
SECOND_HAND_CLEARANCE_M = 0.002  # the resting arm's lowest point above the plane


@dataclass(frozen=True)
class ContainerDraw:
    """Another container of the run's library standing upright on the plane (its own bottom-centre origin)."""

    object_id: int
    right_m: float
    forward_m: float
    yaw_deg: float

    def to_json(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class SecondHandDraw:
    """A second arm (a grasp mesh of the run's table, without its object) resting on the plane: laid along its
    long axis, turned by `roll_deg` about it, its lowest point SECOND_HAND_CLEARANCE_M above the plane."""

    grasp_id: int
    roll_deg: float
    right_m: float
    forward_m: float
    yaw_deg: float

    def to_json(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Shape:
    """What placement needs of a mesh in its standing frame: surface samples, bounding-sphere centre and radius."""

    samples: np.ndarray
    centre: np.ndarray
    radius: float

    @classmethod
    def of(cls, samples: np.ndarray) -> "Shape":
        samples = np.asarray(samples, dtype=np.float64)
        centre = 0.5 * (samples.min(axis=0) + samples.max(axis=0))
        return cls(samples, centre, float(np.linalg.norm(samples - centre, axis=1).max()))


def resting_frame(vertices: np.ndarray, roll_deg: float) -> np.ndarray:
    """4x4 standing frame <- arm mesh: the arm's long (principal) axis along x, turned `roll_deg` about it,
    centred over the origin and lifted so its lowest vertex is SECOND_HAND_CLEARANCE_M above z = 0 (the plane).
    Pure function of the vertices: the recorded (grasp id, roll) reproduce it."""
    v = np.asarray(vertices, dtype=np.float64)
    mean = v.mean(axis=0)
    _, _, vt = np.linalg.svd(v - mean, full_matrices=False)
    axes = vt.copy()
    for i in range(3):  # fix each axis' sign by the data (SVD's sign is arbitrary): deterministic
        proj = (v - mean) @ axes[i]
        if abs(proj.max()) < abs(proj.min()):
            axes[i] = -axes[i]
    if np.linalg.det(axes) < 0:
        axes[2] = -axes[2]
    c, s = math.cos(math.radians(roll_deg)), math.sin(math.radians(roll_deg))
    roll = np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])
    rot = roll @ axes
    p = (v - mean) @ rot.T
    lo, hi = p.min(axis=0), p.max(axis=0)
    m = np.eye(4)
    m[:3, :3] = rot
    m[:3, 3] = -rot @ mean + np.array([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, SECOND_HAND_CLEARANCE_M - lo[2]])
    return m


#: The resting second arm lies within this turn of the camera's right axis (either way along it).
SECOND_HAND_MAX_TURN_DEG = 40.0


def across_view(yaw_deg: float) -> float:
    """Map a uniform yaw in [-180, 180) onto [-40, 40) or [140, 220) degrees: the arm lies across the view. Why:
    an arm lying along the line of sight is foreshortened into an upright stump that reads as a standing object."""
    t = (float(yaw_deg) % 180.0) / 90.0 - 1.0
    return SECOND_HAND_MAX_TURN_DEG * t + (180.0 if yaw_deg < 0 else 0.0)


def world_from_second_hand(d: SecondHandDraw, vertices: np.ndarray, camera_height_m: float,
                           pitch_deg: float) -> np.ndarray:
    """4x4 CHOC-world pose of the resting second arm's mesh (the grasp mesh as read, in its own coordinates)."""
    return world_from_distractor(d, camera_height_m, pitch_deg) @ resting_frame(vertices, d.roll_deg)


@dataclass(frozen=True)
class Clutter:
    """One frame's clutter draws, as recorded in the manifest (`extra.distractors`, `extra.distractor_containers`,
    `extra.second_hand`)."""

    everyday: tuple[DistractorDraw, ...] = ()
    containers: tuple[ContainerDraw, ...] = ()
    second_hand: SecondHandDraw | None = None


def place_clutter(rng: np.random.Generator, keep_out_world: np.ndarray, k: Intrinsics, camera_height_m: float,
                  pitch_deg: float, rows: tuple[float, float], *, far_m: float | None = None,
                  everyday: bool = True, containers: tuple[int, ...] = (), container_shape=None,
                  hands: tuple[int, ...] = (), hand_shape=None, hand_probability: float = SECOND_HAND_PROBABILITY,
                  ) -> Clutter:
    """Everyday objects (0..MAX_DISTRACTORS), other containers (0..MAX_CONTAINERS distinct ids drawn from `containers`;
    `container_shape(id)` -> Shape standing on its bottom) and, with `hand_probability`, a second arm (a grasp
    id drawn from `hands`; `hand_shape(id)` -> (vertices, surface samples) of its mesh as read), in that order, all through
    one `_Placer`: nothing comes within MIN_GAP_M of the held object, its arm or each other. The draw order is
    fixed, and a part with no candidates draws nothing (so switching it off leaves the others' draws alone)."""
    placer = _Placer(keep_out_world, k, camera_height_m, pitch_deg, rows, far_m)
    ev = tuple(placer.place_everyday(rng, int(rng.integers(0, MAX_DISTRACTORS + 1)))) if everyday else ()
    cont: list[ContainerDraw] = []
    if containers:
        n = min(int(rng.integers(0, MAX_CONTAINERS + 1)), len(containers))
        for i in rng.choice(len(containers), size=n, replace=False):  # no container twice in one frame
            oid = int(containers[int(i)])
            sh = container_shape(oid)
            d = placer.place(rng, sh.samples, sh.centre, sh.radius, lambda r, f, y: ContainerDraw(oid, r, f, y))  # noqa: B023 - called now
            if d is not None:
                cont.append(d)
    hand = None
    if hands and rng.random() < hand_probability:
        gid = int(hands[int(rng.integers(len(hands)))])
        roll = float(rng.uniform(0.0, 360.0))
        vertices, samples = hand_shape(gid)
        rest = resting_frame(vertices, roll)
        sh = Shape.of(np.asarray(samples, dtype=np.float64) @ rest[:3, :3].T + rest[:3, 3])
        hand = placer.place(rng, sh.samples, sh.centre, sh.radius,
                            lambda r, f, y: SecondHandDraw(gid, roll, r, f, across_view(y)))
    return Clutter(ev, tuple(cont), hand)


def distractor_mesh_cached(d: DistractorDraw):
    """The (shared, cached) mesh of a distractor's kind and size."""
    return _shape(d.kind, d.size_m)[0]


def clutter_json(draws, labels_mode: str) -> dict:
    """A frame's clutter draws for its manifest row: `distractors` (everyday objects), `distractor_containers`
    (with `distractor_labels`, how they are labelled) and `second_hand`; each key only when drawn."""
    everyday = [d.to_json() for d in draws if not isinstance(d, (ContainerDraw, SecondHandDraw))]
    containers = [d.to_json() for d in draws if isinstance(d, ContainerDraw)]
    hands = [d.to_json() for d in draws if isinstance(d, SecondHandDraw)]
    out: dict = {}
    if everyday:
        out["distractors"] = everyday
    if containers:
        out["distractor_containers"] = containers
        out["distractor_labels"] = labels_mode
    if hands:
        out["second_hand"] = hands[0]
    return out
