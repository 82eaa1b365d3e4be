"""An independent label oracle: CPU ray casting (embree through trimesh), no OpenGL, no chocaff code.

The renderers under test draw labels with OpenGL from poses built by chocaff's
pose module. This oracle shares neither: it derives camera rays and object
placement directly from the conventions stated in CHOC-FORMAT.md (section 1 and
"Pose conventions" in section 2) and reads its inputs with third-party readers
only (json for annotations, pxr for the labelled USD, trimesh for grasp GLBs):

* the camera sits at the Blender world origin looking along +y, z up, x right;
  a pixel (col i, row j) is sampled at its centre (i + 0.5, j + 0.5), with
  u = fx x/z + cx and v = fy y/z + cy (image rows grow downwards, towards world -z);
* for hand images  world_from_object = T(location) R(quat) Rz(angle) [Rz(180 deg) if flip_box]
  and world_from_hand = T(location) R(quat) Rz(angle); the angle is the
  annotation's `initial_rotation`, else CHOC's grasp-id table; table-top images
  (grasp_id null) have none; annotations made without it ("none") use 0;
* classes 0 background, 1 graspable, 2 contain, 3 arm; mask values 50 box,
  100 nonstem, 150 stem, 200 hand+forearm; depth = camera z (world y here).

One ray per pixel; the nearest surface hit wins (a depth test), and both sides of
every triangle count (the renderers draw without back-face culling, so the inside
of an open container shows). Rays are cast in each mesh's own frame, so one
embree scene per mesh serves every frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation
from trimesh.ray.ray_pyembree import RayMeshIntersector

#: CHOC-FORMAT.md section 1: the CHOC camera at 640x480.
CHOC_CAMERA = (605.408875, 604.509033, 320.0, 240.0, 640, 480)
MASK_BY_CATEGORY = {"box": 50, "nonstem": 100, "stem": 150}
MASK_HAND = 200
CLASS_BY_SUBSET = {"graspable": 1, "contain": 2}
ARM = 3


@dataclass(frozen=True)
class Camera:
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @classmethod
    def choc(cls, width: int = 640, height: int = 480) -> "Camera":
        """CHOC's camera for images of another size: the same view, resampled."""
        fx, fy, cx, cy, w, h = CHOC_CAMERA
        sx, sy = width / w, height / h
        return cls(fx * sx, fy * sy, cx * sx, cy * sy, width, height)

    def pixel_centres(self) -> np.ndarray:
        """(H*W, 2) sample points (u, v), row-major."""
        u, v = np.meshgrid(np.arange(self.width) + 0.5, np.arange(self.height) + 0.5)
        return np.stack([u.ravel(), v.ravel()], axis=1)

    def rays(self, uv: np.ndarray) -> np.ndarray:
        """World-frame directions (N, 3) through image points (u, v), scaled so that their y (depth) is 1."""
        right = (uv[:, 0] - self.cx) / self.fx  # world +x
        down = (uv[:, 1] - self.cy) / self.fy  # world -z
        return np.stack([right, np.ones_like(right), -down], axis=1)


@dataclass(frozen=True)
class ObjectModel:
    mesh: trimesh.Trimesh  # object frame, metres
    labels: np.ndarray  # (n_faces,) uint8: 1 graspable, 2 contain
    category: str
    object_id: "int | None"  # None: the file records none (a run numbers it)


@lru_cache(maxsize=64)
def read_labelled_usd(path: str) -> ObjectModel:
    """The Mesh prim of a labelled USD and its `affordance` GeomSubsets, read with pxr alone."""
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(path))
    if UsdGeom.GetStageUpAxis(stage) != UsdGeom.Tokens.z:
        raise ValueError(f"{path}: the oracle expects upAxis Z (CHOC objects are z up)")
    prims = [UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    if len(prims) != 1:
        raise ValueError(f"{path}: the oracle expects one Mesh prim, found {len(prims)}")
    um = prims[0]
    if not (np.asarray(um.GetFaceVertexCountsAttr().Get()) == 3).all():
        raise ValueError(f"{path}: the oracle expects a triangle mesh")
    faces = np.asarray(um.GetFaceVertexIndicesAttr().Get(), dtype=np.int64).reshape(-1, 3)
    points = np.asarray(um.GetPointsAttr().Get(), dtype=np.float64)
    xf = np.asarray(um.ComputeLocalToWorldTransform(Usd.TimeCode.Default()), dtype=np.float64)  # row vectors
    points = (points @ xf[:3, :3] + xf[3, :3]) * float(UsdGeom.GetStageMetersPerUnit(stage))
    labels = np.zeros(len(faces), np.uint8)
    for subset in UsdGeom.Subset.GetGeomSubsets(um, UsdGeom.Tokens.face, "affordance"):
        labels[np.asarray(subset.GetIndicesAttr().Get(), dtype=np.int64)] = CLASS_BY_SUBSET[subset.GetPrim().GetName()]
    if (labels == 0).any():
        raise ValueError(f"{path}: {int((labels == 0).sum())} faces are in no affordance subset")
    custom = um.GetPrim().GetCustomData()
    return ObjectModel(trimesh.Trimesh(points, faces, process=False), labels, str(custom["category"]),
                       int(custom["object_id"]) if "object_id" in custom else None)


@lru_cache(maxsize=512)
def read_grasp_glb(path: str) -> trimesh.Trimesh:
    """A grasp's hand+forearm mesh, expressed in its object's frame (metres)."""
    return trimesh.load(str(path), force="mesh", process=False)


def _rz(angle: float) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.from_euler("z", angle).as_matrix()
    return m


def alignment_angle(annotation: dict, *, convention: str = "choc", angle_table: "dict | None" = None) -> float:
    if annotation.get("grasp_id") is None or convention == "none":
        return 0.0
    if annotation.get("initial_rotation") is not None:
        return float(annotation["initial_rotation"])
    return float(angle_table[str(annotation["grasp_id"])])


def placements(annotation: dict, *, convention: str = "choc",
               angle_table: "dict | None" = None) -> tuple[np.ndarray, "np.ndarray | None"]:
    """(world_from_object, world_from_hand or None) for a CHOC annotation dict."""
    w, x, y, z = annotation["pose_quaternion_wxyz"]
    base = np.eye(4)
    base[:3, :3] = Rotation.from_quat([x, y, z, w]).as_matrix()  # scipy wants the scalar last; normalises
    base[:3, 3] = annotation["location_xyz"]
    aligned = base @ _rz(alignment_angle(annotation, convention=convention, angle_table=angle_table))
    hand = aligned if annotation.get("grasp_id") is not None else None
    obj = aligned @ _rz(math.pi) if annotation.get("flip_box") else aligned
    return obj, hand


_INTERSECTORS: dict[int, tuple[trimesh.Trimesh, RayMeshIntersector]] = {}


def _intersector(mesh: trimesh.Trimesh) -> RayMeshIntersector:
    """One embree scene per mesh object (the readers above cache the meshes, so ids stay valid)."""
    got = _INTERSECTORS.get(id(mesh))
    if got is None or got[0] is not mesh:
        got = _INTERSECTORS[id(mesh)] = (mesh, RayMeshIntersector(mesh))
    return got[1]


@dataclass(frozen=True)
class Part:
    """One mesh placed in the world, with the class and instance its faces get."""

    mesh: trimesh.Trimesh
    world_from_mesh: np.ndarray
    face_class: np.ndarray  # (n_faces,) uint8
    instance: int


def object_part(obj: ObjectModel, world_from_object: np.ndarray) -> Part:
    return Part(obj.mesh, world_from_object, obj.labels, 1)


def hand_part(hand: trimesh.Trimesh, world_from_hand: np.ndarray) -> Part:
    return Part(hand, world_from_hand, np.full(len(hand.faces), ARM, np.uint8), 2)


@dataclass(frozen=True)
class Samples:
    """Per sample point: cls 0..3, instance 0 none / 1 object / 2 hand, depth_m camera z (0 = nothing)."""

    cls: np.ndarray
    instance: np.ndarray
    depth_m: np.ndarray

    def image(self, camera: Camera) -> "Samples":
        shape = (camera.height, camera.width)
        return Samples(self.cls.reshape(shape), self.instance.reshape(shape), self.depth_m.reshape(shape))


def cast(camera: Camera, parts: "list[Part]", uv: "np.ndarray | None" = None) -> Samples:
    """The nearest hit of each ray through the points `uv` (default: every pixel centre, as images)."""
    image = uv is None
    uv = camera.pixel_centres() if image else np.asarray(uv, dtype=np.float64)
    dirs = camera.rays(uv)
    n = len(uv)
    cls = np.zeros(n, np.uint8)
    inst = np.zeros(n, np.uint8)
    depth = np.full(n, np.inf)
    for part in parts:
        m = np.asarray(part.world_from_mesh, dtype=np.float64)
        r, t = m[:3, :3], m[:3, 3]
        origins = np.broadcast_to(-r.T @ t, dirs.shape)  # the camera (world origin) in the mesh frame
        loc, ray, tri = _intersector(part.mesh).intersects_location(np.ascontiguousarray(origins), dirs @ r,
                                                                     multiple_hits=False)
        if len(ray) == 0:
            continue
        z = (loc @ r.T + t)[:, 1]
        nearer = z < depth[ray]
        ray, tri, z = ray[nearer], tri[nearer], z[nearer]
        depth[ray] = z
        cls[ray] = part.face_class[tri]
        inst[ray] = part.instance
    depth[~np.isfinite(depth)] = 0.0
    out = Samples(cls, inst, depth)
    return out.image(camera) if image else out


def on_edge(camera: Camera, parts: "list[Part]", pixels: np.ndarray, margin_px: float,
            depth_tol_m: float) -> np.ndarray:
    """For pixels (N, 2) as (row, col): True where moving the sample point by up to `margin_px`
    changes what the ray sees (another class or instance, or depth by more than `depth_tol_m`):
    the pixel centre lies within the rasteriser's precision of a silhouette or class edge."""
    pixels = np.asarray(pixels).reshape(-1, 2)
    centre = np.stack([pixels[:, 1] + 0.5, pixels[:, 0] + 0.5], axis=1).astype(np.float64)
    ref = cast(camera, parts, centre)
    edge = np.zeros(len(pixels), bool)
    for du, dv in ((-1, -1), (-1, 1), (1, -1), (1, 1), (-1, 0), (1, 0), (0, -1), (0, 1)):
        s = cast(camera, parts, centre + margin_px * np.array([du, dv]))
        edge |= (s.cls != ref.cls) | (s.instance != ref.instance) | (np.abs(s.depth_m - ref.depth_m) > depth_tol_m)
    return edge


def beside_an_edge(oracle: "list[np.ndarray]", pixels: np.ndarray, rendered: "tuple[np.ndarray, np.ndarray] | None" = None) -> np.ndarray:
    """For pixels (N, 2) as (row, col): True where the oracle's 3x3 neighbourhood spans an edge (more than one
    value in any of the `oracle` images) and, given `rendered` = (rendered image, oracle image of the same
    kind), the rendered value occurs in that neighbourhood of the oracle image.

    This covers what the jitter test of `on_edge` cannot: a surface seen exactly edge-on (a thin rim or wall
    at grazing incidence) that the rasteriser covers but a float32 ray-triangle test misses at every nearby
    sample. The rendered pixel then still shows a value the oracle sees one pixel away."""
    pixels = np.asarray(pixels).reshape(-1, 2)
    h, w = oracle[0].shape
    out = np.zeros(len(pixels), bool)
    for n, (r, c) in enumerate(pixels):
        window = (slice(max(r - 1, 0), min(r + 2, h)), slice(max(c - 1, 0), min(c + 2, w)))
        edge = any(np.ptp(img[window]) > 0 for img in oracle)
        if edge and rendered is not None:
            edge = bool((rendered[1][window] == rendered[0][r, c]).any())
        out[n] = edge
    return out
