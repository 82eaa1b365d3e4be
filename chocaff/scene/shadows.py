"""Shadows of the object and the arm on the photo's support plane, as a shadow catcher does.

Why: a hand-held cup over a table with no shadow under it floats. The photo's JSON says where the
support surface is (camera height and pitch above a horizontal plane, the image rows where it shows;
`chocaff.scene.backgrounds`). A shadow map: the object's and the arm's triangles rasterised in an
orthographic view along the light's direction (`light_view`, on the CPU: no GL state to share with
the renderers); every pixel that sees the plane carries its plane point into that view and reads it
(`light_view_lookup`). Every
occluder is above the plane, so no depth comparison is needed. Soft: the light is an area (the sun's
share of a whole environment), so the map is read through a Gaussian filter (percentage-closer
filtering) as wide as the penumbra the light's angular size casts from the occluders' height. The
result darkens the photo (`chocaff.scene.composite.shadow_catcher`); no plane is ever painted.

Pure functions; the camera is the OpenGL camera of the renderers (x right, y up, looking along -z).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace

import cv2
import numpy as np

from chocaff.core.colour import LUMA


#: Filters wider than this (light-view pixels) run on a proportionally reduced light view.
MAX_BLUR_PX = 4.0


@dataclass(frozen=True)
class Plane:
    """n . x + offset = 0 in the OpenGL camera frame, n the unit normal pointing up (towards the camera side)."""

    normal: tuple[float, float, float]
    offset: float

    @classmethod
    def support(cls, camera_height_m: float, camera_pitch_deg: float) -> "Plane":
        """The horizontal plane `camera_height_m` below a camera pitched down by `camera_pitch_deg`
        (world up is (0, cos p, sin p) in the OpenGL camera; see chocaff.scene.sampler)."""
        p = math.radians(camera_pitch_deg)
        return cls((0.0, math.cos(p), math.sin(p)), float(camera_height_m))


@functools.lru_cache(maxsize=8)
def pixel_rays(intrinsics, size: tuple[int, int] | None = None) -> np.ndarray:
    """(H, W, 3) unnormalised OpenGL-camera rays through the pixel centres (z = -1); cached, read-only."""
    w, h = size or (intrinsics.width, intrinsics.height)
    u = (np.arange(w) + 0.5 - intrinsics.cx) / intrinsics.fx
    v = -(np.arange(h) + 0.5 - intrinsics.cy) / intrinsics.fy
    uu, vv = np.meshgrid(u, v)
    out = np.stack([uu, vv, -np.ones_like(uu)], axis=-1)
    out.setflags(write=False)
    return out


def support_mask(intrinsics, plane: Plane, rows: tuple[float, float]) -> np.ndarray:
    """(H, W) bool: pixels that see the plane in front of the camera, within the photo's support rows."""
    rays = pixel_rays(intrinsics)
    denom = rays @ np.asarray(plane.normal)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -plane.offset / denom
    seen = (denom < -1e-9) & (t > 0)
    h = intrinsics.height
    r0, r1 = int(math.floor(rows[0] * h)), int(math.ceil(rows[1] * h))
    band = np.zeros(seen.shape, bool)
    band[max(r0, 0):min(r1, h)] = True
    return seen & band


def project_onto_plane(points: np.ndarray, travel: np.ndarray, plane: Plane) -> np.ndarray:
    """Points moved along the light's travel direction until they meet the plane (NaN where they never do)."""
    n = np.asarray(plane.normal)
    nl = float(np.dot(n, travel))
    if nl >= -1e-6:  # light along or up from the plane: no shadow on it
        return np.full_like(points, np.nan)
    t = -(points @ n + plane.offset) / nl
    out = points + t[:, None] * travel[None]
    out[t < 0] = np.nan  # below the plane already: casts nothing on its top side
    return out


def light_view_lookup(mask: np.ndarray, ndc_from_camera: np.ndarray, plane: Plane, intrinsics,
                      region: np.ndarray, blur_px: float = 0.0) -> np.ndarray:
    """(H, W) float32 shadow coverage of the plane from a light's view: `mask` (h, w) is the occluders drawn
    by an orthographic camera looking along the light (row 0 at the top, 1 = occluder), `ndc_from_camera`
    its 4x4 projection times view. Each plane point of a pixel in `region` is carried into that view and
    reads the mask (bilinear; `blur_px` > 0: the mask blurred first, a percentage-closer filter). As the
    view is parallel to the light and every occluder is above the plane, no depth test is needed."""
    h, w = mask.shape
    H, W = intrinsics.height, intrinsics.width
    x0, y0, bw, bh = cv2.boundingRect(region.astype(np.uint8))
    out = np.zeros((H, W), np.float32)
    if bw == 0 or bh == 0:
        return out
    rays = pixel_rays(intrinsics)[y0:y0 + bh, x0:x0 + bw]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -plane.offset / (rays @ np.asarray(plane.normal))
    pts = np.concatenate([rays * t[..., None], np.ones(t.shape + (1,))], axis=-1)
    ndc = pts @ np.asarray(ndc_from_camera).T
    col = (ndc[..., 0] / ndc[..., 3] + 1.0) * 0.5 * w - 0.5
    row = (1.0 - ndc[..., 1] / ndc[..., 3]) * 0.5 * h - 0.5
    sel = region[y0:y0 + bh, x0:x0 + bw]
    col = np.where(sel & np.isfinite(col), col, -10.0).astype(np.float32)
    row = np.where(sel & np.isfinite(row), row, -10.0).astype(np.float32)
    m: np.ndarray = mask.astype(np.float32)
    if blur_px > MAX_BLUR_PX:  # a wide filter on a smaller map: the same penumbra at a fraction of the cost
        f = blur_px / MAX_BLUR_PX
        small = (max(int(round(w / f)), 1), max(int(round(h / f)), 1))
        m = cv2.resize(m, small, interpolation=cv2.INTER_AREA)
        col, row = (col + 0.5) * (small[0] / w) - 0.5, (row + 0.5) * (small[1] / h) - 0.5
        blur_px = MAX_BLUR_PX
    if blur_px > 0:
        m = cv2.GaussianBlur(m, (0, 0), blur_px, borderType=cv2.BORDER_CONSTANT)
    vals = cv2.remap(m, col, row, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
    out[y0:y0 + bh, x0:x0 + bw] = np.clip(vals, 0.0, 1.0) * sel
    return out


def shadow_window(points: np.ndarray, travel: np.ndarray, plane: Plane, intrinsics, region: np.ndarray,
                  pad_m: float = 0.0) -> np.ndarray:
    """`region` cut to the bounding box of the occluder points' shadows on the plane, widened by `pad_m`
    metres on the plane (3 sigma of the penumbra filter) plus 2 pixels, so the per-pixel look-up runs only
    where a shadow can be."""
    p = project_onto_plane(np.asarray(points, np.float64), np.asarray(travel, np.float64), plane)
    p = p[np.isfinite(p).all(axis=1) & (p[:, 2] < -1e-3)]
    out = np.zeros_like(region)
    if not len(p):
        return out
    u = intrinsics.fx * p[:, 0] / -p[:, 2] + intrinsics.cx
    v = -intrinsics.fy * p[:, 1] / -p[:, 2] + intrinsics.cy
    h, w = region.shape
    pad_px = 2.0 + pad_m * max(intrinsics.fx, intrinsics.fy) / max(float((-p[:, 2]).min()), 1e-3)
    x0, x1 = int(np.clip(np.floor(u.min()) - pad_px, 0, w)), int(np.clip(np.ceil(u.max()) + pad_px, 0, w))
    y0, y1 = int(np.clip(np.floor(v.min()) - pad_px, 0, h)), int(np.clip(np.ceil(v.max()) + pad_px, 0, h))
    out[y0:y1, x0:x1] = region[y0:y1, x0:x1]
    return out


def sun_shadow_strength(ibl, plane: Plane) -> tuple[float, np.ndarray | None]:
    """How dark the umbra of the strongest shadow-casting light is on the plane, and its travel direction:
    the share of the plane's irradiance (luminance) that light gives, E_light / (E_light + E_rest), with
    E_rest the environment's SH irradiance at the plane's normal plus the other lights (`renderers.ibl.Ibl`)."""
    strength, _, travel = light_shares(ibl, plane)
    return strength, travel


def light_shares(ibl, plane: Plane) -> tuple[float, float, np.ndarray | None]:
    """The plane's irradiance (luminance) split by where it comes from: the strongest shadow-casting light's share
    and travel direction (None: no such light), and the environment's own share (its SH, the sun taken out);
    the other lights give the rest."""
    from renderers.ibl import irradiance

    n = np.asarray(plane.normal)
    gain = np.asarray(ibl.gain)
    env = max(float((irradiance(ibl.sh, np.asarray(ibl.camera_from_env).T @ n) * gain) @ LUMA), 0.0)
    others, best, best_e = 0.0, None, 0.0
    for light in ibl.lights:
        e = float(np.asarray(light.colour) @ LUMA) * max(float(-np.dot(n, light.direction)), 0.0)
        if light.shadows and e > best_e:
            if best is not None:
                others += best_e
            best, best_e = light, e
        else:
            others += e
    total = env + others + best_e
    if total <= 0:
        return 0.0, 0.0, None
    if best is None or best_e <= 0:
        return 0.0, env / total, None
    return best_e / total, env / total, np.asarray(best.direction, np.float64)


#: Angular half-size (radians) of the shadow-casting light: a sun carrying all the plane's light is sharp
#: (about 3 degrees), the dominant lobe of a diffuse environment wide. Linear in the sun's share between.
PENUMBRA_HALF_ANGLE = (0.05, 0.25)


def sun_half_angle(strength: float) -> float:
    """The angular half-size (radians) of a frame's sun from its share of the plane's light (pure): every
    backend draws the sun this size (the raster path's plane-shadow blur, Cycles' sun lamp)."""
    sharp, wide = PENUMBRA_HALF_ANGLE
    return sharp + (wide - sharp) * (1.0 - float(np.clip(strength, 0.0, 1.0)))


@dataclass(frozen=True)
class LightView:
    """The occluders seen from a light: `mask` (h, w) uint8 (1 = occluder, row 0 at the top) of an
    orthographic view along the light, `ndc_from_camera` its 4x4 projection times view (camera frame), and
    `texel_m` the size of one of its pixels in metres (across the light)."""

    mask: np.ndarray
    ndc_from_camera: np.ndarray
    texel_m: float


LIGHT_VIEW_SIZE = (512, 512)
SUBPIXEL_BITS = 4


def light_view(triangles: np.ndarray, travel: np.ndarray, size: tuple[int, int] = LIGHT_VIEW_SIZE,
               margin: float = 1.1) -> LightView:
    """Rasterise occluder triangles (T, 3, 3), camera frame, in an orthographic view looking along `travel`:
    a shadow map's coverage (every occluder is above the plane, so coverage is all a plane look-up needs).
    Triangles are filled one by one (OpenCV's polygon filler is even-odd across the polygons of one call, so
    one call per triangle gives their union), with sub-pixel precision; open meshes (a forearm cut at the
    elbow) need no special case."""
    w, h = size
    to_px, ndc_from_camera, texel_m = _light_frame(np.asarray(triangles, np.float64).reshape(-1, 3), travel, size,
                                                   margin)
    pts = to_px(np.asarray(triangles, np.float64).reshape(-1, 3)).reshape(-1, 3, 2)
    mask = np.zeros((h, w), np.uint8)
    for p in pts:
        cv2.fillConvexPoly(mask, p, 1, lineType=cv2.LINE_8, shift=SUBPIXEL_BITS)
    return LightView(mask, ndc_from_camera, texel_m)


def _light_frame(points: np.ndarray, travel: np.ndarray, size: tuple[int, int], margin: float):
    """The orthographic view along `travel` framing `points` (camera frame): (camera points -> fixed-point pixel
    positions, its 4x4 NDC-from-camera matrix, texel size in metres)."""
    w, h = size
    z = -np.asarray(travel, np.float64)
    z /= np.linalg.norm(z)
    up = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.95 else np.array([1.0, 0.0, 0.0])
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    rot = np.stack([x, y, z], axis=0)  # light from camera (rows: the light's axes)
    local = points @ rot.T
    lo, hi = local.min(axis=0), local.max(axis=0)
    centre = (lo + hi) / 2.0
    half = float(max((hi - lo)[:2].max() / 2.0 * margin, 1e-3))
    # light-view NDC: x, y in [-1, 1] over the occluders' box (square texels), z unused
    ndc_from_camera = np.eye(4)
    ndc_from_camera[:2, :3] = rot[:2] / half
    ndc_from_camera[:2, 3] = -centre[:2] / half

    def to_px(p: np.ndarray) -> np.ndarray:
        q = p @ rot.T
        col = ((q[:, 0] - centre[0]) / half + 1.0) * 0.5 * w - 0.5
        row = (1.0 - (q[:, 1] - centre[1]) / half) * 0.5 * h - 0.5
        return np.round(np.stack([col, row], axis=-1) * (1 << SUBPIXEL_BITS)).astype(np.int32)

    return to_px, ndc_from_camera, 2.0 * half / w


def hull_view(point_sets, travel: np.ndarray, size: tuple[int, int] = (128, 128), margin: float = 1.1) -> LightView:
    """Like `light_view`, for soft shadows: each occluder is its convex silhouette along `travel` (the convex hull
    of its projected points), one polygon per occluder instead of one per triangle."""
    sets = [np.asarray(p, np.float64).reshape(-1, 3) for p in point_sets if len(p)]
    w, h = size
    to_px, ndc_from_camera, texel_m = _light_frame(np.concatenate(sets), travel, size, margin)
    mask = np.zeros((h, w), np.uint8)
    for p in sets:
        cv2.fillConvexPoly(mask, cv2.convexHull(to_px(p)), 1, lineType=cv2.LINE_8, shift=SUBPIXEL_BITS)
    return LightView(mask, ndc_from_camera, texel_m)


# --------------------------------------------------------------------------- occlusion of the environment

#: Directions the environment's light is sampled from for the occlusion under standing objects (contact shadow).
OCCLUSION_DIRECTIONS = 24
#: Lowest elevation (degrees above the plane) of those directions: light at grazing angles carries little.
OCCLUSION_MIN_ELEVATION_DEG = 8.0


def hemisphere_directions(normal, n: int = OCCLUSION_DIRECTIONS) -> np.ndarray:
    """(n, 3) unit directions over the hemisphere about `normal`, cosine-distributed (a Fibonacci spiral on the
    unit disc lifted onto the hemisphere), deterministic (pure)."""
    nz = np.asarray(normal, np.float64)
    nz = nz / np.linalg.norm(nz)
    a = np.array([1.0, 0.0, 0.0]) if abs(nz[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    ex = np.cross(nz, a)
    ex /= np.linalg.norm(ex)
    ey = np.cross(nz, ex)
    i = np.arange(n) + 0.5
    lo = math.sin(math.radians(OCCLUSION_MIN_ELEVATION_DEG))
    r = np.sqrt(i / n) * math.sqrt(1.0 - lo * lo)  # disc radius: cosine-weighted, cut at the lowest elevation
    phi = i * math.pi * (3.0 - math.sqrt(5.0))
    up = np.sqrt(1.0 - r * r)
    return (r * np.cos(phi))[:, None] * ex + (r * np.sin(phi))[:, None] * ey + up[:, None] * nz


def environment_weights(ibl, directions: np.ndarray) -> np.ndarray:
    """Radiance (luminance) of the frame's environment, less its sun (`renderers.ibl.Ibl.sh`), towards each
    direction (camera frame), clipped at 0: the weight of each sample of the cosine-distributed directions."""
    from renderers.ibl import sh_basis

    d_env = np.asarray(directions, np.float64) @ np.asarray(ibl.camera_from_env, np.float64)  # rows: R^T d
    rad = sh_basis(d_env) @ np.asarray(ibl.sh, np.float64) * np.asarray(ibl.gain)
    return np.clip(rad @ LUMA, 0.0, None)


def plane_occlusion(point_sets, plane: Plane, intrinsics, region: np.ndarray, ibl,
                    n: int = OCCLUSION_DIRECTIONS) -> np.ndarray:
    """(H, W) float32: the share of the environment's light (its sun aside) that the occluders hide from each plane
    pixel in `region` -- the soft contact shadow round a standing object, the ambient occlusion a path tracer finds.
    Every direction of a cosine-distributed set, weighted by the environment's radiance there, casts the
    occluders' convex silhouettes (`hull_view`) filtered as wide as the spacing of the directions."""
    sets = [np.asarray(p, np.float64).reshape(-1, 3) for p in point_sets if len(p)]
    if not sets or not region.any():
        return np.zeros(region.shape, np.float32)
    # smooth by nature: computed at 1/OCCLUSION_SCALE resolution, then resized (bilinear) to the frame's
    f = OCCLUSION_SCALE
    small_k = replace(intrinsics, fx=intrinsics.fx / f, fy=intrinsics.fy / f, cx=intrinsics.cx / f,
                      cy=intrinsics.cy / f, width=intrinsics.width // f, height=intrinsics.height // f)
    small = cv2.resize(region.astype(np.float32), (small_k.width, small_k.height), interpolation=cv2.INTER_AREA) > 0.5
    occ = _occlusion(sets, plane, small_k, small, ibl, n)
    out = cv2.resize(occ, (region.shape[1], region.shape[0]), interpolation=cv2.INTER_LINEAR)
    return np.where(region, np.clip(out, 0.0, 1.0), 0.0).astype(np.float32)


#: The occlusion is smooth: it is computed at this fraction of the frame's resolution.
OCCLUSION_SCALE = 2


def _occlusion(sets, plane: Plane, intrinsics, region: np.ndarray, ibl, n: int) -> np.ndarray:
    out = np.zeros(region.shape, np.float32)
    if not region.any():
        return out
    dirs = hemisphere_directions(plane.normal, n)
    weights = environment_weights(ibl, dirs)
    total = float(weights.sum())
    if total <= 0:
        return out
    pts = np.concatenate(sets)
    normal = np.asarray(plane.normal)
    height = float(np.clip(pts @ normal + plane.offset, 0.0, None).mean())
    spread = math.sqrt(2.0 * math.pi / n) / 2.0  # half the angular spacing of the directions
    for d, wt in zip(dirs, weights):
        if wt <= total * 1e-3:
            continue
        window = shadow_window(pts, -d, plane, intrinsics, region, pad_m=3.0 * height * math.tan(spread))
        if not window.any():
            continue
        view = hull_view(sets, -d)
        blur_px = max(1.0, height * math.tan(spread) / view.texel_m)
        out += (wt / total) * light_view_lookup(view.mask, view.ndc_from_camera, plane, intrinsics, window,
                                                blur_px=blur_px)
    return np.clip(out, 0.0, 1.0)
