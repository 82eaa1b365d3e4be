"""Tables on a virtual support plane: wood, laminate, stone, glass, cloth and place mats, lit by the frame's light.

Why: a room view shows no table, so every frame lays one on its support plane (`chocaff.render.describe`).
Saturated checkerboards filling half the frame read as rendered at a glance; real tables are wood, laminate,
stone, glass or plain or subtly patterned cloth, at the colours and saturation of real rooms, with the sheen
of their finish. Here:
- `draw_table` draws one frame's table: its material (`TABLE_KINDS`, colours from `PALETTES`), texture scale,
  turn, where it ends (far edge, sides, and the near edge with the top's thickness when the table starts in
  view), roughness of its finish, an optional place mat; with `pattern_share` > 0 that share of frames gets
  a strong-pattern cloth instead (`chocaff.scene.tablecloth.draw_tablecloth`: checks, stripes, dots);
- `table_texture` builds the material's albedo (procedural, seeded, tiling; the colour-free layers cached);
- `paint_table` paints it into the photo through the plane's perspective (exact: the table lies below
  everything else in the frame), lit in linear light by the frame's environment (`renderers.ibl.Ibl`: the SH
  irradiance and the sun and extra lights on the plane's normal) with a specular sheen -- the environment's
  radiance in the mirror direction, blurred by the finish's roughness, Schlick's Fresnel, and the sun's
  highlight -- and returns the table's coverage (where shadows may fall on it).
The painted photo is what both RGB backends composite over (raster and Cycles alike), so the table, its
shadows (`chocaff.render.raster`, Cycles' catcher) and the look reach both.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

from chocaff.core.camera import Intrinsics
from chocaff.core.colour import LUMA, linear_to_srgb, srgb_to_linear

if TYPE_CHECKING:
    from chocaff.scene.tablecloth import TableclothDraw

#: Table materials and their shares of frames (strong patterns only through `pattern_share`).
TABLE_KINDS = ("wood", "laminate", "stone", "glass", "cloth", "patterned_cloth")
KIND_WEIGHTS = (0.34, 0.2, 0.14, 0.06, 0.16, 0.1)
#: sRGB albedo pairs (base, second: grain, veins, weave) of real tables; low saturation.
PALETTES = {
    "wood": (((0.56, 0.40, 0.26), (0.42, 0.28, 0.17)), ((0.36, 0.24, 0.16), (0.25, 0.16, 0.10)),
             ((0.74, 0.60, 0.43), (0.62, 0.47, 0.31)), ((0.62, 0.45, 0.30), (0.50, 0.33, 0.20)),
             ((0.47, 0.43, 0.39), (0.36, 0.32, 0.29)), ((0.80, 0.70, 0.55), (0.70, 0.58, 0.43))),
    "laminate": (((0.86, 0.85, 0.82), (0.80, 0.79, 0.76)), ((0.62, 0.62, 0.60), (0.56, 0.56, 0.54)),
                 ((0.20, 0.20, 0.21), (0.16, 0.16, 0.17)), ((0.78, 0.72, 0.62), (0.70, 0.63, 0.52)),
                 ((0.66, 0.58, 0.47), (0.58, 0.50, 0.39))),
    "stone": (((0.88, 0.87, 0.84), (0.60, 0.60, 0.60)), ((0.30, 0.30, 0.31), (0.55, 0.54, 0.52)),
              ((0.78, 0.73, 0.65), (0.55, 0.50, 0.44)), ((0.55, 0.55, 0.54), (0.38, 0.38, 0.38))),
    "glass": (((0.30, 0.36, 0.34), (0.30, 0.36, 0.34)), ((0.40, 0.40, 0.40), (0.40, 0.40, 0.40))),
    "cloth": (((0.92, 0.91, 0.87), (0.86, 0.85, 0.81)), ((0.86, 0.82, 0.72), (0.80, 0.76, 0.66)),
              ((0.68, 0.68, 0.68), (0.62, 0.62, 0.62)), ((0.52, 0.58, 0.64), (0.46, 0.52, 0.58)),
              ((0.60, 0.66, 0.55), (0.54, 0.60, 0.49)), ((0.70, 0.48, 0.44), (0.62, 0.41, 0.38))),
    "patterned_cloth": (((0.92, 0.91, 0.87), (0.70, 0.74, 0.82)), ((0.90, 0.88, 0.82), (0.74, 0.58, 0.52)),
                        ((0.86, 0.84, 0.78), (0.62, 0.68, 0.58)), ((0.80, 0.80, 0.80), (0.62, 0.62, 0.64))),
}
#: Roughness of each material's finish (uniform in the range): varnish, melamine, polished stone, glass, fabric.
ROUGHNESS = {"wood": (0.25, 0.55), "laminate": (0.3, 0.5), "stone": (0.1, 0.35), "glass": (0.02, 0.06),
             "cloth": (0.85, 1.0), "patterned_cloth": (0.85, 1.0), "pattern": (0.8, 1.0)}
#: Metres per texture repeat of each material.
TILE_M = {"wood": (0.6, 1.2), "laminate": (0.5, 1.0), "stone": (0.4, 0.9), "glass": (0.5, 1.0), "cloth": (0.3, 0.6),
          "patterned_cloth": (0.12, 0.3)}
MAT_PROBABILITY = 0.25  # a place mat under where things stand
TEXTURE_SIZE = 256
VARIANTS = 4  # distinct noise fields per material (the seed mod this): a few cached layers, colours per frame
GLASS_TRANSMISSION = (0.55, 0.8)


@dataclass(frozen=True)
class TableDraw:
    """One frame's table on the support plane (plane metres: right of and ahead of the camera's foot)."""

    kind: str  # one of TABLE_KINDS, or "pattern" (a strong-pattern cloth, `cloth` holds its draw)
    colours: tuple[tuple[float, float, float], ...]  # sRGB albedo: base, second
    tile_m: float
    angle_deg: float
    offset_m: tuple[float, float]
    near_m: float  # the table's near edge ahead of the camera's foot (below the image: no edge in view)
    far_m: float
    centre_right_m: float
    half_width_m: float
    thickness_m: float
    roughness: float
    transmission: float  # glass: share of the light under the top that comes through
    mat: tuple[float, float, float, float, float] | None  # place mat: right, forward, half width, half depth, turn
    mat_colour: tuple[float, float, float] | None
    seed: int
    cloth: "TableclothDraw | None" = None  # the strong-pattern cloth of a "pattern" table

    def to_json(self) -> dict:
        d = asdict(self)
        d["colours"] = [list(c) for c in self.colours]
        d["offset_m"] = list(self.offset_m)
        d["mat"] = None if self.mat is None else list(self.mat)
        d["mat_colour"] = None if self.mat_colour is None else list(self.mat_colour)
        d["cloth"] = None if self.cloth is None else self.cloth.to_json()
        return d


def draw_table(rng: np.random.Generator, pattern_share: float = 0.0) -> TableDraw:
    """One frame's table; the draw order is fixed (every draw made whatever the kind), so it depends only on the
    generator state, and `pattern_share` changes only the frames it turns into strong-pattern cloths."""
    from chocaff.scene.tablecloth import draw_tablecloth

    u = rng.uniform(size=16)
    kind = TABLE_KINDS[int(np.searchsorted(np.cumsum(KIND_WEIGHTS) / sum(KIND_WEIGHTS), u[0], side="right"))]
    palette = PALETTES[kind]
    shade = 0.9 + 0.2 * u[2]  # the same finish a little lighter or darker
    colours = tuple(_rgb(np.clip(np.asarray(col) * shade, 0.0, 1.0))
                    for col in palette[int(u[1] * len(palette)) % len(palette)])
    lo, hi = TILE_M[kind]
    r0, r1 = ROUGHNESS[kind]
    mat = None
    mat_colour = None
    if u[3] < MAT_PROBABILITY and kind not in ("cloth", "patterned_cloth"):
        mat = (float(-0.25 + 0.5 * u[4]), float(0.45 + 0.5 * u[5]), float(0.17 + 0.06 * u[6]), float(0.12 + 0.05 * u[7]),
               float(-20 + 40 * u[8]))
        mat_colour = PALETTES["cloth"][int(u[9] * 6) % 6][0]
    near = float(-0.3 + 1.0 * u[10])  # <= about 0.3 m: the near edge is below the image (the table reaches under us)
    seed = int(rng.integers(0, 2**31 - 1))
    cloth = draw_tablecloth(rng)  # drawn every frame: the pattern share moves no other draw
    strong = bool(rng.uniform() < pattern_share)
    table = TableDraw(
        kind="pattern" if strong else kind, colours=cloth.colours if strong else colours,
        tile_m=cloth.tile_m if strong else float(lo + (hi - lo) * u[11]), angle_deg=float(-25 + 50 * u[12]),
        offset_m=(float(u[13]), float(u[14])), near_m=near, far_m=float(max(near + 0.8, cloth.far_m)),
        centre_right_m=float(-0.15 + 0.3 * u[15]), half_width_m=cloth.half_width_m,
        thickness_m=0.02 + 0.03 * float(rng.uniform()), roughness=float(r0 + (r1 - r0) * rng.uniform()),
        transmission=float(rng.uniform(*GLASS_TRANSMISSION)), mat=mat, mat_colour=mat_colour, seed=seed,
        cloth=cloth if strong else None)
    return table


def _rgb(c) -> tuple[float, float, float]:
    return float(c[0]), float(c[1]), float(c[2])


# --------------------------------------------------------------------------- textures


def _noise(rng: np.random.Generator, size: int, sigma) -> np.ndarray:
    from scipy.ndimage import gaussian_filter  # mode="wrap": tiles without seams

    n = gaussian_filter(rng.normal(0.0, 1.0, (size, size)), sigma=sigma, mode="wrap")
    return n / max(float(n.std()), 1e-9)


@functools.lru_cache(maxsize=64)
def _layers(kind: str, variant: int, size: int) -> tuple[np.ndarray, np.ndarray]:
    """(mix, shade), (size, size) each: how much of the second colour each texel takes (0..1) and a brightness
    factor (mean 1) -- the colour-free part of a material, cached (read-only) per (kind, variant)."""
    rng = np.random.default_rng([zlib_crc(kind), variant])
    yy, xx = np.mgrid[0:size, 0:size] / size
    fine = _noise(rng, size, 0.7)
    if kind == "wood":  # boards along x; grain streaks, growth rings bent by low-frequency noise, seams
        boards = int(rng.integers(3, 7))
        board = np.floor(yy * boards)
        warp = _noise(rng, size, (size / 24, size / 6))
        rings = 0.5 + 0.5 * np.sin(2 * np.pi * (yy * boards * 3.0 + 0.35 * warp + board * 0.37))
        streak = _noise(rng, size, (0.6, size / 10))
        mix = np.clip(0.55 * rings ** 3 + 0.18 * streak + 0.5, 0, 1) * 0.8
        tone = (np.asarray([rng.uniform(0.9, 1.1) for _ in range(boards)]))[board.astype(int) % boards]
        seam = np.abs(((yy * boards) % 1.0) - 0.5) > 0.5 - 1.5 / size * boards
        shade = tone * (1.0 + 0.03 * fine) * np.where(seam, 0.7, 1.0)
    elif kind == "laminate":  # a faint print and a fine speckle
        mix = np.clip(0.5 + 0.25 * _noise(rng, size, (1.0, size / 8)), 0, 1) * 0.5
        shade = 1.0 + 0.015 * fine + 0.02 * _noise(rng, size, size / 10)
    elif kind == "stone":  # veins (marble) over a granular body
        turb = _noise(rng, size, size / 16) + 0.5 * _noise(rng, size, size / 40)
        veins = np.exp(-np.abs(np.sin(2 * np.pi * (xx * 1.5 + yy * 0.7) + 1.6 * turb)) / 0.05)
        grain = _noise(rng, size, 1.0)
        mix = np.clip(0.55 * veins * (0.6 + 0.4 * np.tanh(_noise(rng, size, size / 20))) + 0.08 * grain + 0.08, 0, 1)
        shade = 1.0 + 0.04 * grain + 0.03 * _noise(rng, size, size / 12)
    elif kind == "glass":
        mix = np.zeros((size, size))
        shade = 1.0 + 0.01 * fine
    elif kind == "cloth":  # a fine weave and the soft shading of folds
        weave = 0.5 + 0.25 * (np.sin(2 * np.pi * xx * size / 3) + np.sin(2 * np.pi * yy * size / 3))
        mix = np.clip(weave * 0.3 + 0.1 * fine, 0, 1)
        shade = 1.0 + 0.05 * _noise(rng, size, size / 14) + 0.02 * fine
    else:  # patterned_cloth: a woven check or stripe of low contrast
        n = int(rng.integers(4, 9))
        stripes = ((xx * n) % 1.0 < 0.3).astype(float)
        mix = np.clip(stripes + ((yy * n) % 1.0 < 0.3) * (rng.uniform() < 0.6), 0, 1) * 0.45
        mix = cv2.GaussianBlur(mix.astype(np.float32), (0, 0), 1.0).astype(np.float64)
        shade = 1.0 + 0.04 * _noise(rng, size, size / 14) + 0.02 * fine
    mix = np.ascontiguousarray(mix, np.float32)
    shade = np.ascontiguousarray(shade, np.float32)
    mix.setflags(write=False)
    shade.setflags(write=False)
    return mix, shade


def zlib_crc(text: str) -> int:
    import zlib

    return zlib.crc32(text.encode())


def table_texture(draw: TableDraw, size: int = TEXTURE_SIZE) -> np.ndarray:
    """(size, size, 3) float32 linear albedo of the table's material (tiling)."""
    if draw.kind == "pattern":
        from chocaff.scene.tablecloth import cloth_texture

        cloth = draw.cloth
        assert cloth is not None, "a pattern table carries its cloth draw"
        return srgb_to_linear(cloth_texture(cloth.pattern, cloth.seed, cloth.colours, size // 2) / 255.0)
    mix, shade = _layers(draw.kind, draw.seed % VARIANTS, size)
    c0, c1 = (srgb_to_linear(np.asarray(c, np.float32)) for c in draw.colours[:2])
    return (c0 + (c1 - c0) * mix[..., None]) * shade[..., None]


# --------------------------------------------------------------------------- painting


def _lookup(tex: np.ndarray, x: np.ndarray, y: np.ndarray, px_m: np.ndarray, tile_m: float, angle_deg: float,
            offset: tuple[float, float]) -> np.ndarray:
    """The tiling texture at plane points (metres), blended towards its blurred copy where texels are smaller than
    pixels (a cheap mip level: far parts of the table do not alias)."""
    size = tex.shape[0]
    pad = 16
    soft = cv2.GaussianBlur(np.pad(tex, ((pad, pad), (pad, pad), (0, 0)), mode="wrap"), (0, 0), 3.0)[pad:-pad, pad:-pad]
    a = math.radians(angle_deg)
    tu = (math.cos(a) * x - math.sin(a) * y) / tile_m + offset[0]
    tv = (math.sin(a) * x + math.cos(a) * y) / tile_m + offset[1]
    mx, my = ((tu % 1.0) * size).astype(np.float32), ((tv % 1.0) * size).astype(np.float32)
    sharp = cv2.remap(tex, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    blur = cv2.remap(np.ascontiguousarray(soft), mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    w = np.clip((px_m * (size / tile_m) - 1.0) / 3.0, 0.0, 1.0)[..., None]
    return sharp + (blur - sharp) * w


@dataclass(frozen=True)
class TableLight:
    """What the table's shading needs of the frame's light (linear, the renderer's units): irradiance on the
    top and on the front face, the environment map for the sheen (equirectangular, its camera_from_env and gain),
    the lights (direction of travel, colour)."""

    top: np.ndarray
    front: np.ndarray
    env: np.ndarray | None
    camera_from_env: np.ndarray
    gain: np.ndarray
    lights: tuple

    @classmethod
    def of(cls, lighting, ibl, env: np.ndarray | None, plane_normal, front_normal) -> "TableLight":
        """From the frame's `chocaff.scene.environment.FrameLighting`, the renderer's `Ibl` of it (SH less the sun,
        the lights) and the map a path tracer samples (the sheen; its sun is in it, so only the extra lights add
        highlights of their own)."""
        from renderers.ibl import irradiance

        rot = np.asarray(ibl.camera_from_env, np.float64)
        gain = np.asarray(ibl.gain, np.float64)

        def e(n):
            n = np.asarray(n, np.float64)
            out = irradiance(np.asarray(ibl.sh), rot.T @ n) * gain
            for l in ibl.lights:
                out = out + np.asarray(l.colour) * max(float(-np.dot(n, l.direction)), 0.0)
            return np.clip(out, 0.0, None)

        lights = tuple((np.asarray(l.direction, np.float64), np.asarray(l.colour, np.float64))
                       for l in lighting.lights if l.kind != "sun")
        return cls(e(plane_normal), e(front_normal), env, rot, gain, lights)

    @classmethod
    def flat(cls, photo: np.ndarray) -> "TableLight":
        """No environment (`--light flat`): the photo's mean brightness as the light on the top, no sheen."""
        mean = srgb_to_linear(cv2.resize(photo, (32, 24), interpolation=cv2.INTER_AREA) / 255.0).reshape(-1, 3)
        e = np.full(3, float(mean.mean(axis=0) @ LUMA) * math.pi * 1.6)
        return cls(e, 0.6 * e, None, np.eye(3), np.ones(3), ())


def _equirect(env: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Look-up of an equirectangular map (chocaff.scene.environment's frame: u = atan2(x, -z), v = acos(y))."""
    h, w = env.shape[:2]
    u = (np.arctan2(d[..., 0], -d[..., 2]) / (2 * math.pi) + 0.5) * w - 0.5
    v = np.arccos(np.clip(d[..., 1], -1.0, 1.0)) / math.pi * h - 0.5
    return cv2.remap(env, u.astype(np.float32) % w, v.astype(np.float32), cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)


def _blurred_env(env: np.ndarray, roughness: float) -> np.ndarray:
    """The map blurred as wide as a finish of this roughness spreads its reflection (small map: cheap)."""
    small = cv2.resize(np.asarray(env, np.float32), (128, 64), interpolation=cv2.INTER_AREA)
    sigma = 0.5 + 20.0 * roughness * roughness
    return cv2.GaussianBlur(small, (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)


def paint_table(photo: np.ndarray, draw: TableDraw, k: Intrinsics, camera_height_m: float, pitch_deg: float,
                light: TableLight) -> tuple[np.ndarray, np.ndarray]:
    """(the photo with the table painted in, (H, W) float32 coverage of its top in 0..1).

    The top: albedo x (irradiance / pi) + sheen (Schlick Fresnel x the blurred environment in the mirror
    direction, the sun's highlight); glass lets `transmission` of the photo behind it through. Where the table
    starts in view, its front face (the top's thickness) is painted under the near edge and the floor under the
    table is shaded. Anti-aliased edges (a one-pixel ramp of the signed distance in pixels)."""
    from chocaff.scene.plane import plane_map
    from chocaff.scene.shadows import Plane

    x, y, dist, hits = plane_map(k, float(camera_height_m), float(pitch_deg))
    px_m = dist / k.fy
    xr = x - draw.centre_right_m
    side = (draw.half_width_m - np.abs(xr)) / np.maximum(px_m, 1e-6)
    edge = np.minimum(np.minimum(side, (draw.far_m - y) / np.maximum(px_m, 1e-6)),
                      (y - draw.near_m) / np.maximum(px_m, 1e-6))
    cover = np.where(hits, np.clip(edge + 0.5, 0.0, 1.0), 0.0).astype(np.float32)
    front_cover, under_table = _front_face(k, camera_height_m, pitch_deg, draw)
    rows, cols = np.nonzero((cover + front_cover).any(axis=1))[0], np.nonzero((cover + front_cover).any(axis=0))[0]
    if len(rows) == 0:
        return photo, cover
    win = (slice(int(rows[0]), int(rows[-1]) + 1), slice(int(cols[0]), int(cols[-1]) + 1))
    tex = table_texture(draw)
    xs, ys, pm, cv = xr[win], y[win], px_m[win], cover[win]
    albedo = _lookup(tex, xs, ys, pm, draw.tile_m, draw.angle_deg, draw.offset_m)
    if draw.mat is not None:
        albedo = _place_mat(albedo, draw, xs, ys, pm)
    base = srgb_to_linear(photo[win] / 255.0)
    # the view: rays from the camera to the plane points (OpenGL camera frame), for Fresnel and the mirror direction
    rays = _camera_rays(k)[win]
    v = rays / np.linalg.norm(rays, axis=-1, keepdims=True)
    n_cam = np.asarray(Plane.support(camera_height_m, pitch_deg).normal, np.float32)  # the top's normal
    cos_v = np.clip(-(v @ n_cam), 0.0, 1.0)
    fresnel = 0.04 + 0.96 * (1.0 - cos_v) ** 5
    smooth = 1.0 - draw.roughness
    fresnel = fresnel * smooth * smooth
    spec = np.zeros(albedo.shape, np.float32)
    if light.env is not None:
        r = v - 2.0 * (v @ n_cam)[..., None] * n_cam
        env = _blurred_env(light.env, draw.roughness)
        spec += _equirect(env, r @ light.camera_from_env) * light.gain * fresnel[..., None]
    for d, col in light.lights:  # the lights' highlights (Blinn-Phong lobe of the finish's roughness)
        h = -(v + d)
        h /= np.maximum(np.linalg.norm(h, axis=-1, keepdims=True), 1e-9)
        p = max(2.0 / max(draw.roughness ** 4, 1e-4) - 2.0, 1.0)
        lobe = (p + 8.0) / (8.0 * math.pi) * np.clip(h @ n_cam, 0.0, 1.0) ** p * max(float(-(d @ n_cam)), 0.0)
        spec += (lobe * fresnel)[..., None] * col
    lit = albedo * (light.top / math.pi)
    if draw.kind == "glass":
        lit = base * draw.transmission + albedo * 0.15 * (light.top / math.pi)
    top = lit + spec
    part = base + (top - base) * cv[..., None]
    # the front face (the top's thickness, facing the camera) and the shade under the table
    fc = front_cover[win][..., None]
    edge_albedo = table_texture_mean(draw)
    part = part + (edge_albedo * light.front / math.pi * 0.8 - part) * fc
    under = under_table[win][..., None] * (1.0 - cv[..., None]) * (1.0 - fc)
    part = part * (1.0 - 0.45 * under)
    painted = np.rint(linear_to_srgb(part) * 255.0).astype(np.uint8)
    result = photo.copy()
    touched = (cv > 0) | (fc[..., 0] > 0) | (under[..., 0] > 0)
    result[win][touched] = painted[touched]
    return result, cover


@functools.lru_cache(maxsize=8)
def _camera_rays(k: Intrinsics) -> np.ndarray:
    from chocaff.scene.shadows import pixel_rays

    return pixel_rays(k).astype(np.float32)


def table_texture_mean(draw: TableDraw) -> np.ndarray:
    """The material's mean albedo (its edge, seen from a few pixels away)."""
    return table_texture(draw, 64).reshape(-1, 3).mean(axis=0)


def _front_hits(k: Intrinsics, camera_height_m: float, pitch_deg: float, draw: TableDraw):
    """Per pixel: where its ray meets the vertical plane of the table's near edge (height below the top, metres
    right of the table's centre) and whether it does in front of the camera."""
    from chocaff.scene.plane import plane_frame, world_rays

    n, right, fwd = plane_frame(pitch_deg)
    rays = world_rays(k)
    foot = -camera_height_m * n
    origin_fwd = float(foot @ fwd) + draw.near_m
    denom = rays @ fwd
    t = np.where(denom > 1e-6, origin_fwd / np.where(denom > 1e-6, denom, 1.0), -1.0)
    pts = rays * t[..., None]
    depth = -(pts @ n + camera_height_m)  # metres below the table top
    across = pts @ right - draw.centre_right_m
    return t, depth, across


def _front_face(k: Intrinsics, camera_height_m: float, pitch_deg: float, draw: TableDraw
                ) -> tuple[np.ndarray, np.ndarray]:
    """(H, W) float32 each: coverage of the table top's front face (its thickness under the near edge), and the
    rays passing under the near edge (the floor beneath the table, in its shade; softened). Zeros when the near
    edge is below the image."""
    zero = np.zeros((k.height, k.width), np.float32)
    if draw.near_m <= 0.05:
        return zero, zero
    t, depth, across = _front_hits(k, camera_height_m, pitch_deg, draw)
    px_m = np.maximum(t / k.fy, 1e-6)
    inside = np.minimum(np.minimum(depth, draw.thickness_m - depth), draw.half_width_m - np.abs(across)) / px_m
    face = np.where(t > 0, np.clip(inside + 0.5, 0.0, 1.0), 0.0).astype(np.float32)
    under = ((t > 0) & (depth > draw.thickness_m) & (np.abs(across) < draw.half_width_m)).astype(np.float32)
    return face, cv2.GaussianBlur(under, (0, 0), 2.0)


def _place_mat(albedo: np.ndarray, draw: TableDraw, x: np.ndarray, y: np.ndarray, px_m: np.ndarray) -> np.ndarray:
    """A woven place mat (a rounded rectangle) over the table's albedo."""
    assert draw.mat is not None and draw.mat_colour is not None
    mr, mf, hw, hd, turn = draw.mat
    a = math.radians(turn)
    lx = math.cos(a) * (x - mr) + math.sin(a) * (y - mf)
    ly = -math.sin(a) * (x - mr) + math.cos(a) * (y - mf)
    inside = np.minimum(hw - np.abs(lx), hd - np.abs(ly)) / np.maximum(px_m, 1e-6)
    cover = np.clip(inside + 0.5, 0.0, 1.0)[..., None]
    mix, shade = _layers("cloth", draw.seed % VARIANTS + 1, 256)
    c = srgb_to_linear(np.asarray(draw.mat_colour, np.float32))
    tex = (c * (1.0 - 0.25 * mix[..., None])) * shade[..., None]
    mat = _lookup(tex, lx, ly, px_m, 0.25, 0.0, (0.0, 0.0))
    return albedo + (mat - albedo) * cover


def table_rows(draw: TableDraw, k: Intrinsics, camera_height_m: float, pitch_deg: float) -> tuple[float, float]:
    """Image rows (fractions of the height) between which table-top objects stand on the table: below its far
    edge and above its near edge (straight ahead), with a margin."""
    from chocaff.scene.plane import plane_frame

    n, _, fwd = plane_frame(pitch_deg)
    foot = -camera_height_m * n

    def row(ahead: float) -> float:
        p = foot + ahead * fwd
        if p[1] <= 1e-6:
            return 1.0
        return float(np.clip((k.cy - k.fy * p[2] / p[1]) / k.height, 0.0, 1.0))

    top = row(draw.far_m) + 0.04
    bottom = row(draw.near_m + 0.1) if draw.near_m > 0.05 else 1.0
    return min(top, 0.9), max(bottom, min(top, 0.9) + 0.06)
