"""Alpha compositing of a rendered RGBA layer over a photo, and domain randomisation.

Both are pure functions of their inputs (randomisation takes its numpy Generator
from the caller), so a frame is reproducible from (run seed, frame index). The
randomisation parameters are returned as a plain dict: the manifest records them
per frame, so a trainer can filter or re-weight by them.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


def alpha_composite(rgba: np.ndarray, background: np.ndarray) -> np.ndarray:
    """Straight (non-premultiplied) RGBA uint8 over an RGB uint8 photo of the same size -> RGB uint8."""
    if rgba.shape[:2] != background.shape[:2] or rgba.shape[2] != 4 or background.shape[2] != 3:
        raise ValueError(f"cannot composite {rgba.shape} over {background.shape}")
    out = background.copy()
    x, y, w, h = cv2.boundingRect(np.ascontiguousarray(rgba[:, :, 3]))  # only the covered box needs work
    if w == 0 or h == 0:
        return out
    layer, under = rgba[y:y + h, x:x + w], out[y:y + h, x:x + w]
    alpha = layer[:, :, 3]
    full = alpha == 255
    under[full] = layer[full, :3]
    part = (alpha > 0) & ~full
    if part.any():  # only the partly covered pixels need arithmetic
        a = alpha[part].astype(np.float32)[:, None] / 255.0
        mix = layer[part, :3].astype(np.float32) * a + under[part].astype(np.float32) * (1.0 - a)
        under[part] = np.clip(np.rint(mix), 0, 255).astype(np.uint8)
    return out


@dataclass(frozen=True)
class Randomisation:
    """Ranges of the photometric randomisation (each draw is uniform in its range)."""

    brightness: float = 0.15  # multiplicative gain 1 +- this
    contrast: float = 0.15  # around the image mean
    saturation: float = 0.2
    hue_deg: float = 4.0
    blur_probability: float = 0.3
    blur_sigma: tuple[float, float] = (0.4, 1.2)
    noise_sigma: tuple[float, float] = (0.0, 4.0)  # grey levels (of 255)

    def to_json(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


def draw_randomisation(rng: np.random.Generator, ranges: Randomisation = Randomisation()) -> dict:
    """One frame's parameters; the draw order is fixed so results depend only on the generator state."""
    u = rng.uniform(-1.0, 1.0, size=4)
    blur = bool(rng.uniform() < ranges.blur_probability)
    sigma = float(rng.uniform(*ranges.blur_sigma))
    noise = float(rng.uniform(*ranges.noise_sigma))
    noise_seed = int(rng.integers(0, 2**31 - 1))
    return {
        "brightness": float(1.0 + ranges.brightness * u[0]),
        "contrast": float(1.0 + ranges.contrast * u[1]),
        "saturation": float(1.0 + ranges.saturation * u[2]),
        "hue_deg": float(ranges.hue_deg * u[3]),
        "blur_sigma": sigma if blur else 0.0,
        "noise_sigma": noise,
        "noise_seed": noise_seed,
    }


_RGB2YIQ = np.array([[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]])
_YIQ2RGB = np.linalg.inv(_RGB2YIQ)


def colour_matrix(params: dict, mean: float) -> np.ndarray:
    """The colour jitter as one 3x4 affine map on RGB (pure): brightness and contrast scale about the image
    mean, saturation and hue act on the chroma (I, Q) of YIQ, so greys stay grey and luma is kept."""
    b, c, s = float(params["brightness"]), float(params["contrast"]), float(params["saturation"])
    h = np.deg2rad(float(params["hue_deg"]))
    chroma = np.array([[1.0, 0.0, 0.0], [0.0, s * np.cos(h), -s * np.sin(h)], [0.0, s * np.sin(h), s * np.cos(h)]])
    m = np.zeros((3, 4))
    m[:, :3] = b * c * (_YIQ2RGB @ chroma @ _RGB2YIQ)
    m[:, 3] = mean * b * (1.0 - c)
    return m


def apply_randomisation(rgb: np.ndarray, params: dict) -> np.ndarray:
    """Colour jitter (one affine colour map), then optional Gaussian blur, then Gaussian noise."""
    mean = sum(cv2.mean(rgb)[:3]) / 3.0  # all pixels and channels (OpenCV's sum: ~5x faster than numpy's)
    img = cv2.transform(rgb.astype(np.float32), colour_matrix(params, mean).astype(np.float32))
    if params["blur_sigma"] > 0:
        img = cv2.GaussianBlur(img, (0, 0), params["blur_sigma"])
    noise = np.zeros(img.shape, np.float32)
    if params["noise_sigma"] > 0:
        # OpenCV's generator (seeded per frame from the recorded noise_seed) is ~5x faster than numpy's here
        cv2.setRNGSeed(int(params["noise_seed"]))
        sigma = float(params["noise_sigma"])
        # one flat channel: a scalar sigma would reach channel 0 only (OpenCV takes scalars; its stubs say arrays)
        cv2.randn(noise.reshape(-1), 0.0, sigma)  # type: ignore[call-overload]
    # add, round half to even, saturate to 0..255 and convert in one pass (== clip(rint(img + noise)))
    return cv2.add(img, noise, dtype=cv2.CV_8U)


def contact_shadow(photo: np.ndarray, footprint_uv: np.ndarray, *, strength: float = 0.45,
                   blur_px: float | None = None) -> np.ndarray:
    """Darken the photo under a table-top object: its footprint polygon (pixels), filled, softened and
    multiplied in, so a standing container does not look pasted on. Blur defaults to a tenth of the
    footprint's width."""
    if len(footprint_uv) < 3 or strength <= 0:
        return photo
    import cv2 as _cv2

    hull = _cv2.convexHull(np.round(footprint_uv * 4).astype(np.int32))  # 2 fractional bits
    shade: np.ndarray = np.zeros(photo.shape[:2], np.float32)
    _cv2.fillConvexPoly(shade, hull, 1.0, lineType=_cv2.LINE_AA, shift=2)
    width = float(np.ptp(footprint_uv[:, 0])) if len(footprint_uv) else 0.0
    sigma = blur_px if blur_px is not None else max(1.5, 0.12 * width)
    shade = _cv2.GaussianBlur(shade, (0, 0), sigma)
    out = photo.astype(np.float32) * (1.0 - strength * np.clip(shade, 0, 1))[:, :, None]
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def glass_refraction(photo: np.ndarray, region: np.ndarray, *, shift_px: float = 6.0, rim_px: float = 2.0,
                     rim_darkening: float = 0.45) -> np.ndarray:
    """What a clear container does to the photo seen through it, approximately: the background inside the
    glass's silhouette is magnified towards the silhouette's middle (a thick lens) and darkened along the rim,
    where real glass reflects most and transmits least (Fresnel). Rasterised glass alone would be an almost
    invisible tint; the straight-alpha glass layer is composited over this result."""
    if not region.any():
        return photo
    inside = region.astype(np.uint8)
    dist = cv2.distanceTransform(inside, cv2.DIST_L2, 3)
    ys, xs = np.nonzero(region)
    cy, cx = float(ys.mean()), float(xs.mean())
    depth = dist / max(float(dist.max()), 1e-6)  # 0 at the rim, 1 in the middle
    yy, xx = np.mgrid[0 : photo.shape[0], 0 : photo.shape[1]].astype(np.float32)
    # sample closer to the centre: a magnifying lens whose strength grows towards the rim
    r = np.maximum(np.hypot(xx - cx, yy - cy), 1e-3)
    pull = (shift_px * (1.0 - depth) * region).astype(np.float32)
    map_x = xx - pull * (xx - cx) / r
    map_y = yy - pull * (yy - cy) / r
    warped = cv2.remap(photo, map_x, map_y, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    rim = np.exp(-dist / max(rim_px, 1e-3)) * region
    out = warped.astype(np.float32) * (1.0 - rim_darkening * rim)[:, :, None]
    out = np.where(region[:, :, None], out, photo.astype(np.float32))
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def shadow_catcher(photo: np.ndarray, coverage: np.ndarray, strength: float) -> np.ndarray:
    """Darken the photo where a shadow falls: photo x (1 - strength x coverage), coverage in [0, 1] (the
    shadow catcher of a compositor: the support surface is the photo's own, never a painted plane)."""
    if strength <= 0:
        return photo
    x, y, w, h = cv2.boundingRect((coverage > 0).astype(np.uint8))
    out = photo.copy()
    if w == 0 or h == 0:
        return out
    shade = 1.0 - float(strength) * np.clip(coverage[y:y + h, x:x + w], 0.0, 1.0)
    out[y:y + h, x:x + w] = np.clip(np.rint(photo[y:y + h, x:x + w].astype(np.float32) * shade[:, :, None]), 0, 255)
    return out
