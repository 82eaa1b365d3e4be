"""The Cycles RGB backend: a `SceneDescription` -> Blender Cycles (in its own process) -> an RGB photo composite.

What it adds over the raster path: glass that refracts the photo (transmission, IOR
from the material, default 1.5), soft shadows of object and arm caught on the photo's
support plane (Cycles' shadow catcher), light from an environment (an image, or the
photo's own mean colour), global illumination and subsurface scattering in skin (with
a low-frequency tone variation). Raster materials map to Principled BSDF here
(`principled`); cardboard keeps the raster path's procedural texture and UVs.

Compositing (`composite`), in linear light: the photo is multiplied by the (smoothed)
shadow-catcher pass, then the premultiplied Combined pass goes over it, then sRGB.
Pixels that neither the objects nor their shadows touch keep the photo's exact bytes.

Labels are never taken from Cycles: `index_iou` only checks, per frame, that Cycles'
object-index pass (1 sample, at pixel centres) agrees with the exact label renderer.

Determinism: the Cycles seed is drawn per frame from the frame's generator and recorded;
with the pinned bpy build, the same CPU type and the same thread count, two runs give the
same bytes (checked by the tests); across CPU types (OpenImageDenoise and the kernels pick
instruction sets at run time) or on GPUs they may differ in the last bits, so the dataset card
says `rgb_bitwise_reproducible: "same build, CPU type and threads"`.
"""

from __future__ import annotations

import shutil
import tempfile
import zlib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Mapping

import cv2
import numpy as np

from chocaff.core.errors import ChocaffError
from chocaff.render import defaults
from chocaff.scene.description import (INSTANCE_ARM, SceneDescription, SceneMesh, linear_to_srgb, srgb_to_linear)

RENDERERS = defaults.RENDERERS
DEVICES = ("CPU", "CUDA", "OPTIX", "HIP", "ONEAPI", "METAL")
REPRODUCIBILITY = "bitwise for the same bpy build, CPU type and thread count; not across CPU types or on GPUs"
#: Shadow-catcher smoothing (Gaussian sigma) in pixels at 640 px width; the pass stays noisy after denoising.
SHADOW_SIGMA_640 = 2.0
#: Skin: Principled subsurface (Christensen-Burley radii per channel, metres at scale 1).
SKIN_SUBSURFACE = {"weight": 1.0, "radius": (1.0, 0.35, 0.2), "scale_m": 0.004}
SKIN_TONE_VARIATION = {"amount": 0.35, "scale": 60.0}


@dataclass(frozen=True)
class CyclesOptions:
    """How Cycles renders (part of the run's configuration: changing any of these changes the bytes)."""

    samples: int = defaults.CYCLES_SAMPLES
    denoise: bool = defaults.CYCLES_DENOISE
    device: str = defaults.CYCLES_DEVICE
    threads: int = defaults.CYCLES_THREADS  # 0: Blender picks (all cores); `chocaff render` sets cores // workers
    max_bounces: int = 12

    def __post_init__(self) -> None:
        if self.samples < 1:
            raise ChocaffError(f"--samples must be at least 1, got {self.samples}")
        if self.device.upper() not in DEVICES:
            raise ChocaffError(f"--device must be one of {', '.join(DEVICES)}, got {self.device}")

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def principled(item: SceneMesh) -> dict[str, Any]:
    """The raster path's material (USD dict, `renderers.rgb_renderer.material_params`) as Principled BSDF
    inputs (pure). Glass: full transmission at the material's IOR; skin: subsurface with tone variation."""
    from renderers.rgb_renderer import material_params

    if item.skin_tone is not None:
        return {"base_color": [float(c) for c in item.skin_tone], "roughness": 0.5, "metallic": 0.0, "ior": 1.4,
                "subsurface": dict(SKIN_SUBSURFACE), "tone_variation": dict(SKIN_TONE_VARIATION)}
    material = dict(item.material or {})
    p = material_params(material)
    out: dict[str, Any] = {"base_color": [float(c) for c in p["base"]], "roughness": float(p["roughness"]),
                           "metallic": float(p["metallic"]), "ior": float(material.get("ior", 1.5))}
    if p["kind"] == "glass":
        out.update(transmission=1.0, roughness=min(float(material.get("roughness", 0.05)), 0.05),
                   base_color=[float(min(1.0, 0.15 + c)) for c in p["base"]])  # near-white body, tint kept
    elif p["kind"] == "ceramic":
        out["coat"] = 0.6  # glaze
    return out


def appearance_materials(item: SceneMesh, name: str) -> tuple[dict[str, np.ndarray], list[dict], dict[str, np.ndarray]]:
    """The arm's per-frame look (`chocaff.scene.skin.ArmLook`) for the worker (pure): per face corner the colour
    (a CORNER colour attribute) and UV, per face its group (the material slot), one Principled material per group
    whose base colour is the group's texture times the corner colour, exactly the raster path's product."""
    look = item.appearance
    arrays = {f"{name}_cuv": np.asarray(look.corner_uv, np.float32).reshape(-1, 2),
              f"{name}_col": np.asarray(look.corner_colour, np.float32).reshape(-1, 3),
              f"{name}_grp": np.asarray(look.face_group, np.int32)}
    images, materials = {}, []
    for g, (img, rough) in enumerate(zip(look.textures, look.roughness)):
        images[f"{name}_g{g}.png"] = img
        mat = {"base_color": [1.0, 1.0, 1.0], "roughness": float(rough), "metallic": 0.0, "ior": 1.4,
               "texture": f"{name}_g{g}.png", "vertex_colour": True}
        if g == 0:  # skin scatters light under its surface; cloth does not
            mat["subsurface"] = dict(SKIN_SUBSURFACE)
        materials.append(mat)
    return arrays, materials, images


def _mesh_arrays(item: SceneMesh, name: str) -> tuple[dict[str, np.ndarray], dict[str, Any], np.ndarray | None]:
    """Vertices/faces (+ UVs and the procedural texture for textured materials, exactly as the raster path)."""
    from renderers.rgb_renderer import box_projected_uv, material_params, procedural_texture

    tri = item.mesh
    arrays: dict[str, np.ndarray] = {}
    rec: dict[str, Any] = {}
    texture = None
    tex = (item.material or {}).get("texture") if item.skin_tone is None else None
    if isinstance(tex, dict):
        p = material_params(item.material)
        seed = int(tex.get("seed", zlib.crc32(item.key.encode())))
        texture = procedural_texture(str(tex.get("pattern", "cardboard")), seed, tex.get("colors") or [p["base"]])
        tri = box_projected_uv(tri)
        arrays[f"{name}_uv"] = np.asarray(tri.visual.uv, np.float32)
        rec["uv"] = f"{name}_uv"
    arrays[f"{name}_v"] = np.asarray(tri.vertices, np.float32)
    arrays[f"{name}_f"] = np.asarray(tri.faces, np.int32)
    rec.update(vertices=f"{name}_v", faces=f"{name}_f")
    kind = str((item.material or {}).get("kind", "")).lower()
    rec["smooth"] = texture is None and kind != "cardboard"
    return arrays, rec, texture


def scene_spec(scene: SceneDescription, options: CyclesOptions, seed: int
               ) -> tuple[dict[str, Any], dict[str, np.ndarray], dict[str, np.ndarray]]:
    """The worker's scene.json content, the arrays for meshes.npz and the images to write (pure)."""
    k = scene.intrinsics
    arrays: dict[str, np.ndarray] = {}
    images: dict[str, np.ndarray] = {"photo.png": scene.photo}
    objects = []
    for i, item in enumerate(scene.meshes):
        name = f"m{i}"
        arr, rec, texture = _mesh_arrays(item, name)
        arrays.update(arr)
        mat = principled(item)
        if texture is not None:
            images[f"{name}_texture.png"] = texture
            mat["texture"] = f"{name}_texture.png"
        extra: dict[str, Any] = {}
        if item.appearance is not None:
            arr, materials, imgs = appearance_materials(item, name)
            arrays.update(arr)
            images.update(imgs)
            extra = {"corner_uv": f"{name}_cuv", "corner_colour": f"{name}_col", "face_material": f"{name}_grp",
                     "materials": materials}
        objects.append({"name": item.key.replace(":", "_"), **rec, "pass_index": int(item.instance),
                        "camera_from_mesh": np.asarray(item.camera_from_mesh, float).tolist(), "material": mat,
                        **extra})
    env = scene.environment
    env_rec: dict[str, Any] = {"rotation_deg": env.rotation_deg, "intensity": env.intensity}
    if env.image is not None:
        env_rec["image"] = str(Path(env.image).resolve())
        env_rec["up"] = list(scene.support_plane.normal) if scene.support_plane is not None else [0.0, 1.0, 0.0]
    else:
        env_rec["colour"] = list(env.colour or (0.5, 0.5, 0.5))
    spec: dict[str, Any] = {
        "version": 1,
        "camera": {"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "width": k.width, "height": k.height,
                   "znear": scene.znear, "zfar": scene.zfar},
        "meshes": "meshes.npz", "objects": objects, "photo": "photo.png", "environment": env_rec,
        "lights": [{"direction": list(l.direction), "colour": list(l.colour), "strength": float(l.intensity)}
                   for l in (scene.lighting.key, scene.lighting.fill)],
        "render": {"samples": options.samples, "denoise": options.denoise, "device": options.device.upper(),
                   "threads": options.threads, "max_bounces": options.max_bounces, "seed": int(seed)},
    }
    if scene.support_plane is not None:
        spec["support_plane"] = {"normal": list(scene.support_plane.normal),
                                 "point": list(scene.support_plane.point), "size_m": 8.0}
    return spec, arrays, images


def smooth_catcher(catcher: np.ndarray, width: int) -> np.ndarray:
    """(H, W, 3) shadow-catcher factor -> grey, clipped to [0, 1], Gaussian-smoothed (the pass is noisy even
    after denoising; real contact shadows are soft at this scale)."""
    grey = np.clip(np.asarray(catcher, np.float32)[:, :, :3].mean(axis=2), 0.0, 1.0)
    sigma = SHADOW_SIGMA_640 * width / 640.0
    if sigma >= 0.3:
        grey = 1.0 - cv2.GaussianBlur(1.0 - grey, (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)
    return grey


def composite(passes: Mapping[str, np.ndarray], photo: np.ndarray) -> np.ndarray:
    """Cycles passes + the sRGB uint8 photo -> sRGB uint8 RGB (pure): photo x shadow, then Combined over it."""
    rgba = np.asarray(passes["rgba"], np.float32)
    alpha = np.clip(rgba[:, :, 3:4], 0.0, 1.0)
    shadow = smooth_catcher(passes["catcher"], photo.shape[1])
    lin = srgb_to_linear(photo.astype(np.float32) / 255.0) * shadow[:, :, None]
    out_lin = np.clip(rgba[:, :, :3], 0.0, None) + (1.0 - alpha) * lin
    out = np.rint(linear_to_srgb(out_lin) * 255.0).astype(np.uint8)
    untouched = (alpha[:, :, 0] <= 0.0) & (shadow >= 1.0)
    out[untouched] = photo[untouched]
    return out


def index_iou(index: np.ndarray, instance: np.ndarray) -> dict[str, float]:
    """IoU of Cycles' object-index pass and the exact label renderer's instances, per instance id present."""
    idx = np.rint(np.asarray(index)).astype(np.int64)
    out = {}
    for inst, name in ((1, "object"), (INSTANCE_ARM, "arm")):
        a, b = idx == inst, np.asarray(instance) == inst
        union = int(np.count_nonzero(a | b))
        if union:
            out[name] = round(int(np.count_nonzero(a & b)) / union, 6)
    return out


@dataclass(frozen=True, eq=False)
class CyclesImage:
    rgb: np.ndarray
    passes: Mapping[str, np.ndarray]
    seconds: float


class CyclesBackend:
    """One Blender worker process for this process's frames (made in the job's setup, closed in teardown)."""

    def __init__(self, options: CyclesOptions, *, python: "str | Path | None" = None) -> None:
        from renderers.cycles.client import CyclesWorker

        self.options = options
        self._tmp = Path(tempfile.mkdtemp(prefix="chocaff-cycles-"))
        self._worker = CyclesWorker(python, log=self._tmp / "blender.log")
        self.info = self._worker.start()
        self.last: CyclesImage | None = None  # the latest frame with its raw passes (tests, debugging)

    def render(self, scene: SceneDescription, seed: int, *, frame: str = "frame") -> CyclesImage:
        """The composited RGB (and the raw passes) of one frame."""
        passes, seconds = self._render(scene, seed, frame, index_only=False)
        self.last = CyclesImage(composite(passes, scene.photo), passes, seconds)
        return self.last

    def render_index(self, scene: SceneDescription, *, frame: str = "frame") -> np.ndarray:
        """Only Cycles' object-index pass (1 sample at pixel centres): (H, W) int instance ids."""
        passes, _ = self._render(scene, 0, frame, index_only=True)
        return np.rint(passes["index"]).astype(np.int64)

    def _render(self, scene: SceneDescription, seed: int, frame: str, *, index_only: bool):
        import time

        from renderers.cycles.client import write_scene

        frame_dir = self._tmp / frame
        spec, arrays, images = scene_spec(scene, self.options, seed)
        spec["render"]["index_only"] = index_only
        write_scene(frame_dir, spec, arrays, images)
        t0 = time.perf_counter()
        try:
            passes = self._worker.render(frame_dir)
        finally:
            shutil.rmtree(frame_dir, ignore_errors=True)
        return passes, time.perf_counter() - t0

    @property
    def pid(self) -> int | None:
        return self._worker.pid

    def close(self) -> None:
        self._worker.close()
        shutil.rmtree(self._tmp, ignore_errors=True)
