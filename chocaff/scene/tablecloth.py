"""A tablecloth on the support plane, painted into the photo through the plane's perspective.

Why: the thesis traced real-image failures to what training never showed (colourful tablecloths, cluttered
tables). The cloth is a textured rectangle lying exactly on the background's support plane: every pixel's ray
meets the plane at a point whose texture coordinates are metres, so its pattern shrinks with distance as a real
cloth does. It ends at a far edge (`far_m` ahead of the camera along the plane) and at the sides; beyond them the
photo shows. It lies below everything else in the frame, so painting it into the photo before compositing is
exact (no point above a plane seen from above it can be hidden by the plane). The draw comes from the frame's
own generator and is recorded in the manifest; painting is a pure function. `chocaff.scene.tables` lays real
table materials by default and keeps these strong patterns as an option; the sleeve's cloth comes from here too.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import cv2
import numpy as np

from chocaff.core.camera import Intrinsics
from chocaff.core.vectors import vec3
from chocaff.scene.plane import plane_frame, plane_map

#: Texture patterns a tablecloth may have (chocaff.scene.materials.procedural_texture).
CLOTH_PATTERNS = ("checker", "stripes", "dots", "plain", "label")
#: Distinct noise fields (and stripe periods, checker and dot counts) a cloth texture is made from, tablecloth
#: and sleeve alike: its texture seed is the drawn seed mod this, so frames reuse a few cached texture layers
#: while colours, tile size, turn and offset stay per frame (as the skin's DETAIL_VARIANTS do for its pores).
CLOTH_VARIANTS = 16
#: Fabric colours (sRGB 0..1): white linen, reds, blues, greens, yellows, greys, wood-like browns.
CLOTH_COLOURS = ((0.93, 0.92, 0.88), (0.78, 0.12, 0.12), (0.15, 0.3, 0.65), (0.2, 0.5, 0.3), (0.9, 0.75, 0.2),
                 (0.45, 0.45, 0.47), (0.55, 0.36, 0.2), (0.85, 0.55, 0.6), (0.1, 0.1, 0.12), (0.35, 0.6, 0.75))



@dataclass(frozen=True)
class TableclothDraw:
    """One frame's tablecloth: pattern and colours, tile size (metres), turn on the plane, where it ends."""

    pattern: str
    colours: tuple[tuple[float, float, float], ...]
    tile_m: float
    angle_deg: float
    offset_m: tuple[float, float]
    far_m: float  # far edge, metres ahead of the camera's foot along the plane
    half_width_m: float
    shade: float  # overall brightness factor (the room's light on the cloth)
    seed: int

    def to_json(self) -> dict:
        d = asdict(self)
        d["colours"] = [list(c) for c in self.colours]
        d["offset_m"] = list(self.offset_m)
        return d


def draw_tablecloth(rng: np.random.Generator) -> TableclothDraw:
    """A random tablecloth; the draw order is fixed (reproducible from the generator state)."""
    pattern = CLOTH_PATTERNS[int(rng.integers(len(CLOTH_PATTERNS)))]
    idx = rng.choice(len(CLOTH_COLOURS), size=3, replace=False)
    cols = tuple(vec3(CLOTH_COLOURS[int(i)]) for i in idx)
    return TableclothDraw(
        pattern=pattern, colours=cols, tile_m=float(rng.uniform(0.12, 0.4)), angle_deg=float(rng.uniform(-30, 30)),
        offset_m=(float(rng.uniform(0, 1)), float(rng.uniform(0, 1))), far_m=float(rng.uniform(1.2, 2.2)),
        half_width_m=float(rng.uniform(0.6, 1.2)), shade=float(rng.uniform(0.75, 1.05)),
        seed=int(rng.integers(0, 2**31 - 1)))


def far_edge_row(draw: TableclothDraw, k: Intrinsics, camera_height_m: float, pitch_deg: float) -> float:
    """Image row (0..height, fraction of it) of the cloth's far edge straight ahead (for table-top placement)."""
    n, _, fwd = plane_frame(pitch_deg)
    foot = -camera_height_m * n
    p = foot + draw.far_m * fwd  # CHOC world: y forward, z up
    if p[1] <= 1e-6:
        return 1.0
    v = k.cy - k.fy * p[2] / p[1]
    return float(np.clip(v / k.height, 0.0, 1.0))


def cloth_texture(pattern: str, seed: int, colours, size: int, band: int = 0) -> np.ndarray:
    """(size, size, 3) uint8 cloth of a drawn pattern and seed, tablecloth and sleeve alike: "plain" is the fibre
    noise, the weave is variant seed mod CLOTH_VARIANTS; `band` > 0 picks another set of variants for a second
    texture of the same draw (a sleeve's cuff)."""
    from chocaff.scene.materials import procedural_texture

    variant = seed % CLOTH_VARIANTS + band * CLOTH_VARIANTS
    return procedural_texture("cardboard" if pattern == "plain" else pattern, variant, colours, size=size)


def _cloth_texture(pattern: str, seed: int, colours: tuple, size: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """The cloth texture (float 0..1) and a blurred copy (a cheap mip level for far texels), both tiling."""
    tex = cloth_texture(pattern, seed, colours, size).astype(np.float32) / 255.0
    pad = 16
    blurred = cv2.GaussianBlur(np.pad(tex, ((pad, pad), (pad, pad), (0, 0)), mode="wrap"), (0, 0), 3.0)
    return tex, np.ascontiguousarray(blurred[pad:-pad, pad:-pad])


def paint_tablecloth(photo: np.ndarray, draw: TableclothDraw, k: Intrinsics, camera_height_m: float,
                     pitch_deg: float) -> np.ndarray:
    """The photo with the cloth painted where the support plane lies inside the cloth. The cloth's edges
    are anti-aliased by a one-pixel ramp of the signed distance to the edge (in pixels)."""
    x, y, dist, hits = plane_map(k, float(camera_height_m), float(pitch_deg))
    px_m = dist / k.fy  # metres per pixel on a surface facing the camera, at that distance
    edge = np.minimum(draw.half_width_m - np.abs(x), draw.far_m - y) / np.maximum(px_m, 1e-6)
    cover = np.where(hits, np.clip(edge + 0.5, 0.0, 1.0), 0.0).astype(np.float32)
    rows, cols = np.nonzero(cover.any(axis=1))[0], np.nonzero(cover.any(axis=0))[0]
    if len(rows) == 0:
        return photo
    win = (slice(int(rows[0]), int(rows[-1]) + 1), slice(int(cols[0]), int(cols[-1]) + 1))  # the cloth's box
    x, y, px_m, cover = x[win], y[win], px_m[win], cover[win]
    tex, soft = _cloth_texture(draw.pattern, draw.seed, draw.colours)
    size = tex.shape[0]
    a = math.radians(draw.angle_deg)
    tu = (math.cos(a) * x - math.sin(a) * y) / draw.tile_m + draw.offset_m[0]
    tv = (math.sin(a) * x + math.cos(a) * y) / draw.tile_m + draw.offset_m[1]
    map_x = ((tu % 1.0) * size).astype(np.float32)
    map_y = ((tv % 1.0) * size).astype(np.float32)
    sharp = cv2.remap(tex, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    blur = cv2.remap(soft, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    texels_per_px = px_m * (size / draw.tile_m)
    w = np.clip((texels_per_px - 1.0) / 3.0, 0.0, 1.0)[..., None]
    cloth = sharp + (blur - sharp) * w
    ref = float(np.clip(np.mean(photo) / 255.0 / 0.45, 0.55, 1.3))  # the room's exposure
    light = draw.shade * ref * (1.0 - 0.15 * np.clip(y / max(draw.far_m, 1e-6), 0.0, 1.0))
    part = photo[win].astype(np.float32)
    part += (np.clip(cloth * light[..., None], 0.0, 1.0) * 255.0 - part) * cover[..., None]
    out = photo.copy()
    out[win] = np.clip(np.rint(part), 0, 255).astype(np.uint8)
    return out
