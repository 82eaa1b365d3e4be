"""CHOC-style pose sampler: where the container (and the arm holding it) goes in each new frame.

Pure functions of a numpy Generator (the caller seeds it from the run seed and
frame index), the object geometry, the background's support plane and the
camera. The output is a CHOC annotation (CHOC-FORMAT.md section 2): Blender
world, camera at the origin looking along +y, z up.

The support plane. A background says the camera sits `h` metres above a
horizontal plane and looks down by `pitch`. In the camera-aligned CHOC world
that plane has the unit normal n = (0, -sin pitch, cos pitch) and n . p = -h, so
a point's height above it is n . p + h.

Hand-held frames: the object centre is 0.4-1.5 m from the camera (configurable),
every object point (and every arm point) is above the plane, and the pose is an
"offering" pose: upright, the grasp's alignment angle turning the forearm towards
the camera (annotation `initial_rotation`, always written), then a random tilt.
Open containers (cups, glasses: `ObjectGeometry.open_top`) are, in most frames
(`offer_share`), tilted with their opening toward the camera, as people hold a
cup out to show it in CHOC: relative to the line of sight the object's z axis
leans `offer_tilt_deg` toward the camera from the side-on view (measured from
"up" = the support plane's normal, so the camera looks down into the cavity as
it does on a table), with a small sideways roll; the rest keep the upright
random tilt. Without this the cavity (class contain) is almost never seen.
Table-top frames: the object stands upright on the plane (its bottom centre on
the plane, its z axis along n), random yaw.

Clipping: the object's hull points are projected with the intrinsics; the clip
fraction is the share of their bounding box outside the image. Poses whose
clip fraction exceeds `max_clip` are resampled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from chocaff.core.camera import Intrinsics
from chocaff.core.errors import ChocaffError
from chocaff.core.limits import MAX_FRAMES, check_frames
from chocaff.core.vectors import vec3
from chocaff.choc.poses import (Annotation, camera_from_object, pixel_ray_world, project_points,
                                quaternion_wxyz, rigid, rotation_between, rotation_x, rotation_z, transform,
                                world_from_object, world_to_camera)


@dataclass(frozen=True)
class SamplerConfig:
    hand_distance_m: tuple[float, float] = (0.4, 1.5)  # camera to object (bounding-box) centre
    table_distance_m: tuple[float, float] = (0.4, 1.5)
    max_clip: float = 0.0  # share of the projected object box allowed outside the image
    margin_px: float = 2.0  # the box must stay this far inside the border (when max_clip is 0)
    tilt_deg: float = 25.0  # hand-held: random tilt about the camera-facing axes, uniform +- this
    yaw_deg: float = 30.0  # hand-held: random turn about the vertical, uniform +- this
    clearance_m: float = 0.03  # hand-held: lowest object point at least this far above the plane
    arm_leaves_frame: bool = True  # hand-held: the arm's far end lies outside the image (no cut-off arm in view)
    offer_share: float = 0.95  # hand-held open containers: share of frames with the opening turned to the camera
    offer_tilt_deg: tuple[float, float] = (25.0, 60.0)  # ... lean toward the camera from the side-on view
    offer_roll_deg: float = 20.0  # ... sideways swing of that lean about the line of sight, uniform +- this
    offer_max_tilt_deg: float = 70.0  # ... never more than this from upright (the support plane's normal)
    offer_yaw_deg: float = 60.0  # ... turn about the object axis, uniform +- this: wider, so the forearm can swing
    #     to the side (a wrist turn) rather than only dip under the cup as the opening leans toward the camera
    max_tries: int = 400

    def to_json(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


@dataclass(frozen=True)
class ObjectGeometry:
    """What the sampler needs of a container: hull points in its own frame (metres, origin bottom centre, z up)."""

    object_id: int
    points: np.ndarray  # (N, 3)
    height: float
    open_top: bool = False  # an open container (cup, glass): hand-held poses show its opening to the camera

    @classmethod
    def from_mesh(cls, object_id: int, mesh, open_top: bool = False) -> "ObjectGeometry":
        try:
            pts = np.asarray(mesh.convex_hull.vertices, dtype=np.float64)
        except Exception:  # noqa: BLE001 - degenerate meshes: fall back to the bounding box corners
            pts = np.asarray(trimesh_bounds_corners(mesh.bounds))
        return cls(int(object_id), pts, float(mesh.bounds[1][2] - mesh.bounds[0][2]), bool(open_top))


def trimesh_bounds_corners(bounds: np.ndarray) -> np.ndarray:
    lo, hi = np.asarray(bounds, dtype=np.float64)
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


@dataclass(frozen=True)
class PosePlan:
    """A sampled pose: the annotation (occlusion not yet known) and how it was found."""

    annotation: Annotation
    mode: str  # "hand" | "table"
    distance_m: float  # camera to object centre
    clip_fraction: float
    height_above_plane_m: float  # lowest object point
    tries: int
    params: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        return {"mode": self.mode, "distance_m": self.distance_m, "clip_fraction": self.clip_fraction,
                "height_above_plane_m": self.height_above_plane_m, "tries": self.tries, **self.params}


# --------------------------------------------------------------------------- pure geometry


def plane_normal(pitch_deg: float) -> np.ndarray:
    p = math.radians(pitch_deg)
    return np.array([0.0, -math.sin(p), math.cos(p)])


def height_above_plane(points_world: np.ndarray, camera_height_m: float, pitch_deg: float) -> np.ndarray:
    return np.asarray(points_world) @ plane_normal(pitch_deg) + camera_height_m


def clip_fraction(uv: np.ndarray, width: int, height: int, margin: float = 0.0) -> float:
    """Share of the points' bounding box (pixels) outside [margin, size - margin]."""
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    area = float(np.prod(np.maximum(hi - lo, 1e-9)))
    ilo = np.maximum(lo, margin)
    ihi = np.minimum(hi, [width - margin, height - margin])
    inside = float(np.prod(np.maximum(ihi - ilo, 0.0)))
    return max(0.0, 1.0 - inside / area)


def offer_axis(to_camera: np.ndarray, up: np.ndarray, lean: float, roll: float) -> np.ndarray:
    """The object's z axis leaning `lean` (rad) from the side-on view toward the camera, swung by `roll` about the
    line of sight. Side-on is `up` made perpendicular to the line of sight, so the angle between the result and
    the direction to the camera is 90 deg - lean whatever the elevation: that angle decides how much of the
    opening is seen."""
    c = np.asarray(to_camera, dtype=np.float64) / np.linalg.norm(to_camera)
    side = np.asarray(up, dtype=np.float64) - (np.asarray(up) @ c) * c
    side /= np.linalg.norm(side)
    z = math.cos(lean) * side + math.sin(lean) * c
    return Rotation.from_rotvec(c * roll).as_matrix() @ z


def _annotation(background: str, object_id: int, world_from_pose: np.ndarray, grasp_id: int | None,
                angle: float | None) -> Annotation:
    return Annotation(
        background_id=background, flip_box=False, grasp_id=grasp_id,
        location_xyz=vec3(world_from_pose[:3, 3]),
        pose_quaternion_wxyz=quaternion_wxyz(world_from_pose[:3, :3]),
        object_id=int(object_id), occlusion_ratio=None, initial_rotation=angle,
    )


def _object_view(a: Annotation, obj: ObjectGeometry, k: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Object points in the Blender world and their pixel positions."""
    pts_cam = transform(camera_from_object(a, convention="opengl"), obj.points)
    world = transform(world_from_object(a), obj.points)
    if (pts_cam[:, 2] > -0.05).any():
        return world, np.full((len(obj.points), 2), np.nan)
    return world, project_points(pts_cam, k.matrix(), "opengl")


# --------------------------------------------------------------------------- samplers


def arm_end_points(hand_points: np.ndarray, share: float = 0.05) -> np.ndarray:
    """The arm's far end: the `share` of its points farthest from the object's axis (object frame)."""
    pts = np.asarray(hand_points, dtype=np.float64)
    if len(pts) == 0:
        return pts
    r = np.linalg.norm(pts[:, :2], axis=1)
    n = max(3, int(round(share * len(pts))))
    return pts[np.argsort(-r)[:n]]


def leaves_frame(points_camera: np.ndarray, k: Intrinsics, znear: float = 0.05) -> bool:
    """True when every point is behind the near plane or projects outside the image (OpenGL camera)."""
    p = np.asarray(points_camera)
    front = p[:, 2] < -znear
    if not front.any():
        return True
    uv = project_points(p[front], k.matrix(), "opengl")
    inside = (uv[:, 0] >= 0) & (uv[:, 0] <= k.width) & (uv[:, 1] >= 0) & (uv[:, 1] <= k.height)
    return not inside.any()


def sample_hand_pose(rng: np.random.Generator, obj: ObjectGeometry, *, grasp_id: int, alignment_angle: float,
                     hand_points: np.ndarray, background: str, camera_height_m: float, camera_pitch_deg: float,
                     intrinsics: Intrinsics, config: SamplerConfig = SamplerConfig()) -> PosePlan:
    """A hand-held pose; `hand_points` (object frame, e.g. the arm's hull) must stay above the plane too, and
    (config.arm_leaves_frame) the arm's far end must be out of view, so the arm enters from the border."""
    k = intrinsics
    centre = np.array([0.0, 0.0, obj.height / 2])
    up = plane_normal(camera_pitch_deg)
    ends = arm_end_points(hand_points) if config.arm_leaves_frame else np.zeros((0, 3))
    rejected: dict[str, int] = {}

    def reject(why: str) -> None:
        rejected[why] = rejected.get(why, 0) + 1

    # Decided once per frame, not per try: offering poses are rejected more often (the forearm dips toward the
    # plane), so a per-try draw would leave far fewer of them than offer_share. They get 3/4 of max_tries; then
    # the frame falls back to the upright pose, with the full max_tries, rather than fail.
    offering = obj.open_top and rng.uniform() < config.offer_share
    offer_tries = config.max_tries * 3 // 4 if offering else 0
    for tries in range(1, offer_tries + config.max_tries + 1):
        d = rng.uniform(*config.hand_distance_m)
        u, v = rng.uniform(0, k.width), rng.uniform(0, k.height)
        yaw = math.radians(rng.uniform(-config.yaw_deg, config.yaw_deg))
        tx = math.radians(rng.uniform(-config.tilt_deg, config.tilt_deg))
        ty = math.radians(rng.uniform(-config.tilt_deg, config.tilt_deg))
        target = pixel_ray_world(u, v, k) * d
        offer = tries <= offer_tries
        if offer:  # the opening toward the camera: lean the z axis into the line of sight, then a wider yaw
            lean = math.radians(rng.uniform(*config.offer_tilt_deg))
            roll = math.radians(rng.uniform(-config.offer_roll_deg, config.offer_roll_deg))
            z = offer_axis(-target, up, lean, roll)
            if math.degrees(math.acos(float(np.clip(z @ up, -1.0, 1.0)))) > config.offer_max_tilt_deg:
                reject("too steep")
                continue
            yaw = math.radians(rng.uniform(-config.offer_yaw_deg, config.offer_yaw_deg))
            rot = rotation_between(np.array([0.0, 0.0, 1.0]), z) @ rotation_z(yaw)[:3, :3]
        else:
            rot = Rotation.from_euler("zxy", [yaw, tx, ty]).as_matrix()
        # world_from_pose = T R; the object's centre (after the alignment Rz, which keeps the axis) lands on the ray.
        loc = target - rot @ centre
        a = _annotation(background, obj.object_id, rigid(rot, loc), grasp_id, float(alignment_angle))
        world, uv = _object_view(a, obj, k)
        if not np.isfinite(uv).all():
            reject("behind the camera")
            continue
        clip = clip_fraction(uv, k.width, k.height, config.margin_px if config.max_clip == 0 else 0.0)
        if clip > config.max_clip + 1e-9:
            reject("clipped")
            continue
        low = float(height_above_plane(world, camera_height_m, camera_pitch_deg).min())
        if low < config.clearance_m:
            reject("object below the plane")
            continue
        if len(hand_points):
            hand_world = transform(rigid(rot, loc) @ rotation_z(alignment_angle), hand_points)
            if height_above_plane(hand_world, camera_height_m, camera_pitch_deg).min() < 0.0:
                reject("arm below the plane")
                continue
        if len(ends) and not leaves_frame(transform(world_to_camera(rigid(rot, loc) @ rotation_z(alignment_angle)),
                                                    ends), k):
            reject("arm end in view")
            continue
        view = math.degrees(math.acos(float(np.clip(rot[:, 2] @ (-target / d), -1.0, 1.0))))
        params: dict[str, Any] = {"yaw_deg": math.degrees(yaw), "offer": bool(offer), "view_angle_deg": view}
        params.update({"offer_tilt_deg": math.degrees(lean), "offer_roll_deg": math.degrees(roll)} if offer
                      else {"tilt_deg": [math.degrees(tx), math.degrees(ty)]})
        return PosePlan(a, "hand", float(d), float(clip), low, tries, params)
    raise ChocaffError(f"no hand-held pose for object {obj.object_id} (grasp {grasp_id}) on {background} within "
                       f"{offer_tries + config.max_tries} tries (distance {config.hand_distance_m} m, max clip {config.max_clip}; "
                       f"rejected: {', '.join(f'{k} {v}' for k, v in sorted(rejected.items()))})")


def sample_table_pose(rng: np.random.Generator, obj: ObjectGeometry, *, background: str, camera_height_m: float,
                      camera_pitch_deg: float, intrinsics: Intrinsics, config: SamplerConfig = SamplerConfig(),
                      rows: tuple[float, float] = (0.5, 1.0)) -> PosePlan:
    """A table-top pose: upright on the support plane, its base centre at a random pixel within `rows`
    (fractions of the image height where the photo shows the support surface), random yaw."""
    k = intrinsics
    n = plane_normal(camera_pitch_deg)
    upright = rotation_x(math.radians(camera_pitch_deg))  # object z -> n
    for tries in range(1, config.max_tries + 1):
        u, v = rng.uniform(0, k.width), rng.uniform(rows[0] * k.height, rows[1] * k.height)
        ray = pixel_ray_world(u, v, k)
        denom = float(n @ ray)
        yaw = rng.uniform(-math.pi, math.pi)
        if denom >= -1e-6:
            continue  # the ray never meets the plane
        base = ray * (-camera_height_m / denom)
        rot = upright @ rotation_z(yaw)[:3, :3]
        centre = base + rot @ np.array([0.0, 0.0, obj.height / 2])
        dist = float(np.linalg.norm(centre))
        if not config.table_distance_m[0] <= dist <= config.table_distance_m[1]:
            continue
        a = _annotation(background, obj.object_id, rigid(rot, base), None, None)
        world, uv = _object_view(a, obj, k)
        if not np.isfinite(uv).all():
            continue
        clip = clip_fraction(uv, k.width, k.height, config.margin_px if config.max_clip == 0 else 0.0)
        if clip > config.max_clip + 1e-9:
            continue
        low = float(height_above_plane(world, camera_height_m, camera_pitch_deg).min())
        return PosePlan(a, "table", dist, float(clip), low, tries,
                        {"yaw_deg": math.degrees(yaw), "base_pixel": [float(u), float(v)]})
    raise ChocaffError(f"no table-top pose for object {obj.object_id} on {background}: the support plane "
                       f"(camera {camera_height_m} m high, pitch {camera_pitch_deg} deg, rows {list(rows)}) is not "
                       f"visible within {config.table_distance_m} m in {config.max_tries} tries")


# --------------------------------------------------------------------------- frame plan


@dataclass(frozen=True)
class FrameSpec:
    """What one frame shows; fixed before rendering so indices are stable across runs and resumes."""

    index: str  # 6 digits, 1-based
    object_id: int
    background: str
    grasp_id: int | None  # None: table-top
    split: str


def table_counts(n_pairs: int, frames_per_pair: int, table_fraction: float) -> list[int]:
    """Table-top frames per pair: floor/ceil of frames_per_pair*fraction, summing to round(total*fraction)."""
    if not 0.0 <= table_fraction <= 1.0:
        raise ChocaffError(f"table-top fraction {table_fraction} outside 0..1")
    per = frames_per_pair * table_fraction
    return [int(math.floor((i + 1) * per + 0.5) - math.floor(i * per + 0.5)) for i in range(n_pairs)]


def plan_frames(pairs: Sequence[tuple[int, str, str]], grasps_by_object: Mapping[int, Sequence[int]], *,
                frames_per_pair: int, table_top_fraction: float, limit: "int | None" = None) -> list[FrameSpec]:
    """Frames for (object id, background, split) pairs, in the given order; hand frames cycle through the
    object's grasps (continuing across backgrounds) so every grasp gets used. `limit`: only the first that
    many (planned lazily: frames past it are never built). The frames planned must fit CHOC's six-digit
    numbering (chocaff.core.limits.MAX_FRAMES); more is one line saying how many were asked for."""
    check_frames(frames_per_pair, "frames per pair")
    total = len(pairs) * frames_per_pair
    if limit is not None:
        total = min(total, check_frames(limit, "--limit"))
    if total > MAX_FRAMES:
        raise ChocaffError(f"{len(pairs):,} (object, background) pairs x {frames_per_pair:,} frames per pair = "
                           f"{len(pairs) * frames_per_pair:,} frames, more than the {MAX_FRAMES:,} one run can number "
                           "(CHOC's six digits): give --limit, fewer --frames-per-pair, or split the run")
    counts = table_counts(len(pairs), frames_per_pair, table_top_fraction)
    cursor: dict[int, int] = {}
    out: list[FrameSpec] = []
    for (object_id, background, split), n_table in zip(pairs, counts):
        if len(out) >= total:
            break
        grasps = sorted(grasps_by_object.get(object_id, ()))
        for j in range(min(frames_per_pair, total - len(out))):
            table = j >= frames_per_pair - n_table or not grasps
            grasp = None
            if not table:
                c = cursor.get(object_id, 0)
                grasp = grasps[c % len(grasps)]
                cursor[object_id] = c + 1
            out.append(FrameSpec(f"{len(out) + 1:06d}", int(object_id), background, grasp, split))
    return out
