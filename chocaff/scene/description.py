"""One frame's scene, described once, for every RGB backend (raster or Cycles).

Why a record: `chocaff render` can draw a frame's RGB with the raster renderer
(pyrender) or with Blender Cycles, and both must show the same thing: the same
meshes at the same poses, the same materials, lights, environment, camera and
support plane, over the same photo. The frame job builds one `SceneDescription`
(`chocaff.render.new.NewFrameJob.describe`), and each backend reads it; labels, masks, depth and amodal
never come from a backend but from the exact label renderer, so they are
identical whichever backend drew the RGB.

Frames: every pose is `camera_from_mesh`, a 4x4 in the OpenGL camera frame (x right,
y up, looking down -z), metres; Blender's camera axes are the same, so Cycles uses the
poses unchanged. The support plane is given in the same camera frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from chocaff.core.camera import Intrinsics

#: The label renderer's clip planes; every backend uses the same ones.
ZNEAR, ZFAR = 0.01, 20.0
#: Instance ids, as the exact label renderer writes them (Cycles' object pass index too).
INSTANCE_OBJECT, INSTANCE_ARM = 1, 2


@dataclass(frozen=True, eq=False)
class SceneMesh:
    """One mesh: `material` is the USD material dict (`chocaff.mesh.usd_io`); the arm has a `skin_tone` instead."""

    key: str  # cache key: the same key always means the same mesh and material ("object:29", "grasp:12")
    mesh: Any  # trimesh.Trimesh
    camera_from_mesh: np.ndarray
    instance: int
    material: Mapping[str, Any] | None = None
    skin_tone: tuple[float, float, float] | None = None
    appearance: Any = None  # the arm's per-frame look (chocaff.scene.skin.ArmLook), drawn by both backends

    @property
    def is_glass(self) -> bool:
        return str((self.material or {}).get("kind", "")).lower() == "glass"


@dataclass(frozen=True)
class Environment:
    """Image-based light: an equirectangular image (None: a uniform colour derived from the photo),
    turned `rotation_deg` about the vertical axis, scaled by `intensity`."""

    image: Path | None = None
    rotation_deg: float = 0.0
    intensity: float = 1.0
    colour: tuple[float, float, float] | None = None  # linear RGB when image is None


@dataclass(frozen=True)
class SupportPlane:
    """The photo's support plane (table or floor) in the camera frame: points p with normal . (p - point) = 0."""

    normal: tuple[float, float, float]
    point: tuple[float, float, float]


@dataclass(frozen=True, eq=False)
class SceneDescription:
    intrinsics: Intrinsics
    meshes: tuple[SceneMesh, ...]
    lighting: Any  # renderers.rgb_renderer.Lighting: key and fill directional lights, ambient share, colour temperature
    environment: Environment
    support_plane: SupportPlane | None
    photo: np.ndarray  # (H, W, 3) uint8 background photo, sRGB
    photo_name: str
    znear: float = ZNEAR
    zfar: float = ZFAR

    @property
    def has_glass(self) -> bool:
        return any(m.is_glass for m in self.meshes)


def support_plane(camera_height_m: float, camera_pitch_deg: float) -> SupportPlane:
    """The sampler's support plane (CHOC world: normal (0, -sin p, cos p), n . x = -h) in the OpenGL camera
    frame (x, y, z)_gl = (x, z, -y)_world (pure)."""
    p = math.radians(camera_pitch_deg)
    n = np.array([0.0, math.cos(p), math.sin(p)])
    return SupportPlane(tuple(float(v) for v in n), tuple(float(v) for v in -camera_height_m * n))  # type: ignore[arg-type]


def photo_environment(photo: np.ndarray, intensity: float = 1.0) -> Environment:
    """Light from the photo when no environment image is given: a uniform sky of the photo's mean linear colour,
    normalised to luminance 1 (the photo gives the tint, `intensity` the level: the raster path's ambient share)."""
    mean = srgb_to_linear(np.asarray(photo, np.float32) / 255.0).reshape(-1, 3).mean(axis=0)
    lum = float(mean @ np.array([0.2126, 0.7152, 0.0722]))
    colour = mean / lum if lum > 1e-4 else np.ones(3)
    return Environment(None, 0.0, float(intensity), tuple(float(c) for c in colour))


def srgb_to_linear(x: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 decoding (0..1 floats)."""
    x = np.asarray(x, np.float32)
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4).astype(np.float32)


def linear_to_srgb(x: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 encoding, clipped to 0..1."""
    x = np.clip(np.asarray(x, np.float32), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055).astype(np.float32)
