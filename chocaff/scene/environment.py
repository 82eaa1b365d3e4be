"""The light of a frame: bundled CC0 HDRIs or the background photo wrapped around, as one description.

Why: objects look pasted on when their light has nothing to do with the photo. Each new frame is
lit by an environment -- one of the bundled HDRIs (`backgrounds/hdri/`, CC0, see its ATTRIBUTION.md)
chosen to match the photo's indoor/outdoor tag, or the photo itself wrapped around the camera when
no HDRI goes with it -- scaled so that its mean radiance and colour follow the photo's (exposure and
white balance carry over to the object and the arm).

`FrameLighting` is the frozen, backend-neutral description of that light (which map, its rotation,
its RGB gain, the directional lights added to it); `chocaff.render.new` records its `to_json()` per
frame, the raster path turns it into the renderer's `renderers.ibl.Ibl` with `EnvironmentCache.ibl`,
and a second backend (a path tracer) can read the same map, rotation, gain and lights.

This is the one reader of the bundled HDRIs (`read_hdris`, `read_exr`); the content helpers that
render background views from them use it too.
"""

from __future__ import annotations

from chocaff._compat import renamed

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from chocaff.core.errors import ChocaffError
from chocaff.core.colour import LUMA, srgb_to_linear
from chocaff.core.vectors import vec3

HDRI_FOLDER = "hdri"
HDRI_SCENES = ("indoor", "outdoor")
#: Size of the equirectangular map the lighting maths works on (the HDRIs are 512x256 or 1024x512).
LIGHTING_SIZE = (128, 64)
#: Size of the map a path tracer samples (Cycles): the importance map is 256 wide, reflections want a little more.
PATH_TRACER_SIZE = (512, 256)
#: Half-float HDRIs clip the sun; anything above this is treated as this bright.
MAX_RADIANCE = 30000.0


# --------------------------------------------------------------------------- the bundled HDRIs


@dataclass(frozen=True)
class Hdri:
    """One bundled (or user) HDRI: an equirectangular OpenEXR file and its provenance JSON."""

    name: str  # file stem, unique in its folder
    file: Path
    scene: str  # indoor | outdoor
    licence: str
    source: str
    author: str | None = None
    original: str | None = None  # the Poly Haven asset it was made from, where known

    def read(self) -> np.ndarray:
        return read_exr(self.file)


def read_exr(path: "str | Path") -> np.ndarray:
    """(H, W, 3) float32 linear RGB of an OpenEXR file (non-finite and negative values made safe)."""
    import OpenEXR

    path = Path(path)
    try:
        with OpenEXR.File(str(path)) as f:
            channels = f.channels()
            if "RGB" in channels:
                rgb = np.asarray(channels["RGB"].pixels, np.float32)
            elif all(c in channels for c in "RGB"):
                rgb = np.stack([np.asarray(channels[c].pixels, np.float32) for c in "RGB"], axis=-1)
            else:
                raise ChocaffError(f"EXR has no RGB channels (has {', '.join(sorted(channels))})", path)
    except ChocaffError:
        raise
    except FileNotFoundError:
        raise ChocaffError("HDRI not found", path) from None
    except Exception as exc:  # noqa: BLE001 - OpenEXR raises plain RuntimeError/OSError for unreadable files
        raise ChocaffError(f"cannot read HDRI ({exc.__class__.__name__}: {exc})", path) from None
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.shape[1] != 2 * rgb.shape[0]:
        raise ChocaffError(f"HDRI must be equirectangular (width = 2 x height), got {rgb.shape[1]}x{rgb.shape[0]}", path)
    return np.clip(np.nan_to_num(rgb, nan=0.0, posinf=MAX_RADIANCE), 0.0, MAX_RADIANCE)


def hdri_dir() -> Path:
    from chocaff.core.assets import backgrounds_dir

    return backgrounds_dir() / HDRI_FOLDER


def read_hdris(folder: "str | Path | None" = None) -> tuple[Hdri, ...]:
    """Every `<name>.exr` with its `<name>.json` in `folder` (default: the bundled backgrounds/hdri/), by name."""
    from chocaff.core.jsonio import read_json

    folder = hdri_dir() if folder is None else Path(folder)
    if not folder.is_dir():
        raise ChocaffError("HDRI folder not found", folder)
    out = []
    for exr in sorted(folder.glob("*.exr")):
        meta_path = exr.with_suffix(".json")
        meta = read_json(meta_path, "HDRI JSON", expect=dict)
        scene = str(meta.get("scene", ""))
        if scene not in HDRI_SCENES:
            raise ChocaffError(f"scene must be one of {', '.join(HDRI_SCENES)}, got {scene!r}", meta_path)
        for key in ("licence", "source"):
            if not isinstance(meta.get(key), str) or not meta[key]:
                raise ChocaffError(f"missing {key}", meta_path)
        out.append(Hdri(name=exr.stem, file=exr.resolve(), scene=scene, licence=meta["licence"],
                        source=meta["source"], author=meta.get("author"), original=meta.get("original")))
    if not out:
        raise ChocaffError("no HDRIs (*.exr with a .json beside) in folder", folder)
    return tuple(out)


# --------------------------------------------------------------------------- the photo as an environment


def photo_environment(photo: np.ndarray, size: tuple[int, int] = LIGHTING_SIZE, highlight_gain: float = 2.0) -> np.ndarray:
    """(H, W, 3) float32 equirectangular radiance guessed from a photo, in the camera frame (y up).

    The photo covers the front half of the sphere (azimuth -90..90 degrees left to right, elevation
    -90..90 degrees bottom to top) and is mirrored onto the back half, so light comes from where the
    photo is bright and has its colours: light from a window on the left of the photo comes from the
    left. A photo is low dynamic range; its brightest pixels stand for light sources, so the top of the
    range is expanded (radiance x (1 + highlight_gain * t^4) for linear value t)."""
    import cv2

    w, h = size
    small = srgb_to_linear(cv2.resize(photo, (w // 2, h), interpolation=cv2.INTER_AREA) / 255.0)
    lum = small @ LUMA.astype(np.float32)
    small = small * (1.0 + highlight_gain * np.clip(lum, 0, 1) ** 4)[:, :, None]
    back = small[:, ::-1]
    # columns: back-left half mirrored | the photo | back-right half mirrored
    return np.ascontiguousarray(np.concatenate([back[:, w // 4:], small, back[:, : w // 4]], axis=1), np.float32)


def map_without_sun(env: np.ndarray, direction: np.ndarray, colour: np.ndarray) -> np.ndarray:
    """A copy of an equirectangular map (its own frame) with a sun's light taken out where it comes from (pure).

    The raster path removes a frame's sun from the map's spherical harmonics and draws it as a directional light;
    a path tracer needs the same split in the image itself: radiance is taken away in a soft cone round the
    sun's `direction` (where the light travels from, map frame), in proportion to the radiance there, until the
    irradiance it gave along `direction` equals `colour` (linear RGB, map units, per channel). The cone widens
    (up to a hemisphere) until the map holds enough light there, so no pixel goes below zero."""
    from renderers.ibl import directions, solid_angles

    env = np.asarray(env, np.float32)
    h, w = env.shape[:2]
    d = np.asarray(direction, np.float64)
    d = d / max(float(np.linalg.norm(d)), 1e-12)
    cos = directions(h, w) @ d
    sa = solid_angles(h, w)[:, :, None]
    target = np.maximum(np.asarray(colour, np.float64), 0.0)
    out = env.astype(np.float64)
    for half_deg in (10.0, 20.0, 35.0, 50.0, 70.0, 90.0):
        c0 = math.cos(math.radians(half_deg))
        weight = np.clip((cos - c0) / max(1.0 - c0, 1e-6), 0.0, 1.0)[:, :, None]
        given = (env * weight * np.clip(cos, 0.0, None)[:, :, None] * sa).reshape(-1, 3).sum(axis=0)
        if np.all(given >= target - 1e-9) or half_deg == 90.0:
            k = np.where(given > 1e-12, np.minimum(target / np.maximum(given, 1e-12), 1.0), 0.0)
            out = env * (1.0 - weight * k[None, None, :])
            break
    return np.ascontiguousarray(np.maximum(out, 0.0), dtype=np.float32)


# --------------------------------------------------------------------------- the per-frame description


@dataclass(frozen=True)
class EnvironmentConfig:
    """Ranges of the per-frame lighting draw (each uniform unless said otherwise)."""

    photo_share: float = 0.35  # frames lit by the photo itself (the rest by a matching HDRI)
    own_share: float = 0.7  # of the HDRI-lit frames of a photo that is a view of a bundled HDRI: lit by that one
    exposure: tuple[float, float] = (1.2, 2.2)  # env mean radiance = this x the photo's mean (log-uniform)
    white_balance: float = 0.7  # 0: the HDRI's own colour, 1: the photo's grey-world colour
    sun_share: tuple[float, float] = (0.5, 0.9)  # of the environment's band-1 light moved into a sun
    extra_light_probability: float = 0.25
    extra_light_intensity: tuple[float, float] = (0.3, 1.0)  # x the environment's mean irradiance

    def to_json(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


@dataclass(frozen=True)
class Light:
    """A directional light: `direction` is where the light travels (OpenGL camera frame), colour linear RGB
    irradiance at normal incidence in the environment's units (after the gain)."""

    direction: tuple[float, float, float]
    colour: tuple[float, float, float]
    kind: str = "sun"  # sun (taken from the environment) | extra (a random added light)

    def to_json(self) -> dict:
        return {"kind": self.kind, "direction": [round(v, 6) for v in self.direction],
                "colour": [round(v, 6) for v in self.colour]}


@dataclass(frozen=True)
class FrameLighting:
    """The light of one frame, for any backend. The environment map is `hdri` (a bundled file) or, for
    source "photo", `photo_environment(<the frame's background photo>)`; a direction d in the map's frame
    is `camera_from_env @ d` in the OpenGL camera frame; radiance is the map's times `gain` (RGB). The
    `lights` are directional lights on top; a sun's energy has been taken out of the map's low
    frequencies (so a backend that renders the map in full should leave the sun out)."""

    source: str  # hdri | photo
    name: str  # HDRI name, or the photo's file name
    hdri_file: str | None
    yaw_deg: float
    camera_from_env: tuple[tuple[float, float, float], ...]
    gain: tuple[float, float, float]
    lights: tuple[Light, ...] = ()
    params: dict = field(default_factory=dict, compare=False)  # the draws, for the manifest

    def to_json(self) -> dict:
        return {"source": self.source, "name": self.name, "yaw_deg": round(self.yaw_deg, 6),
                "gain": [round(v, 6) for v in self.gain], "lights": [l.to_json() for l in self.lights],
                **self.params}


def camera_from_env(pitch_deg: float, yaw_deg: float) -> np.ndarray:
    """Rotation taking a y-up map, turned by `yaw_deg` about up, into a camera pitched down by `pitch_deg`
    (world up is (0, cos p, sin p) in the OpenGL camera, see chocaff.scene.sampler)."""
    p, y = math.radians(pitch_deg), math.radians(yaw_deg)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(p), -math.sin(p)], [0.0, math.sin(p), math.cos(p)]])
    ry = np.array([[math.cos(y), 0.0, math.sin(y)], [0.0, 1.0, 0.0], [-math.sin(y), 0.0, math.cos(y)]])
    return rx @ ry


def photo_statistics(photo: np.ndarray) -> np.ndarray:
    """Mean linear RGB of a photo (grey world): what its light's brightness and colour are matched to."""
    import cv2

    small = cv2.resize(photo, (64, 48), interpolation=cv2.INTER_AREA)
    return srgb_to_linear(small / 255.0).reshape(-1, 3).mean(axis=0).astype(np.float64)


class EnvironmentCache:
    """Per-process cache of the maps' SH and prefiltered atlases (keyed by map), and the HDRI records."""

    def __init__(self, hdris: Sequence[Hdri] | None = None) -> None:
        self._hdris = tuple(hdris) if hdris is not None else None
        self._maps: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._images: dict[str, np.ndarray] = {}

    @property
    def hdris(self) -> tuple[Hdri, ...]:
        if self._hdris is None:
            self._hdris = read_hdris()
        return self._hdris

    def map_data(self, key: str, load) -> tuple[np.ndarray, np.ndarray]:
        """(sh (9, 3), atlas) of the map `load()` returns, computed once per key."""
        got = self._maps.get(key)
        if got is None:
            from renderers.ibl import prefilter_atlas, project_sh

            import cv2

            env = cv2.resize(load(), LIGHTING_SIZE, interpolation=cv2.INTER_AREA)
            got = self._maps[key] = (project_sh(env), prefilter_atlas(env))
        return got

    def map_image(self, lighting: "FrameLighting", photo: np.ndarray | None, size: tuple[int, int] = PATH_TRACER_SIZE
                  ) -> np.ndarray:
        """(H, W, 3) float32 equirectangular map of a frame's light at `size` (the HDRI area-resampled, or the
        photo wrapped round), cached per map: what a path tracer samples."""
        import cv2

        key = f"{lighting.source}:{lighting.name}:{size[0]}x{size[1]}"
        got = self._images.get(key)
        if got is None:
            if lighting.source == "photo":
                if photo is None:
                    raise ValueError("a photo-lit frame needs its photo")
                env = photo_environment(photo)
            else:
                env = next(h for h in self.hdris if h.name == lighting.name).read()
            interp = cv2.INTER_AREA if env.shape[1] > size[0] else cv2.INTER_LINEAR
            got = self._images[key] = cv2.resize(env, size, interpolation=interp)
            got.setflags(write=False)
        return got

    def frame_data(self, lighting: FrameLighting, photo: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        if lighting.source == "photo":
            if photo is None:
                raise ValueError("a photo-lit frame needs its photo")
            return self.map_data(f"photo:{lighting.name}", lambda: photo_environment(photo))
        hdri = next(h for h in self.hdris if h.name == lighting.name)
        return self.map_data(f"hdri:{hdri.name}", hdri.read)

    def ibl(self, lighting: FrameLighting, photo: np.ndarray | None = None):
        """The renderer's `Ibl` for a frame: the map's SH less the sun, its atlas, rotation, gain, lights."""
        from renderers.ibl import DirectionalLight, Ibl, remove_directional

        sh, atlas = self.frame_data(lighting, photo)
        rot = np.asarray(lighting.camera_from_env, np.float64)
        gain = np.asarray(lighting.gain)
        for light in lighting.lights:
            if light.kind == "sun":  # its energy came out of the map: take it from the SH (in the map's frame)
                d_env = rot.T @ (-np.asarray(light.direction))
                sh = remove_directional(sh, d_env, np.asarray(light.colour) / np.maximum(gain, 1e-12))
        lights = tuple(DirectionalLight(l.direction, l.colour, shadows=True) for l in lighting.lights)
        key = f"{lighting.source}:{lighting.name}"
        return Ibl(sh=sh, atlas=atlas, camera_from_env=rot, gain=vec3(gain), lights=lights,
                   atlas_key=key)


#: The camera-side irradiance the exposure is metered on, as a factor of the map's mean radiance, is kept in this range.
CAMERA_METERING_RANGE = (0.4, 2.5)


def draw_environment_lighting(rng: np.random.Generator, *, background_name: str, photo: np.ndarray, pitch_deg: float,
                              scene: str | None, cache: EnvironmentCache,
                              config: EnvironmentConfig = EnvironmentConfig(),
                              own: tuple[str, float] | None = None) -> FrameLighting:
    """One frame's light. The draw order is fixed (source, HDRI, yaw, exposure, sun share, extra light, own), so
    it depends only on the generator state; every draw is in `params` and so in the manifest. `own`: the bundled
    HDRI the photo is a view of and the turn that shows it (a room view's JSON): `own_share` of the HDRI-lit frames
    are lit by exactly that panorama at that turn -- the light the view was taken in, its window where the photo
    shows it."""
    from renderers.ibl import dominant_light, irradiance

    use_photo = bool(rng.uniform() < config.photo_share)
    pool = [h for h in cache.hdris if scene is None or h.scene == scene] or list(cache.hdris)
    pick = int(rng.integers(0, len(pool)))
    yaw = float(rng.uniform(-180.0, 180.0))
    exposure = float(math.exp(rng.uniform(*np.log(config.exposure))))
    sun_share = float(rng.uniform(*config.sun_share))
    extra = bool(rng.uniform() < config.extra_light_probability)
    extra_u = rng.uniform(size=4)
    use_own = bool(rng.uniform() < config.own_share)
    own_name, own_yaw = own if own is not None else (None, 0.0)
    mine = [h for h in cache.hdris if h.name == own_name]
    if mine and use_own and not use_photo:
        pool, pick, yaw = mine, 0, float(own_yaw)
    if use_photo:
        source, name, file, yaw, rot = "photo", background_name, None, 0.0, np.eye(3)
        sh, _ = cache.map_data(f"photo:{background_name}", lambda: photo_environment(photo))
    else:
        h = pool[pick]
        source, name, file = "hdri", h.name, str(h.file)
        rot = camera_from_env(pitch_deg, yaw)
        sh, _ = cache.frame_data(FrameLighting("hdri", h.name, file, yaw, (), (1, 1, 1)), None)
    # exposure and white balance: the light a surface facing the camera receives (irradiance / pi, as the camera
    # meters its subject) becomes exposure x the photo's mean; the colour of the map's mean radiance (its SH DC
    # term) is turned to the photo's. Why the camera side: a room lit from behind the camera lights what is held
    # towards it, a window in view backlights it; metering the map's mean alone left held objects' brightness
    # unrelated to the photo's (CAMERA_METERING_RANGE keeps a map dark behind the camera from blowing it up).
    target = photo_statistics(photo)
    mean = np.maximum(np.asarray(sh)[0] * 0.282095, 1e-9)
    facing = irradiance(np.asarray(sh), rot.T @ np.array([0.0, 0.0, 1.0])) / math.pi
    lo, hi = CAMERA_METERING_RANGE
    metered = float(mean @ LUMA) * float(np.clip(float(facing @ LUMA) / max(float(mean @ LUMA), 1e-9), lo, hi))
    t_lum, m_lum = max(float(target @ LUMA), 1e-6), metered
    tint = (target / t_lum) / np.maximum(mean / float(mean @ LUMA), 1e-6)
    wb = 1.0 if use_photo else config.white_balance
    gain = exposure * (t_lum / m_lum) * np.power(np.maximum(tint, 1e-3), wb if not use_photo else 0.0)
    lights: list[Light] = []
    d_env, colour = dominant_light(sh)
    d_cam = rot @ d_env
    # the sun: a share of the band-1 light, never more than 70% of the map's mean (the SH stays positive)
    c = sun_share * colour
    c = np.minimum(c, 0.7 * np.asarray(sh)[0] / 0.282095)
    if float(c @ LUMA) > 1e-6:
        lights.append(Light(vec3(-d_cam), vec3(c * gain), "sun"))
    if extra:
        az, el = 2.0 * math.pi * extra_u[0], math.radians(15.0 + 60.0 * extra_u[1])
        src = np.array([math.cos(el) * math.sin(az), math.sin(el), math.cos(el) * math.cos(az)])
        src = camera_from_env(pitch_deg, 0.0) @ src
        mean_e = float(irradiance(sh, np.array([0.0, 1.0, 0.0])) @ LUMA) / math.pi
        lo, hi = config.extra_light_intensity
        strength = (lo + (hi - lo) * extra_u[2]) * max(mean_e, 1e-6) * math.pi
        warm = 0.85 + 0.3 * extra_u[3]  # a little warmer or cooler than white
        col = np.array([warm, 1.0, 2.0 - warm]) * strength * gain
        lights.append(Light(vec3(-src), vec3(col), "extra"))
    params = {"exposure": round(exposure, 6), "sun_share": round(sun_share, 6), "extra_light": extra,
              "own_view": bool(mine and use_own and not use_photo)}
    return FrameLighting(source, name, file, yaw, tuple(vec3(row) for row in rot), vec3(gain), tuple(lights), params)


__getattr__ = renamed(__name__, {"load_hdris": "read_hdris"})  # 0.1's verbs, for one release
