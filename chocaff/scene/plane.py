"""The support plane's geometry in the CHOC world (pure): its frame, and where each pixel's ray meets it.

Why one module: the tablecloth, the tables, the clutter placement and the frame describer all lay things on the
same plane (camera at the origin looking along +y, z up, pitched down by the background's pitch, the plane
`camera_height_m` below the camera); one definition keeps them on one plane.
"""

from __future__ import annotations

import functools

import numpy as np

from chocaff.core.camera import Intrinsics


def plane_frame(pitch_deg: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit normal n (up), e_right and e_forward of the support plane in the CHOC world (camera at the
    origin looking along +y, z up, pitched down by `pitch_deg`); n . p = -camera_height on the plane."""
    from chocaff.scene.sampler import plane_normal

    n = plane_normal(pitch_deg)
    right = np.array([1.0, 0.0, 0.0])
    return n, right, np.cross(n, right)


def world_rays(k: Intrinsics, scale: int = 1) -> np.ndarray:
    """(H, W, 3) unnormalised rays through the pixel centres (at `scale` x resolution) in the CHOC world: x right,
    y forward (depth 1), z up; the camera's pitch is the plane's (`plane_frame`), not the rays'."""
    u, v = np.meshgrid((np.arange(k.width * scale) + 0.5) / scale, (np.arange(k.height * scale) + 0.5) / scale)
    return np.stack([(u - k.cx) / k.fx, np.ones_like(u), -(v - k.cy) / k.fy], axis=-1)


def plane_coordinates(k: Intrinsics, camera_height_m: float, pitch_deg: float, scale: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per pixel (at `scale` x resolution): metres right and forward on the plane where the pixel's ray meets
    it, and whether it does (rays at or above the horizon never do)."""
    n, right, fwd = plane_frame(pitch_deg)
    rays = world_rays(k, scale)
    denom = rays @ n
    hits = denom < -1e-6
    t = np.where(hits, -camera_height_m / np.where(hits, denom, -1.0), 0.0)
    pts = rays * t[..., None]
    return pts @ right, pts @ fwd, hits


@functools.lru_cache(maxsize=64)
def plane_map(k: Intrinsics, camera_height_m: float, pitch_deg: float):
    """Per pixel: metres right and forward of the camera's foot on the plane, the ray's length to it, and
    whether the ray meets it (cached: frames of one background and camera share it)."""
    x, y, hits = plane_coordinates(k, camera_height_m, pitch_deg)
    n, _, fwd = plane_frame(pitch_deg)
    foot_fwd = float((-camera_height_m * n) @ fwd)
    dist = np.sqrt(x * x + y * y + camera_height_m**2)
    arrays = tuple(np.ascontiguousarray(a, dtype=np.float32) for a in (x, y - foot_fwd, dist))
    return (*arrays, hits)
