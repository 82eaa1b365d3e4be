"""The RGB of one new frame: light, shadows, glass, camera, composited over the photo.

Why one module: the order matters and is easy to get wrong. The object and arm are lit by the
frame's environment (`chocaff.scene.environment`), their shadow darkens the photo's support surface
(`chocaff.scene.shadows`, only where the photo's JSON says there is one), glass bends the photo behind
it (`chocaff.scene.glass`), the camera blurs the rendered layer (defocus, motion) before it is composited, then matches its
noise to the photo's and vignettes and JPEG-encodes the whole frame (`chocaff.scene.camera_effects`).
Labels never pass through here. `Look(light="flat", shadows=False, camera=CameraEffects.off())` is the
path before environments, draw for draw (the benchmarks' baseline).

Draw order per frame (after the sampler's): lighting, camera, contact shadow (table-top), then the
photometric randomisation; every draw lands in the returned record, which the manifest keeps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from chocaff.scene.camera_effects import CameraEffects

LIGHTS = ("environment", "flat")
#: Angular half-size (radians) of the shadow-casting light: a sun carrying all the plane's light is sharp
#: (about 3 degrees), the dominant lobe of a diffuse environment wide. Linear in the sun's share between.
PENUMBRA_HALF_ANGLE = (0.05, 0.25)
#: Suns giving less than this share of the plane's light cast no plane shadow worth drawing.
MIN_SHADOW_STRENGTH = 0.02
#: `--camera-effects` names -> CameraEffects switches.
EFFECTS = {"defocus": "defocus", "motion": "motion_blur", "noise": "noise", "vignetting": "vignetting", "jpeg": "jpeg"}


@dataclass(frozen=True)
class Look:
    """How the RGB of new frames is made (part of the run's config: it changes the bytes)."""

    light: str = "environment"  # environment: IBL from an HDRI or the photo; flat: key + fill + ambient
    shadows: bool = True  # on the support plane (and object <-> arm, from the environment's sun)
    camera: CameraEffects = field(default_factory=CameraEffects)

    def __post_init__(self) -> None:
        if self.light not in LIGHTS:
            raise ValueError(f"light must be one of {', '.join(LIGHTS)}, got {self.light!r}")

    @classmethod
    def flat(cls) -> "Look":
        """The raster path before environments, shadows and camera effects."""
        return cls(light="flat", shadows=False, camera=CameraEffects.off())

    @classmethod
    def from_options(cls, light: str, shadows: bool, camera_effects: str) -> "Look":
        """From `chocaff render --light --shadows --camera-effects` (all, none, or a comma list of effects)."""
        from chocaff.core.errors import ChocaffError

        if light not in LIGHTS:
            raise ChocaffError(f"--light must be one of {', '.join(LIGHTS)}, got {light!r}")
        names = {"all": set(EFFECTS), "none": set()}.get(camera_effects.strip().lower())
        if names is None:
            names = {n.strip().lower() for n in camera_effects.split(",") if n.strip()}
            unknown = sorted(names - set(EFFECTS))
            if unknown:
                raise ChocaffError(f"--camera-effects: unknown {', '.join(unknown)} (all, none, or of "
                                   f"{', '.join(EFFECTS)})")
        camera = CameraEffects(**{field: name in names for name, field in EFFECTS.items()})
        return cls(light=light, shadows=bool(shadows), camera=camera)

    def to_json(self) -> dict:
        return {"light": self.light, "shadows": self.shadows, "camera": self.camera.to_json()}


@dataclass(frozen=True)
class FrameScene:
    """What `LookState.frame_rgb` needs of the frame (all camera frame, OpenGL)."""

    items: Sequence[Any]  # renderers.rgb_renderer.RgbItem: object first, then the arm
    instance: np.ndarray  # (H, W) 0 background, 1 object, 2 arm (the label renderer's)
    depth_m: np.ndarray  # (H, W) metres, 0 = nothing
    glass: bool  # the object (items[0]) is glass
    footprint_uv: np.ndarray | None  # table-top frames: the base outline in pixels (contact shadow)


class LookState:
    """Per-process caches of the frame recipe: environments (SH, atlases), support masks, photo scene tags."""

    def __init__(self, look: Look, intrinsics) -> None:
        from chocaff.scene.environment import EnvironmentCache

        self.look = look
        self.intrinsics = intrinsics
        self.environments = EnvironmentCache()
        self._support: dict[str, np.ndarray] = {}
        self._scenes: dict[str, str | None] = {}

    def _support_mask(self, bg) -> np.ndarray:
        from chocaff.scene.shadows import Plane, support_mask

        got = self._support.get(bg.name)
        if got is None:
            plane = Plane.support(bg.camera_height_m, bg.camera_pitch_deg)
            got = self._support[bg.name] = support_mask(self.intrinsics, plane, bg.support_rows)
        return got

    def _scene_tag(self, bg) -> str | None:
        """The photo JSON's "scene" (indoor/outdoor): the HDRIs the frame may be lit by."""
        if bg.name not in self._scenes:
            from chocaff.core.jsonio import read_json

            meta = _photo_json(bg.file)
            tag = read_json(meta, "background JSON", expect=dict).get("scene") if meta is not None else None
            self._scenes[bg.name] = tag if tag in ("indoor", "outdoor") else None
        return self._scenes[bg.name]

    def frame_rgb(self, rng: np.random.Generator, renderer, scene: FrameScene, photo: np.ndarray, bg,
                  randomise: bool, light_photo: np.ndarray | None = None) -> tuple[np.ndarray, dict]:
        """(H, W, 3) uint8 RGB of the frame and the record of its draws and measures.

        `light_photo`: the photo that lights a photo-lit frame (default `photo`). The frame's own photo may carry
        a per-frame tablecloth; the light comes from the bare photo, because the environment cache keeps one
        light per photo name: lighting from a painted photo would make a frame's RGB depend on which frame its
        worker happened to render first."""
        from chocaff.scene.composite import (alpha_composite, apply_randomisation, contact_shadow,
                                             draw_randomisation, glass_refraction, shadow_catcher)
        from chocaff.scene import camera_effects as fx

        look = self.look
        record: dict[str, Any] = {}
        if look.light == "flat":
            from renderers.rgb_renderer import draw_lighting

            lighting = draw_lighting(rng)
            record["lighting"] = lighting.to_json()
        else:
            from chocaff.scene.environment import draw_lighting

            lit_by = photo if light_photo is None else light_photo
            frame_light = draw_lighting(rng, background_name=bg.name, photo=lit_by, pitch_deg=bg.camera_pitch_deg,
                                        scene=self._scene_tag(bg), cache=self.environments)
            lighting = self.environments.ibl(frame_light, lit_by)
            if not look.shadows:
                from dataclasses import replace

                lighting = replace(lighting, lights=tuple(replace(l, shadows=False) for l in lighting.lights))
            record["lighting"] = frame_light.to_json()
        cam = None if look.camera == CameraEffects.off() else fx.draw_camera(rng, look.camera)
        rgba = renderer.render(scene.items, lighting, regions=scene.instance)
        record["plane_shadow"] = None
        if look.shadows and look.light != "flat" and bg.plane_from_json:
            photo, record["plane_shadow"] = self._plane_shadow(scene, lighting, photo, bg, shadow_catcher)
        shadow = None
        if scene.footprint_uv is not None:  # standing on the support plane: a soft contact shadow under it
            shadow = float(rng.uniform(0.3, 0.55))
            photo = contact_shadow(photo, scene.footprint_uv, strength=shadow)
        record["contact_shadow"] = shadow
        if scene.glass and look.light == "flat":  # the flat path's stand-in: a magnifier with a dark rim
            photo = glass_refraction(photo, scene.instance == 1)
        elif scene.glass:  # the photo traced through the glass's walls and base (Snell), then the layer over it
            from chocaff.scene.glass import refract_photo

            obj = scene.items[0]
            photo = refract_photo(photo, scene.instance == 1, obj.mesh.copy().apply_transform(obj.camera_from_mesh),
                                  self.intrinsics)
        if cam is not None:
            z = scene.depth_m[scene.instance == 1]
            distance = float(np.median(z)) if z.size else 0.0
            sigma = fx.defocus_sigma(distance, cam["focus_ratio"], cam["aperture_mm"], float(self.intrinsics.fx))
            rgba = fx.blur_layer(rgba, sigma, cam["motion_length_px"], cam["motion_angle_deg"])
            cam = {**cam, "defocus_sigma_px": round(sigma, 6)}
            if cam["noise"]:  # the photo's sharpness first (a render crisper than the photo is softened), then noise
                rgba, soften = fx.match_sharpness(rgba, photo)
                cam["soften_sigma_px"] = soften
        rgb = alpha_composite(rgba, photo)
        if cam is not None and cam["noise"]:
            rgb, measured = fx.match_noise(rgb, rgba[:, :, 3].astype(np.float32) / 255.0, cam["noise_seed"])
            cam.update(measured)
        params = draw_randomisation(rng) if randomise else None
        if params is not None:
            rgb = apply_randomisation(rgb, params)
        if cam is not None:
            rgb = fx.camera_output(rgb, cam)
        record["randomisation"] = params
        record["camera"] = cam
        return rgb, record

    def _plane_shadow(self, scene: FrameScene, ibl, photo, bg, shadow_catcher):
        from chocaff.scene.shadows import Plane, light_view, light_view_lookup, shadow_window, sun_shadow_strength

        plane = Plane.support(bg.camera_height_m, bg.camera_pitch_deg)
        strength, travel = sun_shadow_strength(ibl, plane)
        if travel is None or strength < MIN_SHADOW_STRENGTH:
            return photo, None
        pts = np.concatenate([np.asarray(i.mesh.vertices) @ np.asarray(i.camera_from_mesh)[:3, :3].T
                              + np.asarray(i.camera_from_mesh)[:3, 3] for i in scene.items])
        height = float(np.mean(pts @ np.asarray(plane.normal) + plane.offset))
        sharp, wide = PENUMBRA_HALF_ANGLE
        half_angle = sharp + (wide - sharp) * (1.0 - strength)
        blur_m = math.tan(half_angle) * max(height, 0.0)
        window = shadow_window(pts, travel, plane, self.intrinsics, self._support_mask(bg), pad_m=3.0 * blur_m)
        if not window.any():
            return photo, {"strength": round(strength, 6), "pixels": 0}
        view = light_view(_triangles(scene.items), travel)
        blur_px = max(1.0, blur_m / view.texel_m)
        cov = light_view_lookup(view.mask, view.ndc_from_camera, plane, self.intrinsics, window, blur_px=blur_px)
        cov[scene.instance > 0] = 0.0  # under the object itself the layer covers the photo anyway
        out = shadow_catcher(photo, cov, strength)
        return out, {"strength": round(strength, 6), "blur_px": round(blur_px, 4),
                     "pixels": int(np.count_nonzero(cov > 0.5))}


def _triangles(items) -> np.ndarray:
    """(T, 3, 3) triangles of the items in the camera frame."""
    out = []
    for i in items:
        m = np.asarray(i.camera_from_mesh, np.float64)
        v = np.asarray(i.mesh.vertices) @ m[:3, :3].T + m[:3, 3]
        out.append(v[np.asarray(i.mesh.faces)])
    return np.concatenate(out)


def _photo_json(photo_file):
    """The JSON beside a photo, or None."""
    from pathlib import Path

    p = Path(photo_file).with_suffix(".json")
    return p if p.is_file() else None
