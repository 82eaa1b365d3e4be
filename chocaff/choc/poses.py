"""The CHOC annotation record and all pose maths (the only pose-conversion module).

Conventions (CHOC-FORMAT.md section 2):

* Blender world: x right, y forward (away from the camera), z up; the camera sits
  at the world origin looking along +y.
* OpenGL camera: x right, y up, looking down -z (pyrender, `renderers/`).
  OpenCV camera: x right, y down, looking down +z (pixels = K @ X / Z).
* For hand images the CHOC renderer rotates both the object and the hand mesh
  about the object z axis by the grasp's *alignment angle* before applying the
  annotated pose, and turns a box a further 180 degrees when `flip_box` is set:

      world_from_object = T(location) R(quat) Rz(angle) [Rz(pi) if flip_box]
      world_from_hand   = T(location) R(quat) Rz(angle)

  `AlignmentConvention.CHOC` applies that angle (annotation `initial_rotation`,
  else the bundled grasp-id table); `AlignmentConvention.NONE` is for
  annotations produced without it (the toolkit's own "camera from object").

Everything is in metres; matrices are 4x4 float64 numpy arrays.
"""

from __future__ import annotations

from chocaff._compat import renamed

import math
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from chocaff.core import atomic
from chocaff.core.errors import ChocaffError
from chocaff.core.jsonio import as_integer, as_number, as_numbers, field_error, read_json
from chocaff.core.limits import check_grasp_id, check_object_id
from chocaff.core.vectors import vec3, vec4

#: Annotation keys this module understands (anything else is kept in `extra`).
KNOWN_FIELDS = (
    "background_id", "flip_box", "grasp_id", "location_xyz", "object_id",
    "pose_quaternion_wxyz", "occlusion_ratio", "initial_rotation",
)
_REQUIRED = ("background_id", "flip_box", "grasp_id", "location_xyz", "object_id", "pose_quaternion_wxyz")


class AlignmentConvention(str, Enum):
    """Whether the grasp alignment angle is part of the object/hand pose."""

    CHOC = "choc"  # the CHOC renderer's convention: Rz(angle) baked in before the pose
    NONE = "none"  # annotations made without it (angle always 0)

    @classmethod
    def parse(cls, value: "str | AlignmentConvention") -> "AlignmentConvention":
        if isinstance(value, cls):
            return value
        try:
            return cls(str(value).strip().lower())
        except ValueError:
            raise ChocaffError(f"unknown alignment convention {value!r} (expected choc or none)") from None


class CameraConvention(str, Enum):
    """Camera axes: OpenGL (y up, looks down -z) or OpenCV (y down, looks down +z)."""

    OPENGL = "opengl"
    OPENCV = "opencv"

    @classmethod
    def parse(cls, value: "str | CameraConvention") -> "CameraConvention":
        if isinstance(value, cls):
            return value
        try:
            return cls(str(value).strip().lower())
        except ValueError:
            raise ChocaffError(f"unknown camera convention {value!r} (expected opengl or opencv)") from None


@dataclass(frozen=True)
class Annotation:
    """One CHOC per-image annotation (annotations/<batch>/<index>.json)."""

    background_id: str
    flip_box: bool
    grasp_id: int | None
    location_xyz: tuple[float, float, float]
    pose_quaternion_wxyz: tuple[float, float, float, float]
    object_id: int
    occlusion_ratio: float | None = None
    initial_rotation: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def has_hand(self) -> bool:
        return self.grasp_id is not None


# --------------------------------------------------------------------------- reading / writing


def _fail(path: "str | Path | None", key: str, problem: str) -> ChocaffError:
    return field_error(path, key, problem, "annotation field")


def _number(value: Any, path, key: str) -> float:
    return as_number(value, path, key, "annotation field")


def _integer(value: Any, path, key: str) -> int:
    return as_integer(value, path, key, "annotation field")


def _vector(value: Any, n: int, path, key: str) -> tuple[float, ...]:
    return as_numbers(value, n, path, key, "annotation field")


def annotation_from_json(data: Any, path: "str | Path | None" = None) -> Annotation:
    """Validate a parsed annotation dict; errors name `path` and the offending field."""
    if not isinstance(data, dict):
        raise ChocaffError(f"annotation must be a JSON object, found {type(data).__name__}", path)
    missing = [k for k in _REQUIRED if k not in data]
    if missing:
        raise _fail(path, missing[0], "missing" + (f" (also missing: {', '.join(missing[1:])})" if missing[1:] else ""))
    bg = data["background_id"]
    if not isinstance(bg, str) or not bg:
        raise _fail(path, "background_id", f"expected a file name, found {bg!r}")
    flip = data["flip_box"]
    if not isinstance(flip, bool):
        raise _fail(path, "flip_box", f"expected true or false, found {flip!r}")
    grasp = data["grasp_id"]
    grasp_id = None if grasp is None else check_grasp_id(_integer(grasp, path, "grasp_id"), "annotation field 'grasp_id'", path)
    location = _vector(data["location_xyz"], 3, path, "location_xyz")
    quat = _vector(data["pose_quaternion_wxyz"], 4, path, "pose_quaternion_wxyz")
    if math.sqrt(sum(q * q for q in quat)) < 1e-6:
        raise _fail(path, "pose_quaternion_wxyz", "zero quaternion")
    object_id = check_object_id(_integer(data["object_id"], path, "object_id"), "annotation field 'object_id'", path)
    occ = data.get("occlusion_ratio")
    occlusion = None if occ is None else _number(occ, path, "occlusion_ratio")
    rot = data.get("initial_rotation")
    initial = None if rot is None else _number(rot, path, "initial_rotation")
    extra = {k: v for k, v in data.items() if k not in KNOWN_FIELDS}
    return Annotation(bg, flip, grasp_id, vec3(location), vec4(quat), object_id, occlusion, initial, extra)


def read_annotation(path: "str | Path") -> Annotation:
    return annotation_from_json(read_json(path, "annotation JSON"), Path(path))


def annotation_to_json(a: Annotation) -> dict[str, Any]:
    """The CHOC JSON dict; optional fields only when set, unknown fields preserved."""
    out: dict[str, Any] = dict(a.extra)
    out.update(
        background_id=a.background_id,
        flip_box=bool(a.flip_box),
        grasp_id=a.grasp_id,
        location_xyz=[float(v) for v in a.location_xyz],
        object_id=int(a.object_id),
        pose_quaternion_wxyz=[float(v) for v in a.pose_quaternion_wxyz],
    )
    if a.occlusion_ratio is not None:
        out["occlusion_ratio"] = float(a.occlusion_ratio)
    if a.initial_rotation is not None:
        out["initial_rotation"] = float(a.initial_rotation)
    return out


def write_annotation(path: "str | Path", a: Annotation) -> None:
    atomic.write_json(path, annotation_to_json(a))


# --------------------------------------------------------------------------- alignment table


def read_alignment_table(path: "str | Path | None" = None) -> dict[int, float]:
    """grasp id -> alignment angle (radians); default: CHOC's own table (288 grasps).

    Reading is `chocaff.choc.tables`' job (one search order for every CHOC table);
    this stays for callers that hold a path.
    """
    from chocaff.choc import tables

    if path is None:
        return dict(tables.read_angle_table(None).angles)
    return tables.parse_angle_table(read_json(path, "alignment-angle table"), Path(path))


def alignment_angle(
    a: Annotation,
    table: "Mapping[int, float] | None" = None,
    *,
    convention: "AlignmentConvention | str" = AlignmentConvention.CHOC,
) -> float:
    """The Rz angle (radians) baked into object and hand before the pose; 0 for table-top images."""
    if AlignmentConvention.parse(convention) is AlignmentConvention.NONE or a.grasp_id is None:
        return 0.0
    if a.initial_rotation is not None:
        return float(a.initial_rotation)
    table = read_alignment_table() if table is None else table
    try:
        return float(table[int(a.grasp_id)])
    except KeyError:
        raise ChocaffError(f"unknown grasp id {a.grasp_id} (no alignment angle in the grasp table)") from None


# --------------------------------------------------------------------------- elementary transforms


def quaternion_matrix(wxyz: Sequence[float]) -> np.ndarray:
    """3x3 rotation of a (normalised) w-first quaternion."""
    w, x, y, z = np.asarray(wxyz, dtype=np.float64) / np.linalg.norm(wxyz)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def rotation_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    m = np.eye(4)
    m[:2, :2] = [[c, -s], [s, c]]
    return m


def translation(xyz: Sequence[float]) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = xyz
    return m


def rigid(rotation: np.ndarray, t: Sequence[float]) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = rotation
    m[:3, 3] = t
    return m


def rotation_x(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def quaternion_wxyz(rotation: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (w first, w >= 0) of a 3x3 rotation."""
    x, y, z, w = Rotation.from_matrix(np.asarray(rotation, dtype=np.float64)).as_quat()
    q = np.array([w, x, y, z])
    if q[0] < 0:
        q = -q
    return vec4(q)


def transform(m: np.ndarray, points: np.ndarray) -> np.ndarray:
    return np.asarray(points) @ m[:3, :3].T + m[:3, 3]


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector a onto unit vector b (keeps the turn about a as it was)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    axis = np.cross(a, b)
    s, c = float(np.linalg.norm(axis)), float(np.clip(a @ b, -1.0, 1.0))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        perp = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
        return Rotation.from_rotvec(math.pi * perp / np.linalg.norm(perp)).as_matrix()
    return Rotation.from_rotvec(axis / s * math.atan2(s, c)).as_matrix()


def pixel_ray_world(u: float, v: float, k: Any) -> np.ndarray:
    """Unit ray (Blender world) through pixel position (u, v): x right, y forward, z up."""
    d = np.array([(u - k.cx) / k.fx, 1.0, -(v - k.cy) / k.fy])
    return d / np.linalg.norm(d)


def invert_rigid(m: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform (exact transpose, no general inverse)."""
    r = m[:3, :3]
    out = np.eye(4)
    out[:3, :3] = r.T
    out[:3, 3] = -r.T @ m[:3, 3]
    return out


#: OpenGL camera from Blender world: Rx(-90 deg); world +y -> camera -z, world +z -> camera +y.
OPENGL_FROM_WORLD = np.array([[1.0, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]])
#: OpenCV camera from OpenGL camera (flip y and z); its own inverse.
OPENCV_FROM_OPENGL = np.diag([1.0, -1.0, -1.0, 1.0])
OPENCV_FROM_WORLD = OPENCV_FROM_OPENGL @ OPENGL_FROM_WORLD


def camera_from_world(convention: "CameraConvention | str" = CameraConvention.OPENGL) -> np.ndarray:
    conv = CameraConvention.parse(convention)
    return (OPENGL_FROM_WORLD if conv is CameraConvention.OPENGL else OPENCV_FROM_WORLD).copy()


def world_to_camera(world_from_x: np.ndarray, convention: "CameraConvention | str" = "opengl") -> np.ndarray:
    """camera_from_x for a pose given in Blender world coordinates."""
    return camera_from_world(convention) @ world_from_x


def camera_to_world(camera_from_x: np.ndarray, convention: "CameraConvention | str" = "opengl") -> np.ndarray:
    """world_from_x for a pose given in camera coordinates."""
    return invert_rigid(camera_from_world(convention)) @ camera_from_x


def opengl_to_opencv(camera_from_x: np.ndarray) -> np.ndarray:
    return OPENCV_FROM_OPENGL @ camera_from_x


def opencv_to_opengl(camera_from_x: np.ndarray) -> np.ndarray:
    return OPENCV_FROM_OPENGL @ camera_from_x


def convert_camera(camera_from_x: np.ndarray, src: "CameraConvention | str", dst: "CameraConvention | str") -> np.ndarray:
    if CameraConvention.parse(src) is CameraConvention.parse(dst):
        return np.array(camera_from_x, dtype=np.float64)
    return OPENCV_FROM_OPENGL @ camera_from_x


# --------------------------------------------------------------------------- annotation poses


def blender_pose(a: Annotation) -> np.ndarray:
    """T(location) R(quat): the annotated placement in Blender world, metres (no alignment)."""
    return rigid(quaternion_matrix(a.pose_quaternion_wxyz), a.location_xyz)


def world_from_hand(
    a: Annotation,
    *,
    alignment: "AlignmentConvention | str" = AlignmentConvention.CHOC,
    table: "Mapping[int, float] | None" = None,
) -> np.ndarray:
    """Hand+forearm mesh (given in its object's frame) to Blender world."""
    return blender_pose(a) @ rotation_z(alignment_angle(a, table, convention=alignment))


def world_from_object(
    a: Annotation,
    *,
    alignment: "AlignmentConvention | str" = AlignmentConvention.CHOC,
    table: "Mapping[int, float] | None" = None,
    origin_offset: "Sequence[float] | None" = None,
) -> np.ndarray:
    """Object mesh (origin bottom centre, z up) to Blender world.

    `origin_offset` (metres, object frame) moves the origin first, e.g. (0, 0, h/2)
    for a bounding-box-centred model as the CHOC toolkit uses.
    """
    m = world_from_hand(a, alignment=alignment, table=table)
    if a.flip_box:
        m = m @ rotation_z(math.pi)
    if origin_offset is not None:
        m = m @ translation(origin_offset)
    return m


def camera_from_object(
    a: Annotation,
    *,
    convention: "CameraConvention | str" = CameraConvention.OPENGL,
    alignment: "AlignmentConvention | str" = AlignmentConvention.CHOC,
    table: "Mapping[int, float] | None" = None,
    origin_offset: "Sequence[float] | None" = None,
) -> np.ndarray:
    return world_to_camera(
        world_from_object(a, alignment=alignment, table=table, origin_offset=origin_offset), convention
    )


def camera_from_hand(
    a: Annotation,
    *,
    convention: "CameraConvention | str" = CameraConvention.OPENGL,
    alignment: "AlignmentConvention | str" = AlignmentConvention.CHOC,
    table: "Mapping[int, float] | None" = None,
) -> np.ndarray:
    if a.grasp_id is None:
        raise ChocaffError(f"table-top annotation (object {a.object_id}) has no hand")
    return world_to_camera(world_from_hand(a, alignment=alignment, table=table), convention)


def project_world_points(points_world: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Pixel positions (N,2) of Blender-world points (N,3) seen by the CHOC camera at the world origin."""
    return project_points(transform(camera_from_world("opencv"), points_world), k, "opencv")


def project_points(points_camera: np.ndarray, k: np.ndarray, convention: "CameraConvention | str" = "opengl") -> np.ndarray:
    """Continuous pixel coordinates (N,2) of camera-frame points (N,3): u = fx x/z + cx, v = fy y/z + cy
    (OpenCV axes), image corner at (0, 0), so pixel (col i, row j) has its centre at (i + 0.5, j + 0.5),
    the same as the GL rasteriser and Blender."""
    p = np.asarray(points_camera, dtype=np.float64)
    if CameraConvention.parse(convention) is CameraConvention.OPENGL:
        p = p * np.array([1.0, -1.0, -1.0])
    uvw = p @ np.asarray(k, dtype=np.float64).T
    return uvw[:, :2] / uvw[:, 2:3]


def pose_fields(a: Annotation, angle: float) -> dict[str, Any]:
    """The annotation's pose fields plus the alignment angle used, for manifests."""
    return {
        "location_xyz": [float(v) for v in a.location_xyz],
        "pose_quaternion_wxyz": [float(v) for v in a.pose_quaternion_wxyz],
        "flip_box": bool(a.flip_box),
        "alignment_angle": float(angle),
    }


# --------------------------------------------------------------------------- NOCS (normalised object coordinates)


def space_diagonal(width: float, height: float, depth: float) -> float:
    """The object's NOCS scale: the space diagonal of its box (CHOC toolkit `get_space_dag`), metres."""
    return math.sqrt(float(width) ** 2 + float(height) ** 2 + float(depth) ** 2)


def nocs_from_object(
    a: Annotation,
    height: float,
    *,
    alignment: "AlignmentConvention | str" = AlignmentConvention.CHOC,
    table: "Mapping[int, float] | None" = None,
) -> np.ndarray:
    """Rigid map from the rendered mesh frame to CHOC's NOCS frame (metres, not yet normalised).

    CHOC's NOCS frame is the one in which the CHOC toolkit reads a NOCS map: its
    camera-from-object pose is T(location) R(quat) T(0, 0, height/2), without the grasp
    alignment angle or the box flip (the CHOC renderer drew NOCS from the meshes with
    the angle already baked in). So NOCS coordinates are the mesh's after
    Rz(angle) [Rz(pi) if flip_box], moved down by height/2: centred on the box, z up.
    Defined as toolkit_pose^-1 @ camera_from_object so the two can never drift apart.
    """
    toolkit = camera_from_object(a, alignment=AlignmentConvention.NONE, origin_offset=(0.0, 0.0, float(height) / 2))
    return invert_rigid(toolkit) @ camera_from_object(a, alignment=alignment, table=table)


def nocs_matrix(
    a: Annotation,
    dims_whd: Sequence[float],
    *,
    alignment: "AlignmentConvention | str" = AlignmentConvention.CHOC,
    table: "Mapping[int, float] | None" = None,
) -> np.ndarray:
    """Affine 4x4 from mesh coordinates to NOCS values: nocs_frame / space diagonal + 0.5 (0..1 per channel).

    `dims_whd` = (width, height, depth): the object table's x, z and y extents in
    metres (CHOC's `object_datastructure.json` fields; height is the vertical extent).
    The CHOC toolkit decodes a pixel as (value / 255 - 0.5) * space diagonal.
    """
    w, h, d = (float(v) for v in dims_whd)
    diag = space_diagonal(w, h, d)
    if not diag > 0:
        raise ChocaffError(f"object {a.object_id}: NOCS needs positive dimensions, found {w}, {h}, {d}")
    scale = np.diag([1.0 / diag, 1.0 / diag, 1.0 / diag, 1.0])
    return translation((0.5, 0.5, 0.5)) @ scale @ nocs_from_object(a, h, alignment=alignment, table=table)


__getattr__ = renamed(__name__, {"load_alignment_table": "read_alignment_table"})  # 0.1's verbs, for one release
