"""What the camera does to a mixed-reality frame: defocus, motion blur, sensor noise, vignetting, JPEG.

Why: the photo was taken by a real camera, the object was rasterised; unless the rendered pixels
carry the same optics and sensor statistics as the photo around them, a network can learn to find
the object by its cleanliness. Measured before this module, the high-frequency residual (grey minus
a 1.5 px Gaussian blur) inside rendered regions was 0.68x the photo's in a ring around them; CHOC's
own frames match within 1.2x. So:
- defocus and motion blur act on the rendered layer only (the photo already has its own), before
  compositing, on premultiplied RGBA so edges blend as a lens would blur them;
- grain (noise, texture detail and what the camera's processing leaves of them) is matched per rendered part
  to what surrounds it (`match_grain`: the median absolute residual in the ring 3-15 px round it, photo,
  cloth and clutter alike): a part more detailed than its surroundings is softened, a cleaner one gets noise,
  measured after the whole frame's colour randomisation and JPEG;
- vignetting and JPEG re-encoding act on the whole frame, as the camera's would.
Each effect is switchable (`CameraEffects`), each frame's draw is recorded (`draw_camera`), and none
touches labels, masks, amodal masks or depth (they come from the exact label renderer).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

#: Sigma of the blur whose residual measures sharpness and noise (the issue's measure).
RESIDUAL_SIGMA = 1.5
#: Std of (identity - Gaussian(1.5)) applied to unit white noise: sqrt(1 - 2 g(0) + sum g^2).
_NOISE_RESIDUAL_GAIN = math.sqrt(1.0 - 2.0 / (2.0 * math.pi * RESIDUAL_SIGMA ** 2)
                                 + 1.0 / (4.0 * math.pi * RESIDUAL_SIGMA ** 2))
RING_PX = (3, 15)  # the ring round a rendered region: from this many pixels out to this many
GRAIN_ERODE_PX = 3  # the rendered region less this border is what its grain is measured on


@dataclass(frozen=True)
class CameraEffects:
    """Which effects run and their ranges (each draw uniform in its range)."""

    defocus: bool = True
    defocus_probability: float = 0.3  # frames focused off the object (the rest: on it, sharp)
    focus_ratio: tuple[float, float] = (0.5, 2.0)  # focus distance / object distance (log-uniform)
    aperture_mm: tuple[float, float] = (2.0, 8.0)  # entrance pupil diameter
    motion_blur: bool = True
    motion_probability: float = 0.25
    motion_length_px: tuple[float, float] = (1.0, 5.0)
    noise: bool = True  # match the photo's residual (estimated per frame)
    vignetting: bool = True
    vignetting_strength: tuple[float, float] = (0.0, 0.25)
    jpeg: bool = True
    jpeg_probability: float = 0.5
    jpeg_quality: tuple[int, int] = (70, 95)

    @classmethod
    def off(cls) -> "CameraEffects":
        return cls(defocus=False, motion_blur=False, noise=False, vignetting=False, jpeg=False)

    def to_json(self) -> dict:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.__dict__.items()}


def draw_camera(rng: np.random.Generator, effects: CameraEffects = CameraEffects()) -> dict:
    """One frame's camera parameters. Every draw is made whether or not its effect is on, in a fixed order,
    so switching one effect off changes no other frame's or effect's value."""
    u = rng.uniform(size=9)
    seed = int(rng.integers(0, 2**31 - 1))
    lo, hi = effects.jpeg_quality
    return {
        "focus_ratio": float(math.exp(math.log(effects.focus_ratio[0]) + u[1] * math.log(
            effects.focus_ratio[1] / effects.focus_ratio[0]))) if effects.defocus and u[0] < effects.defocus_probability
        else 1.0,
        "aperture_mm": float(effects.aperture_mm[0] + u[6] * np.ptp(effects.aperture_mm)),
        "motion_length_px": float(effects.motion_length_px[0] + u[3] * np.ptp(effects.motion_length_px))
        if effects.motion_blur and u[2] < effects.motion_probability else 0.0,
        "motion_angle_deg": float(360.0 * u[4]),
        "vignetting": float(effects.vignetting_strength[0] + u[5] * np.ptp(effects.vignetting_strength))
        if effects.vignetting else 0.0,
        "jpeg_quality": int(round(lo + u[7] * (hi - lo))) if effects.jpeg and u[8] < effects.jpeg_probability
        else 0,
        "noise": bool(effects.noise),
        "noise_seed": seed,
    }


# --------------------------------------------------------------------------- pure image operations


def defocus_sigma(distance_m: float, focus_ratio: float, aperture_mm: float, fx: float) -> float:
    """Gaussian sigma (px) of the thin-lens circle of confusion of a point at `distance_m` when the lens is
    focused at `focus_ratio * distance_m`: diameter = fx * A * |z - z_f| / (z z_f), sigma ~ diameter / 2.4."""
    z, zf = float(distance_m), float(distance_m) * float(focus_ratio)
    if z <= 0 or zf <= 0:
        return 0.0
    return float(fx * aperture_mm * 1e-3 * abs(z - zf) / (z * zf) / 2.4)


def _premultiplied(rgba: np.ndarray) -> np.ndarray:
    f = rgba.astype(np.float32)
    f[:, :, :3] *= f[:, :, 3:] / 255.0
    return f


def _straight(pre: np.ndarray) -> np.ndarray:
    out = np.zeros(pre.shape, np.uint8)
    a = pre[:, :, 3:]
    with np.errstate(divide="ignore", invalid="ignore"):
        rgb = np.where(a > 0, pre[:, :, :3] * 255.0 / np.maximum(a, 1e-6), 0.0)
    out[:, :, :3] = np.clip(np.rint(rgb), 0, 255)
    out[:, :, 3] = np.clip(np.rint(a[:, :, 0]), 0, 255)
    return out


def motion_kernel(length_px: float, angle_deg: float) -> np.ndarray:
    """A normalised line kernel (box along the motion, anti-aliased), odd size."""
    n = int(math.ceil(length_px)) | 1
    k: np.ndarray = np.zeros((n * 4 + 1, n * 4 + 1), np.float32)
    c = n * 2
    t = math.radians(angle_deg)
    dx, dy = math.cos(t) * length_px * 2, math.sin(t) * length_px * 2  # drawn at 4x, then reduced
    cv2.line(k, (int(round(c * 4 - dx)), int(round(c * 4 - dy))), (int(round(c * 4 + dx)), int(round(c * 4 + dy))),
             1.0, thickness=1, lineType=cv2.LINE_AA, shift=2)
    k = cv2.resize(k, (n, n), interpolation=cv2.INTER_AREA) if n > 1 else np.ones((1, 1), np.float32)
    s = float(k.sum())
    return k / s if s > 0 else np.ones((1, 1), np.float32)


def blur_layer(rgba: np.ndarray, defocus_sigma_px: float, motion_length_px: float, motion_angle_deg: float) -> np.ndarray:
    """Defocus (Gaussian) and motion (line) blur of a straight-alpha RGBA layer, done premultiplied."""
    if defocus_sigma_px <= 0 and motion_length_px <= 0:
        return rgba
    x, y, w, h = cv2.boundingRect(np.ascontiguousarray(rgba[:, :, 3]))
    if w == 0 or h == 0:
        return rgba
    pad = int(math.ceil(3 * defocus_sigma_px + motion_length_px)) + 2
    H, W = rgba.shape[:2]
    x0, y0, x1, y1 = max(x - pad, 0), max(y - pad, 0), min(x + w + pad, W), min(y + h + pad, H)
    pre = _premultiplied(rgba[y0:y1, x0:x1])
    if defocus_sigma_px > 0:
        pre = cv2.GaussianBlur(pre, (0, 0), defocus_sigma_px, borderType=cv2.BORDER_CONSTANT)
    if motion_length_px > 0:
        pre = cv2.filter2D(pre, -1, motion_kernel(motion_length_px, motion_angle_deg), borderType=cv2.BORDER_CONSTANT)
    out = rgba.copy()
    out[y0:y1, x0:x1] = _straight(pre)
    return out


def residual(grey: np.ndarray) -> np.ndarray:
    """High-frequency residual: grey minus its 1.5 px Gaussian blur (float32)."""
    g = grey.astype(np.float32)
    return g - cv2.GaussianBlur(g, (0, 0), RESIDUAL_SIGMA)


def _window(region: np.ndarray, pad: int) -> tuple[slice, slice]:
    """The bounding box of a boolean region, padded and clipped to the image (measures run on it only)."""
    x, y, w, h = cv2.boundingRect(region.astype(np.uint8))
    H, W = region.shape
    return slice(max(y - pad, 0), min(y + h + pad, H)), slice(max(x - pad, 0), min(x + w + pad, W))


_BLUR_REACH = int(math.ceil(4 * RESIDUAL_SIGMA)) + 1  # the 1.5 px kernel's half-width (OpenCV's size rule)


def median_residual(rgb: np.ndarray, region: np.ndarray) -> float:
    """Median absolute residual of the grey image over a boolean region (NaN if empty): the grain measure. Computed
    on the region's box padded by the blur's reach, which gives the same values as on the whole image inside it."""
    if not region.any():
        return float("nan")
    ys, xs = _window(region, _BLUR_REACH)
    grey = cv2.cvtColor(np.ascontiguousarray(rgb[ys, xs]), cv2.COLOR_RGB2GRAY)
    return float(np.median(np.abs(residual(grey)[region[ys, xs]])))


def ring(region: np.ndarray, ring_px: tuple[int, int] = RING_PX) -> np.ndarray:
    """The band of pixels more than ring_px[0] and at most ring_px[1] pixels (Euclidean) outside a region."""
    out = np.zeros(region.shape, bool)
    if not region.any():
        return out
    ys, xs = _window(region, ring_px[1] + 1)
    dist = cv2.distanceTransform((~region[ys, xs]).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    out[ys, xs] = (dist > ring_px[0]) & (dist <= ring_px[1])
    return out


def interior(region: np.ndarray, px: int = 2) -> np.ndarray:
    """A region less its `px`-pixel border (its edges are anti-aliasing, not texture)."""
    out = np.zeros(region.shape, bool)
    if not region.any():
        return out
    ys, xs = _window(region, px + 1)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * px + 1,) * 2)
    out[ys, xs] = cv2.erode(region[ys, xs].astype(np.uint8), kernel) > 0
    return out


@functools.lru_cache(maxsize=4)
def _radius2(h: int, w: int) -> np.ndarray:
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    return ((xx - (w - 1) / 2) ** 2 + (yy - (h - 1) / 2) ** 2) / (((w - 1) / 2) ** 2 + ((h - 1) / 2) ** 2)


def vignette(rgb: np.ndarray, strength: float) -> np.ndarray:
    """Radial fall-off 1 - strength * r^2 (r = 1 at the image corners), rounded half to even."""
    if strength <= 0:
        return rgb
    gain = 1.0 - np.float32(strength) * _radius2(*rgb.shape[:2])
    return cv2.multiply(rgb.astype(np.float32), cv2.merge([gain, gain, gain]), dtype=cv2.CV_8U)


def jpeg_roundtrip(rgb: np.ndarray, quality: int) -> np.ndarray:
    """Encode as JPEG at `quality` and decode again (OpenCV's libjpeg: deterministic)."""
    if quality <= 0:
        return rgb
    ok, buf = cv2.imencode(".jpg", rgb[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    back = cv2.imdecode(buf, cv2.IMREAD_COLOR) if ok else None
    if back is None:
        raise RuntimeError("JPEG encoding failed")
    return np.ascontiguousarray(back[:, :, ::-1])


#: Grain matching (`match_grain`): the rendered part's grain is brought within this factor of its surroundings'.
GRAIN_TOLERANCE = 1.2
SOFTEN_SIGMAS_PX = (0.35, 0.5, 0.7, 0.9, 1.2, 1.6, 2.2)
MIN_RING_PIXELS = 40


@dataclass(frozen=True)
class GrainPart:
    """One rendered part: a mesh's pixels (an instance id) inside one connected piece of the rendered layer, the
    piece's surroundings (the ring round it, outside everything rendered) and the grain it is matched to."""

    part: np.ndarray  # (H, W) bool
    inside: np.ndarray  # the part less its 3-pixel border (what is measured)
    around: np.ndarray  # the ring 3-15 px round its piece, outside every rendered pixel


def grain_parts(instance: np.ndarray) -> list[GrainPart]:
    """The frame's rendered parts (exact instances): each instance id within each connected piece of the rendered
    region, with the ring round its piece. Why per piece: an object standing on a cloth and an arm over the room
    behind must each match what is round them, wherever they stand."""
    rendered = instance > 0
    count, pieces = cv2.connectedComponents(rendered.astype(np.uint8), connectivity=8)
    out = []
    for c in range(1, count):
        piece = pieces == c
        around = ring(piece, RING_PX) & ~rendered
        if np.count_nonzero(around) < MIN_RING_PIXELS:
            around = ring(piece, (RING_PX[0], 3 * RING_PX[1])) & ~rendered
        for inst in np.unique(instance[piece]):
            part = piece & (instance == inst)
            inside = interior(part, GRAIN_ERODE_PX)
            if inside.any() and around.any():
                out.append(GrainPart(part, inside, around))
    return out


def _soften(layer: np.ndarray, p: "GrainPart", goal: float) -> tuple[np.ndarray, float]:
    """The layer with one part (and a 2-pixel rim) softened by the smallest Gaussian of SOFTEN_SIGMAS_PX that
    brings its grain within GRAIN_TOLERANCE of `goal` (the largest where none does; binary search), blurred
    premultiplied on the part's box only; (layer, sigma), sigma 0 when it needs none."""
    if median_residual(layer[:, :, :3], p.inside) <= GRAIN_TOLERANCE * goal:
        return layer, 0.0
    ys, xs = _window(p.part, int(math.ceil(3 * SOFTEN_SIGMAS_PX[-1])) + _BLUR_REACH + 2)
    crop = layer[ys, xs]
    pre = _premultiplied(crop)
    grow = cv2.dilate(p.part[ys, xs].astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))) > 0
    inside = p.inside[ys, xs]

    def trial(sigma: float) -> np.ndarray:
        blurred = _straight(cv2.GaussianBlur(pre, (0, 0), sigma, borderType=cv2.BORDER_CONSTANT))
        out = crop.copy()
        out[grow, :3] = blurred[grow, :3]
        return out

    lo, hi, best = 0, len(SOFTEN_SIGMAS_PX) - 1, len(SOFTEN_SIGMAS_PX) - 1
    while lo <= hi:
        mid = (lo + hi) // 2
        if median_residual(trial(SOFTEN_SIGMAS_PX[mid])[:, :, :3], inside) <= GRAIN_TOLERANCE * goal:
            best, hi = mid, mid - 1
        else:
            lo = mid + 1
    out = layer.copy()
    out[ys, xs] = trial(SOFTEN_SIGMAS_PX[best])
    return out, SOFTEN_SIGMAS_PX[best]


def _noise_for(rgb: np.ndarray, p: GrainPart, field: np.ndarray, weight: np.ndarray, target: float) -> float:
    """The noise sigma (grey levels) that brings the part's median residual to `target` (bisection; 0 when it has
    that much already)."""
    if median_residual(rgb, p.inside) >= target:
        return 0.0
    ys, xs = _window(p.part, _BLUR_REACH + 1)
    box, f, wt, inside = rgb[ys, xs].astype(np.float32), field[ys, xs], (weight * p.part)[ys, xs], p.inside[ys, xs]

    def have(sigma: float) -> float:
        noisy = np.clip(np.rint(box + (sigma * f * wt)[..., None]), 0, 255).astype(np.uint8)
        return median_residual(noisy, inside)

    lo, hi = 0.0, max(4.0 * target / (0.6745 * _NOISE_RESIDUAL_GAIN), 1.0)
    for _ in range(8):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if have(mid) < target else (lo, mid)
    return 0.5 * (lo + hi)


def match_grain(rgba: np.ndarray, photo: np.ndarray, instance: np.ndarray, seed: int, finish=None,
                ) -> tuple[np.ndarray, dict]:
    """The frame composited with its rendered parts' grain (noise, texture detail and the camera's own processing
    together) matched to what surrounds each part: the median absolute residual (grey minus a 1.5 px Gaussian
    blur) of the part less a 3 px border against the ring 3-15 px round its piece (`grain_parts`), measured on the
    photo as the layer goes over it (cloth, clutter and shadows in). A part with more detail than its surroundings
    is softened (the smallest Gaussian of SOFTEN_SIGMAS_PX that brings it within GRAIN_TOLERANCE), one with less
    gets luminance noise until it matches. `finish(rgb)` is what happens to the whole frame afterwards (colour
    randomisation, vignetting, JPEG): the result is measured after it, and where a part ended more than
    GRAIN_TOLERANCE off, its target is corrected by that factor and the matching redone once. Returns the
    finished frame (or the composite, without `finish`) and the record (per part: sigma softened, noise added,
    final ratio)."""
    from chocaff.scene.composite import alpha_composite

    finish = finish or (lambda x: x)
    parts = grain_parts(instance)
    weight = rgba[:, :, 3].astype(np.float32) / 255.0
    field = np.random.default_rng(int(seed)).normal(0.0, 1.0, instance.shape).astype(np.float32)
    targets = [median_residual(photo, p.around) for p in parts]

    def attempt(goals):
        layer, soften = rgba, []
        for p, goal in zip(parts, goals):
            layer, sigma = _soften(layer, p, goal)
            soften.append(sigma)
        rgb = alpha_composite(layer, photo)
        noise = np.zeros(instance.shape, np.float32)
        sigmas = []
        for p, goal in zip(parts, goals):
            sigma = _noise_for(rgb, p, field, weight, goal)
            sigmas.append(sigma)
            noise += sigma * p.part
        if any(sigmas):
            rgb = np.clip(np.rint(rgb.astype(np.float32) + (field * noise * weight)[..., None]), 0, 255).astype(np.uint8)
        out = finish(rgb)
        ratios = [median_residual(out, p.inside) / max(median_residual(out, p.around), 1e-6) for p in parts]
        return out, soften, sigmas, ratios

    out, soften, sigmas, ratios = attempt(targets)
    if any(abs(math.log(max(r, 1e-6))) > math.log(GRAIN_TOLERANCE) for r in ratios):
        goals = [t / float(np.clip(r, 0.5, 2.0)) for t, r in zip(targets, ratios)]
        out, soften, sigmas, ratios = attempt(goals)
    record = {"grain": [{"soften_sigma_px": s, "noise_sigma": round(n, 4), "ratio": round(r, 4)}
                        for s, n, r in zip(soften, sigmas, ratios)]}
    return out, record


def camera_output(rgb: np.ndarray, params: dict) -> np.ndarray:
    """The whole frame as the camera writes it: vignetting, then JPEG re-encoding (each 0 = off)."""
    rgb = vignette(rgb, float(params.get("vignetting", 0.0)))
    return jpeg_roundtrip(rgb, int(params.get("jpeg_quality", 0)))
