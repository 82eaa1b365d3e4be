"""The Cycles RGB backend: a frame's description -> Blender Cycles (in its own process) -> `Layers`.

What it adds over the raster path: glass that refracts the photo (transmission, IOR from the
material), soft shadows of the frame's meshes caught on the photo's support plane (Cycles' shadow
catcher), global illumination and subsurface scattering in skin.

The same frame. Cycles reads the `chocaff.scene.frame.FrameDescription` every backend reads: the same
meshes, poses and surfaces (`chocaff.scene.materials`, mapped to Principled BSDF by `principled`), and
the same light, translated (`world_spec`): an environment frame gets the very map the raster path
projects to SH (the bundled HDRI, or the photo wrapped around), turned by the frame's
`camera_from_env` and scaled by its RGB gain, with the extra lights as sun lamps; the environment's
sun is in the map already (the raster path only takes it out to cast sharp shadows), so it is not
added again. The flat light is two sun lamps and a uniform world of the ambient colour. The layers
then go through the same compositor as the raster's (`chocaff.scene.look.compose`: camera effects and
randomisation), so only the rendering differs.

Layers (`layers_from_passes`): the premultiplied Combined pass becomes the straight-alpha sRGB layer; the
photo is multiplied, in linear light, by the (smoothed) shadow-catcher pass. Pixels that neither the
meshes nor their shadows touch keep the photo's exact bytes.

Labels are never taken from Cycles: `index_iou` only checks, per frame, that Cycles' object-index pass
(1 sample, at pixel centres) agrees with the exact label renderer.

Determinism: the Cycles seed is the frame's `cycles` stream's draw and is recorded; with the pinned bpy
build, the same CPU type and the same thread count, two runs give the same bytes (checked by the
tests); across CPU types (OpenImageDenoise and the kernels pick instruction sets at run time) or on
GPUs they may differ in the last bits, so the dataset card says so.
"""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping

import cv2
import numpy as np

from chocaff.core.colour import linear_to_srgb, srgb_to_linear
from chocaff.core.errors import ChocaffError
from chocaff.render import defaults
from chocaff.scene.frame import INSTANCE_ARM, FrameDescription, FrameMesh
from chocaff.scene.look import Layers

if TYPE_CHECKING:
    from chocaff.render.label_pass import LabelViews
    from chocaff.scene.environment import EnvironmentCache
    from chocaff.scene.materials import SurfaceCache
    from renderers.types import Surface

RENDERERS = defaults.RENDERERS
DEVICES = ("CPU", "CUDA", "OPTIX", "HIP", "ONEAPI", "METAL")
REPRODUCIBILITY = "bitwise for the same bpy build, CPU type and thread count; not across CPU types or on GPUs"
#: Shadow-catcher smoothing (Gaussian sigma) in pixels at 640 px width; the pass stays noisy after denoising.
SHADOW_SIGMA_640 = 2.0
#: Skin: Principled subsurface (radii per channel, metres at scale 1). A quarter of the diffuse light scatters
#: under the skin: enough for its translucency at the fingers' edges; at full weight the arm came out 7-10% darker
#: and 0.02-0.04 redder in red share than the raster path draws the same skin under the same light.
SKIN_SUBSURFACE = {"weight": 0.25, "radius": (1.0, 0.35, 0.2), "scale_m": 0.004}
SKIN_TONE_VARIATION = {"amount": 0.35, "scale": 60.0}


#: Blender's world frame from a map's own frame (chocaff.scene.environment: y up, the centre column looking
#: along -z; Blender's equirectangular look-up: z up, the centre column along +x): b = (-z, -x, y).
BLENDER_FROM_ENV = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


@dataclass(frozen=True)
class CyclesOptions:
    """How Cycles renders (part of the run's configuration: changing any of these changes the bytes; the
    thread count does not and is a run option, `chocaff.render.config.RunOptions.cycles_threads`)."""

    samples: int = defaults.CYCLES_SAMPLES
    denoise: bool = defaults.CYCLES_DENOISE
    device: str = defaults.CYCLES_DEVICE
    max_bounces: int = 12

    def __post_init__(self) -> None:
        if self.samples < 1:
            raise ChocaffError(f"--samples must be at least 1, got {self.samples}")
        if self.device.upper() not in DEVICES:
            raise ChocaffError(f"--device must be one of {', '.join(DEVICES)}, got {self.device}")

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def principled(surface: "Surface", *, skin: bool = False) -> dict[str, Any]:
    """A resolved surface (`chocaff.scene.materials`, as the raster path draws it) as Principled BSDF inputs
    (pure). Glass: full transmission at the material's IOR, a near-white body with its tint; skin: subsurface
    with a low-frequency tone variation."""
    out: dict[str, Any] = {"base_color": [float(c) for c in surface.base_colour], "roughness": float(surface.roughness),
                           "metallic": float(surface.metallic), "ior": float(surface.ior)}
    if skin:
        out.update(roughness=0.5, subsurface=dict(SKIN_SUBSURFACE), tone_variation=dict(SKIN_TONE_VARIATION))
    elif surface.kind == "glass":
        out.update(transmission=1.0, roughness=min(float(surface.roughness), 0.05),
                   base_color=[float(min(1.0, 0.15 + c)) for c in surface.tint])  # near-white body, tint kept
    return out  # ceramic's glaze is its low roughness (chocaff.scene.materials), as the raster path draws it


def appearance_materials(item: FrameMesh, name: str) -> tuple[dict[str, np.ndarray], list[dict], dict[str, np.ndarray]]:
    """The arm's per-frame look (`chocaff.scene.skin.ArmLook`) for the worker (pure): per face corner the colour
    (a CORNER colour attribute) and UV, per face its group (the material slot), one Principled material per group
    whose base colour is the group's texture times the corner colour, exactly the raster path's product."""
    from chocaff.scene.materials import DIELECTRIC_IOR

    look = item.appearance
    assert look is not None
    arrays = {f"{name}_cuv": np.asarray(look.corner_uv, np.float32).reshape(-1, 2),
              f"{name}_col": np.asarray(look.corner_colour, np.float32).reshape(-1, 3),
              f"{name}_grp": np.asarray(look.face_group, np.int32)}
    images, materials = {}, []
    for g, (img, rough) in enumerate(zip(look.textures, look.roughness)):
        images[f"{name}_g{g}.png"] = img
        mat = {"base_color": [1.0, 1.0, 1.0], "roughness": float(rough), "metallic": 0.0, "ior": DIELECTRIC_IOR,
               "texture": f"{name}_g{g}.png", "vertex_colour": True}
        if g == 0:  # skin scatters light under its surface; cloth does not
            mat["subsurface"] = dict(SKIN_SUBSURFACE)
        materials.append(mat)
    return arrays, materials, images


def mesh_record(item: FrameMesh, name: str, surfaces: "SurfaceCache") -> tuple[dict[str, Any], dict[str, np.ndarray],
                                                                            dict[str, np.ndarray]]:
    """The worker's record of one mesh, its arrays (vertices, faces, UVs, the arm's look) and images (pure but
    for the cache): the same drawn mesh and surface as the raster path (`chocaff.scene.materials`)."""
    from chocaff.scene.materials import skin_surface

    if item.skin_tone is not None:
        tri, surface = item.mesh, skin_surface(item.skin_tone)
    else:
        tri, surface = surfaces.get(item.key, item.mesh, item.material)
    arrays: dict[str, np.ndarray] = {f"{name}_v": np.asarray(tri.vertices, np.float32),
                                     f"{name}_f": np.asarray(tri.faces, np.int32)}
    images: dict[str, np.ndarray] = {}
    rec: dict[str, Any] = {"name": item.key.replace(":", "_"), "vertices": f"{name}_v", "faces": f"{name}_f",
                           "smooth": bool(surface.smooth), "pass_index": int(item.instance),
                           "camera_from_mesh": np.asarray(item.camera_from_mesh, float).tolist(),
                           "material": principled(surface, skin=item.skin_tone is not None)}
    if surface.texture is not None:
        # a textured surface's mesh has TextureVisuals (scene.materials.surface_of), which mypy cannot see
        arrays[f"{name}_uv"] = np.asarray(tri.visual.uv, np.float32)  # type: ignore[union-attr]
        rec["uv"] = f"{name}_uv"
        images[f"{name}_texture.png"] = surface.texture
        rec["material"]["texture"] = f"{name}_texture.png"
        for role, image in (("normal", surface.normal_texture), ("roughness", surface.roughness_texture)):
            if image is not None:  # a scan's own maps, on the same UVs (non-colour data in Blender)
                images[f"{name}_{role}.png"] = image if image.ndim == 3 else np.repeat(image[:, :, None], 3, axis=2)
                rec["material"][f"{role}_texture"] = f"{name}_{role}.png"
    if item.appearance is not None:
        arr, materials, imgs = appearance_materials(item, name)
        arrays.update(arr)
        images.update(imgs)
        rec.update(corner_uv=f"{name}_cuv", corner_colour=f"{name}_col", face_material=f"{name}_grp",
                   materials=materials)
    return rec, arrays, images


def _sun(direction, colour, *, half_angle: float = 0.026, shadows: bool = True) -> dict[str, Any]:
    """A sun lamp of irradiance `colour` (linear RGB at normal incidence) travelling along `direction`, of
    angular half-size `half_angle` (radians: Blender's angle is the whole diameter)."""
    import math

    c = np.asarray(colour, np.float64)
    peak = float(c.max())
    return {"direction": [float(v) for v in direction], "colour": (c / peak if peak > 0 else c).tolist(),
            "strength": peak, "angle_deg": math.degrees(2.0 * half_angle), "shadows": bool(shadows)}


def world_spec(frame: FrameDescription, environments: "EnvironmentCache"
               ) -> tuple[dict[str, Any], list[dict[str, Any]], dict[str, np.ndarray]]:
    """The frame's light for Cycles: the world record, the sun lamps and the float images to write.

    An environment (`chocaff.scene.environment.FrameLighting`) is the raster path's light exactly: the map
    (the HDRI, or the photo wrapped round) with its sun's light taken out (`map_without_sun`, where the raster
    path takes it out of the SH), turned by the 3x3 `matrix` (a camera-frame ray into the map's Blender frame)
    and scaled by `strength` x `tint` (the RGB gain); the sun as a lamp of the size every backend draws it
    (`chocaff.scene.shadows.sun_half_angle`), the extra lights as small lamps. The flat light
    (`renderers.types.Lighting`): key and fill suns and a uniform world of key colour x ambient (the raster
    shader's ambient term: albedo x ambient, as a uniform sky gives)."""
    from renderers.types import Lighting

    light = frame.light
    if isinstance(light, Lighting):
        ambient = np.asarray(light.key.colour, np.float64) * float(light.ambient)
        suns = [_sun(l.direction, np.asarray(l.colour) * l.intensity, shadows=False)  # as the rasteriser's
                for l in (light.key, light.fill)]
        return {"colour": ambient.tolist(), "strength": 1.0}, suns, {}
    from chocaff.scene.environment import map_without_sun
    from chocaff.scene.shadows import Plane, sun_half_angle, sun_shadow_strength

    gain = np.asarray(light.gain, np.float64)
    peak = float(gain.max())
    rot = np.asarray(light.camera_from_env, np.float64)
    env = np.asarray(environments.map_image(light, frame.light_photo), np.float32)
    bg = frame.background
    strength, _ = sun_shadow_strength(environments.ibl(light, frame.light_photo),
                                      Plane.support(bg.camera_height_m, bg.camera_pitch_deg))
    suns = []
    for l in light.lights:
        if l.kind == "sun":  # its light comes out of the map and into a lamp, as on the raster path
            env = map_without_sun(env, rot.T @ (-np.asarray(l.direction)), np.asarray(l.colour) / np.maximum(gain, 1e-12))
            suns.append(_sun(l.direction, l.colour, half_angle=sun_half_angle(strength), shadows=frame.shadows))
        else:
            suns.append(_sun(l.direction, l.colour, shadows=frame.shadows))
    world = {"matrix": (BLENDER_FROM_ENV @ rot.T).tolist(), "strength": peak, "tint": (gain / peak).tolist(),
             "image": "environment.hdr"}
    return world, suns, {"environment.hdr": env}


def scene_spec(frame: FrameDescription, options: CyclesOptions, threads: int, surfaces: "SurfaceCache",
               environments: "EnvironmentCache") -> tuple[dict[str, Any], dict[str, np.ndarray], dict[str, np.ndarray]]:
    """The worker's scene.json content, the arrays for meshes.npz and the images to write."""
    from chocaff.scene.frame import ZFAR, ZNEAR

    k = frame.intrinsics
    arrays: dict[str, np.ndarray] = {}
    images: dict[str, np.ndarray] = {"photo.png": frame.photo}
    objects = []
    for i, item in enumerate(frame.meshes):
        rec, arr, imgs = mesh_record(item, f"m{i}", surfaces)
        objects.append(rec)
        arrays.update(arr)
        images.update(imgs)
    env, suns, env_images = world_spec(frame, environments)
    images.update(env_images)
    spec: dict[str, Any] = {
        "version": 2,
        "camera": {"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "width": k.width, "height": k.height,
                   "znear": ZNEAR, "zfar": ZFAR},
        "meshes": "meshes.npz", "objects": objects, "photo": "photo.png", "environment": env, "lights": suns,
        "render": {"samples": options.samples, "denoise": options.denoise, "device": options.device.upper(),
                   "threads": int(threads), "max_bounces": options.max_bounces, "seed": int(frame.cycles_seed)},
    }
    if frame.shadows and frame.background.plane_from_json:  # the catcher: shadows on the photo's support plane
        # (only where the photo's JSON gives one; `--no-shadows`: none)
        spec["support_plane"] = {"normal": list(frame.support_plane.normal), "point": list(frame.support_plane.point),
                                 "size_m": 8.0}
    return spec, arrays, images


def smooth_catcher(catcher: np.ndarray, width: int) -> np.ndarray:
    """(H, W, 3) shadow-catcher factor -> grey, clipped to [0, 1], Gaussian-smoothed (the pass is noisy even
    after denoising; real contact shadows are soft at this scale)."""
    grey = np.clip(np.asarray(catcher, np.float32)[:, :, :3].mean(axis=2), 0.0, 1.0)
    sigma = SHADOW_SIGMA_640 * width / 640.0
    if sigma >= 0.3:
        grey = 1.0 - cv2.GaussianBlur(1.0 - grey, (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)
    return grey


def layers_from_passes(passes: Mapping[str, np.ndarray], photo: np.ndarray, cover: np.ndarray | None = None
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Cycles passes + the sRGB uint8 photo -> (straight-alpha sRGB uint8 layer, the photo darkened by the
    smoothed shadow catcher in linear light) (pure). Untouched photo pixels keep their bytes. `cover` (0..1): where
    the support surface shows (a table painted on a virtual plane: its top); the catcher acts only there."""
    rgba = np.asarray(passes["rgba"], np.float32)
    alpha = np.clip(rgba[:, :, 3], 0.0, 1.0)
    straight = np.clip(rgba[:, :, :3], 0.0, None) / np.maximum(alpha, 1e-6)[:, :, None]
    layer = np.zeros(rgba.shape, np.uint8)
    layer[:, :, :3] = np.rint(linear_to_srgb(straight) * 255.0).astype(np.uint8)
    layer[:, :, 3] = np.rint(alpha * 255.0).astype(np.uint8)
    layer[layer[:, :, 3] == 0, :3] = 0
    shadow = smooth_catcher(passes["catcher"], photo.shape[1]) if "catcher" in passes else None
    if shadow is None:
        return layer, photo
    if cover is not None:
        shadow = 1.0 - (1.0 - shadow) * np.clip(cover, 0.0, 1.0)
    shaded = srgb_to_linear(photo.astype(np.float32) / 255.0) * shadow[:, :, None]
    out = np.rint(linear_to_srgb(shaded) * 255.0).astype(np.uint8)
    untouched = shadow >= 1.0
    out[untouched] = photo[untouched]
    return layer, out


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
    passes: Mapping[str, np.ndarray]
    seconds: float


class CyclesBackend:
    """One Blender worker process for this process's frames (started at its first Cycles frame, closed with the job)."""

    name = "cycles"

    def __init__(self, options: CyclesOptions, threads: int = 0, *, environments: "EnvironmentCache | None" = None,
                 python: "str | Path | None" = None) -> None:
        from chocaff.scene.environment import EnvironmentCache
        from chocaff.scene.materials import SurfaceCache
        from renderers.cycles.client import CyclesWorker

        self.options = options
        self.environments = environments if environments is not None else EnvironmentCache()
        self.threads = int(threads)
        self.surfaces = SurfaceCache()
        self._tmp = Path(tempfile.mkdtemp(prefix="chocaff-cycles-"))
        self._worker = CyclesWorker(python, log=self._tmp / "blender.log")
        self.info = self._worker.start()
        self.last: CyclesImage | None = None  # the latest frame's raw passes (tests, debugging)

    def layers(self, frame: FrameDescription, views: "LabelViews") -> Layers:
        """The frame's layers, with the renderer's record (and its index pass checked against the exact one)."""
        from renderers.errors import RendererError

        try:
            image = self.render(frame)
        except RendererError as exc:  # a Blender error or a crashed worker: this frame fails, the run goes on
            raise ChocaffError(f"frame {frame.index}: {exc}") from None
        layer, photo = layers_from_passes(image.passes, frame.photo, frame.support_cover)
        opts = self.options
        record = {"backend": "cycles", "seed": frame.cycles_seed, "samples": opts.samples, "denoise": opts.denoise,
                  "device": opts.device.upper(), "blender": self.info.get("blender"),
                  "index_iou": index_iou(image.passes["index"], views.instance)}
        return Layers(layer, photo, {"plane_shadow": None, "renderer": record})

    def render(self, frame: FrameDescription, *, index_only: bool = False) -> CyclesImage:
        """The raw passes of one frame ("rgba", "catcher", "index"; only "index" with `index_only`)."""
        import time

        from renderers.cycles.client import write_scene

        frame_dir = self._tmp / f"frame-{frame.index}"
        spec, arrays, images = scene_spec(frame, self.options, self.threads, self.surfaces, self.environments)
        spec["render"]["index_only"] = index_only
        write_scene(frame_dir, spec, arrays, images)
        t0 = time.perf_counter()
        try:
            passes = self._worker.render(frame_dir)
        finally:
            shutil.rmtree(frame_dir, ignore_errors=True)
        self.last = CyclesImage(passes, time.perf_counter() - t0)
        return self.last

    def render_index(self, frame: FrameDescription) -> np.ndarray:
        """Only Cycles' object-index pass (1 sample at pixel centres): (H, W) int instance ids."""
        return np.rint(self.render(frame, index_only=True).passes["index"]).astype(np.int64)

    @property
    def pid(self) -> int | None:
        return self._worker.pid

    def close(self) -> None:
        self._worker.close()
        shutil.rmtree(self._tmp, ignore_errors=True)
