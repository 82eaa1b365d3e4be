"""Surfaces: the USD material dict of a mesh -> what a renderer draws (colour, roughness, texture, UVs).

Why here and not in a renderer: both RGB backends (the raster renderer and Cycles) must draw the same
surface for the same mesh, and a procedural texture is a (seeded) drawing decision of chocaff's, not of
a renderer's. `surface_of` resolves a material once (per-kind limits, the procedural texture and the box
UVs it needs); `renderers.rgb_renderer` draws the resulting `renderers.types.Surface`, and
`chocaff.render.cycles` maps the same record to a Principled BSDF.

Materials (`chocaff.mesh.usd_io`): glass is a blended, nearly clear, glossy surface; cardboard gets a
procedural texture from `texture.pattern/seed/colors` on box-projected UVs; ceramic is glazed (low
roughness); plastic and metal follow their roughness/metallic values. The arm is skin: one flat tone
(`skin_surface`), or a per-frame look drawn by `chocaff.scene.skin`.
"""

from __future__ import annotations

import functools
import zlib
from typing import Any, Mapping, Sequence

import numpy as np
import trimesh

from chocaff.core.vectors import vec3
from renderers.types import Surface

TEXTURE_SIZE = 256
TEXTURE_TILE_M = 0.12  # one texture repeat per this many metres on a box face

#: Material defaults and per-kind limits (`material_params`).
DEFAULT_BASE_COLOUR = (0.8, 0.8, 0.8)
DEFAULT_ROUGHNESS = 0.5
#: Clear glass reads as almost invisible without refraction: its opacity is scaled and kept in a band.
GLASS_OPACITY_SCALE = 1.5
GLASS_OPACITY_RANGE = (0.18, 0.4)
GLASS_OPAQUE_DEFAULT = 0.25  # glass whose material says opacity 1
GLASS_MAX_ROUGHNESS = 0.1
CERAMIC_MAX_ROUGHNESS = 0.3  # glazed
CARDBOARD_MIN_ROUGHNESS = 0.8
METAL_MIN_METALLIC = 0.8
SKIN_ROUGHNESS = 0.65
#: The raster shader's Fresnel at normal incidence for every opaque dielectric is 0.04, which is IOR 1.5: skin
#: and cloth take it too, so both backends reflect the same share of the light (glass keeps its own IOR).
DIELECTRIC_IOR = 1.5


def material_params(material: Mapping[str, Any] | None) -> dict:
    """The USD material dict -> PBR parameters with the per-kind limits (pure)."""
    material = material or {}
    kind = str(material.get("kind", "plastic")).lower()
    base = [float(c) for c in material.get("base_color", list(DEFAULT_BASE_COLOUR))][:3]
    rough = float(material.get("roughness", DEFAULT_ROUGHNESS))
    metal = float(material.get("metallic", 0.0))
    opacity = float(material.get("opacity", 1.0))
    ior = float(material.get("ior", DIELECTRIC_IOR))
    if kind == "glass":
        opacity = (float(np.clip(GLASS_OPACITY_SCALE * opacity, *GLASS_OPACITY_RANGE)) if opacity < 1.0
                   else GLASS_OPAQUE_DEFAULT)
        return {"kind": kind, "base": base, "alpha": opacity, "roughness": min(rough, GLASS_MAX_ROUGHNESS),
                "metallic": 0.0, "blend": True, "ior": ior}
    if kind == "ceramic":
        rough = min(rough, CERAMIC_MAX_ROUGHNESS)
    elif kind == "cardboard":
        rough = max(rough, CARDBOARD_MIN_ROUGHNESS)
    elif kind == "metal":
        metal = max(metal, METAL_MIN_METALLIC)
    return {"kind": kind, "base": base, "alpha": 1.0, "roughness": rough, "metallic": metal, "blend": opacity < 1.0,
            "ior": ior}


@functools.lru_cache(maxsize=256)
def _texture_layers(pattern: str, seed: int, size: int) -> tuple[np.ndarray, np.ndarray]:
    """The colour-free part of a procedural texture: (size, size) shade (fibre and blotch noise, mean 1) and
    the colour index of each texel (0 base, 1 second, 2 third colour). Cached (read-only arrays): the two
    wrap-around Gaussian filters are most of a texture's cost, and frames reuse a few seeds with new colours."""
    from scipy.ndimage import gaussian_filter  # mode="wrap": the texture tiles without seams

    rng = np.random.default_rng(int(seed))
    yy, xx = np.mgrid[0:size, 0:size] / size
    # base: low-frequency blotches + fibres, the look of corrugated card
    blotch = gaussian_filter(rng.normal(0.0, 1.0, (size, size)), sigma=size / 16, mode="wrap")
    blotch /= max(blotch.std(), 1e-9)
    fibres = gaussian_filter(rng.normal(0.0, 1.0, (size, size)), sigma=(0.6, 6.0), mode="wrap")
    shade = 1.0 + 0.05 * blotch + 0.08 * fibres / max(fibres.std(), 1e-9)
    index = np.zeros((size, size), np.uint8)
    p = (pattern or "").lower()
    if p == "stripes":
        period = rng.uniform(0.12, 0.3)
        index[((yy + 0.3 * xx) / period) % 1.0 >= 0.5] = 1
    elif p == "checker":
        n = int(rng.integers(3, 7))
        index[((np.floor(xx * n) + np.floor(yy * n)) % 2) != 0] = 1
    elif p == "dots":
        n = int(rng.integers(4, 8))
        fx, fy = (xx * n) % 1.0 - 0.5, (yy * n) % 1.0 - 0.5
        index[fx * fx + fy * fy < rng.uniform(0.04, 0.1)] = 1
    elif p == "label":
        lo = rng.uniform(0.25, 0.45)
        band = (yy > lo) & (yy < lo + rng.uniform(0.2, 0.35))
        index[band] = 2
        index[band & (((xx * 23.0) % 1.0) < 0.55) & (np.abs(yy - lo - 0.1) < 0.03)] = 1
    shade.setflags(write=False)
    index.setflags(write=False)
    return shade, index


#: A printed package's paper white and ink (chocaff.scene.printed), beside its own three colours.
PRINT_WHITE = np.array([0.95, 0.94, 0.91])
PRINT_INK = np.array([0.08, 0.08, 0.1])


def procedural_texture(pattern: str, seed: int, colors: Sequence[Sequence[float]], size: int = TEXTURE_SIZE) -> np.ndarray:
    """(size, size, 3) uint8 texture. Patterns: stripes, checker, dots, label (a printed band), package (a
    grocery package's whole print, `chocaff.scene.printed`, 512 pixels), anything else: cardboard fibre noise.
    Colours are 0..1 RGB; the first is the base (the second defaults to a darker, the third to a lighter base)."""
    cols = np.asarray(colors if len(colors) else [[0.62, 0.47, 0.30]], dtype=np.float64).reshape(-1, 3)
    c0 = cols[0]
    c1 = cols[1] if len(cols) > 1 else np.clip(c0 * 0.7, 0, 1)
    c2 = cols[2] if len(cols) > 2 else np.clip(c0 * 1.15, 0, 1)
    if str(pattern or "").lower() == "package":  # a printed grocery package (chocaff.scene.printed)
        from chocaff.scene.printed import PACKAGE_SIZE, package_layers

        shade, index = package_layers(int(seed), PACKAGE_SIZE)
        img = np.stack([c0, c1, c2, PRINT_WHITE, PRINT_INK])[index] * shade[:, :, None]
        return np.clip(np.rint(img * 255.0), 0, 255).astype(np.uint8)
    shade, index = _texture_layers(str(pattern or ""), int(seed), int(size))
    img = np.stack([c0, c1, c2])[index] * shade[:, :, None]
    return np.clip(np.rint(img * 255.0), 0, 255).astype(np.uint8)


def box_projected_uv(mesh: trimesh.Trimesh, tile_m: float = TEXTURE_TILE_M) -> trimesh.Trimesh:
    """Unmerged copy of `mesh` with per-face planar UVs along each face's dominant axis (no seams to hide
    on flat box faces; continuous scale in metres)."""
    m = mesh.copy()
    m.unmerge_vertices()
    normals = m.face_normals
    axis = np.abs(normals).argmax(axis=1)
    uv = np.zeros((len(m.vertices), 2))
    pairs = {0: (1, 2), 1: (0, 2), 2: (0, 1)}
    faces = m.faces
    for ax, (i, j) in pairs.items():
        sel = faces[axis == ax].ravel()
        uv[sel, 0] = m.vertices[sel, i] / tile_m
        uv[sel, 1] = m.vertices[sel, j] / tile_m
    m.visual = trimesh.visual.TextureVisuals(uv=uv)
    return m


def scan_surface(mesh: trimesh.Trimesh, material: Mapping[str, Any] | None) -> Surface | None:
    """The Surface of a scan's own texture (`chocaff.mesh.textures`: base colour, and normal and roughness maps
    where present, on the mesh's UVs), or None when the material names no texture or the mesh carries none
    (a missing file: `chocaff.mesh.usd_io.texture_problems` said so when the run started)."""
    from chocaff.mesh.textures import maps_of

    if not isinstance((material or {}).get("textures"), dict):
        return None
    maps = maps_of(mesh)
    if "base_color" not in maps:
        return None
    p = material_params(material)
    return Surface(kind=p["kind"], base_colour=(1.0, 1.0, 1.0), alpha=float(p["alpha"]),
                   roughness=float(p["roughness"]), metallic=float(p["metallic"]), blend=bool(p["blend"]),
                   smooth=True, texture=maps["base_color"], ior=float(p["ior"]),
                   tint=(1.0, 1.0, 1.0), normal_texture=maps.get("normal"), roughness_texture=maps.get("roughness"))


def surface_of(key: str, mesh: trimesh.Trimesh, material: Mapping[str, Any] | None
               ) -> tuple[trimesh.Trimesh, Surface]:
    """(the mesh to draw, its Surface) for a USD material dict (pure). A scan's own texture is drawn on its UVs
    (`scan_surface`); a procedural texture returns an unmerged copy with box-projected UVs and the texture
    (seeded by the material, else by `key`)."""
    scan = scan_surface(mesh, material)
    if scan is not None:
        return mesh, scan
    p = material_params(material)
    tex = (material or {}).get("texture")
    texture = None
    if isinstance(tex, dict):
        seed = int(tex.get("seed", zlib.crc32(key.encode())))
        pattern = str(tex.get("pattern", "cardboard"))
        texture = procedural_texture(pattern, seed, tex.get("colors") or [p["base"]])
        if pattern == "package":  # one whole print per face, upright
            from chocaff.scene.printed import face_fitted_uv

            mesh = face_fitted_uv(mesh)
        else:
            mesh = box_projected_uv(mesh)
    smooth = texture is None and p["kind"] != "cardboard"
    base = (1.0, 1.0, 1.0) if texture is not None else vec3(p["base"])
    return mesh, Surface(kind=p["kind"], base_colour=base, alpha=float(p["alpha"]), roughness=float(p["roughness"]),
                         metallic=float(p["metallic"]), blend=bool(p["blend"]), smooth=smooth, texture=texture,
                         ior=float(p["ior"]), tint=vec3(p["base"]))


def skin_surface(tone: Sequence[float]) -> Surface:
    """A flat skin tone (linear RGB): the arm without a per-frame look, and the resting second arm."""
    c = vec3(list(tone)[:3])
    return Surface(kind="skin", base_colour=c, roughness=SKIN_ROUGHNESS, smooth=True, ior=DIELECTRIC_IOR, tint=c)


def surface_key(key: str, material: Mapping[str, Any] | None) -> str:
    """A renderer's cache key for `key`'s mesh drawn with `material`: the mesh key, plus a digest of the material
    where there is one (the same key then always means one mesh and one material)."""
    if not material:
        return key
    import json

    return f"{key}:m{zlib.crc32(json.dumps(material, sort_keys=True, default=str).encode()):08x}"


class SurfaceCache:
    """Per-process cache of resolved surfaces by mesh key and material: a mesh key names the geometry (and UVs),
    and one mesh may be drawn with several materials (`render --materials random` draws one per frame), so the
    material's canonical JSON is part of the cache key. At most `limit` surfaces are kept (oldest dropped)."""

    def __init__(self, limit: int = 256) -> None:
        self._got: dict[str, tuple[trimesh.Trimesh, Surface]] = {}
        self._limit = int(limit)

    def get(self, key: str, mesh: trimesh.Trimesh, material: Mapping[str, Any] | None
            ) -> tuple[trimesh.Trimesh, Surface]:
        full = surface_key(key, material)
        got = self._got.get(full)
        if got is None:
            while len(self._got) >= self._limit:
                self._got.pop(next(iter(self._got)))
            got = self._got[full] = surface_of(key, mesh, material)
        return got


def rgb_item(key: str, mesh: trimesh.Trimesh, camera_from_mesh: np.ndarray, material: Mapping[str, Any] | None = None,
             *, skin_tone: Sequence[float] | None = None, appearance: dict | None = None,
             cache: SurfaceCache | None = None):
    """The raster renderer's item for a mesh with a USD material dict or a skin tone (and the arm's look)."""
    from renderers.rgb_renderer import RgbItem

    if skin_tone is not None:
        return RgbItem(key, mesh, camera_from_mesh, skin_surface(skin_tone), appearance=appearance)
    drawn, surface = cache.get(key, mesh, material) if cache is not None else surface_of(key, mesh, material)
    return RgbItem(surface_key(key, material), drawn, camera_from_mesh, surface, appearance=appearance)
