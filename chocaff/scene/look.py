"""Compositing a frame: a backend's rendered layer over the photo, then what the camera does to the whole.

Why one module: the order matters and is easy to get wrong. An RGB backend (`chocaff.render.raster`,
`chocaff.render.cycles`) hands over `Layers`: the object, arm and clutter drawn under the frame's light
(straight-alpha sRGB), and the photo with what the scene does to it (its shadows on the support
surface, the photo bent by glass). Then, the same for every backend: the camera blurs the rendered layer
(defocus, motion) before it is composited; each rendered part's grain is matched to what surrounds it
(softened where it is more detailed, noise where it is cleaner: `chocaff.scene.camera_effects.match_grain`),
measured after what happens to the whole frame -- the photometric randomisation, then vignetting and JPEG.
Every draw comes from the frame's description (`chocaff.scene.frame`); labels never pass through here. `Look(light="flat", shadows=False,
camera=CameraEffects.off())` is the path before environments (the benchmarks' baseline).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from chocaff.scene.camera_effects import CameraEffects

LIGHTS = ("environment", "flat")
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
        # the keys are only CameraEffects' bool switches (EFFECTS' values), which mypy cannot see
        camera = CameraEffects(**{field: name in names for name, field in EFFECTS.items()})  # type: ignore[arg-type]
        return cls(light=light, shadows=bool(shadows), camera=camera)

    def to_json(self) -> dict:
        return {"light": self.light, "shadows": self.shadows, "camera": self.camera.to_json()}


@dataclass(frozen=True, eq=False)
class Layers:
    """What an RGB backend hands the compositor (all (H, W) as the frame's camera)."""

    rgba: np.ndarray  # (H, W, 4) uint8 straight-alpha sRGB: the frame's meshes under its light
    photo: np.ndarray  # (H, W, 3) uint8 sRGB: the photo as the layer goes over it (cloth, shadows, refraction)
    record: dict  # what the backend did, for the manifest row: {"plane_shadow": ..., "renderer": {...}}


def compose(frame, layers: Layers, depth_m: np.ndarray, instance: np.ndarray) -> tuple[np.ndarray, dict]:
    """(H, W, 3) uint8 RGB of the frame and the camera's record (its draw and what it measured).

    `frame`: the chocaff.scene.frame.FrameDescription whose camera and colour draws apply; `depth_m`,
    `instance`: the exact label pass's (the object's distance sets the defocus)."""
    from chocaff.scene import camera_effects as fx
    from chocaff.scene.composite import alpha_composite, apply_randomisation

    rgba, photo = layers.rgba, layers.photo
    cam = None if frame.camera is None else dict(frame.camera)
    if cam is not None:
        z = depth_m[instance == 1]
        distance = float(np.median(z)) if z.size else 0.0
        sigma = fx.defocus_sigma(distance, cam["focus_ratio"], cam["aperture_mm"], float(frame.intrinsics.fx))
        rgba = fx.blur_layer(rgba, sigma, cam["motion_length_px"], cam["motion_angle_deg"])
        cam["defocus_sigma_px"] = round(sigma, 6)

    def finish(rgb: np.ndarray) -> np.ndarray:  # what happens to the whole frame: colour, then the camera's output
        if frame.randomisation is not None:
            rgb = apply_randomisation(rgb, frame.randomisation)
        return fx.camera_output(rgb, cam) if cam is not None else rgb

    if cam is not None and cam["noise"]:  # the grain of each rendered part matched to its surroundings, finished
        rgb, measured = fx.match_grain(rgba, photo, instance, cam["noise_seed"], finish)
        cam.update(measured)
        return rgb, {"camera": cam}
    return finish(alpha_composite(rgba, photo)), {"camera": cam}
