"""Clutter around the held container: everyday objects, other containers and a resting second arm.

Why: the thesis traced real-image failures to what training never showed (cluttered tables). Everything here is
drawn from the frame's own generator (`draw_*`, recorded in the manifest) and applied by pure functions, so a
frame stays reproducible from (seed, index). The tablecloth clutter stands on is `chocaff.scene.tablecloth`, the
plane's geometry `chocaff.scene.plane`.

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

import numpy as np

from chocaff._compat import moved
from chocaff.core.camera import Intrinsics
from chocaff.scene.plane import plane_frame
from chocaff.scene.tablecloth import CLOTH_COLOURS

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


__getattr__ = moved(__name__, "chocaff.scene.tablecloth", "chocaff.scene.plane", renames={"_plane_map": "plane_map"})
