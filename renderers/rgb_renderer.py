"""Physically based RGB rendering of a container and the arm holding it, with randomised lights.

Object and arm are drawn in one pyrender scene, so the depth buffer decides who
hides whom. Materials come from the USD material dict (`chocaff.mesh.usd_io`): glass
is a blended, nearly clear, glossy surface; cardboard gets a procedural texture
from `texture.pattern/seed/colors`; ceramic is glazed (low roughness); plastic
and metal follow their roughness/metallic values. The arm is skin-toned: one flat
tone, or a per-frame look (`appearance`: corner colours, textures and a sleeve, drawn by
`chocaff.scene.skin` and passed in as plain arrays).

Correct alpha. pyrender blends with glBlendFunc(SRC_ALPHA, ONE_MINUS_SRC_ALPHA),
which also applies to the alpha channel and squares it, so its RGBA is wrong
for glass. This module swaps pyrender's module-level glBlendFunc for
glBlendFuncSeparate(src, dst, ONE, ONE_MINUS_SRC_ALPHA): colours blend as
before, alpha composes with the "over" operator. Rendered over transparent
black, the framebuffer then holds premultiplied colour and true coverage
(edges included), so straight rgb = colour / alpha.
`render_over` draws directly over a uniform colour: the reference the tests
compare the compositing against.

Anti-aliasing without multisampling. pyrender's offscreen framebuffer is 4x
multisampled, which under Mesa llvmpipe (CPU rasterising) doubles the cost of
the pass; it also reads back and linearises a depth image this module never
uses. `_single_sample_offscreen` swaps, on this renderer's instance only,
pyrender's framebuffer set-up for a single-sample one and its read-back for an
RGBA-only read. The silhouette over the photo is then anti-aliased by
`feather_silhouette`: in the one-pixel band on both sides of the coverage edge
the premultiplied RGBA is replaced by its 3x3 binomial blur, an alpha ramp of
about one pixel (0.75 inside, 0.25 outside a straight edge) that keeps the
covered area and takes the colour from the object's own edge pixels. Labels are
unaffected (they come from the exact label renderer).

Image-based lighting. `render` takes either the flat key/fill/ambient `Lighting` of
`draw_lighting` (the path before environments) or a `renderers.ibl.Ibl`: the
environment's SH irradiance and prefiltered specular replace the ambient term in
the PBR shader (`renderers.ibl_gl`), its directional lights (the sun taken out
of the environment, extra lights) are pyrender lights with shadow maps, so the
arm shadows the object and the object the arm.

Deterministic: lights come from the caller's numpy Generator; textures from the
material's seed.
"""

from __future__ import annotations

import functools
import math
import zlib
from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np
import trimesh

from renderers.types import Pinhole
from renderers.errors import RendererError
from renderers.ibl import Ibl
from renderers.platform import close_context, context_opened

TEXTURE_SIZE = 256
TEXTURE_TILE_M = 0.12  # one texture repeat per this many metres on a box face


# --------------------------------------------------------------------------- pure helpers


def kelvin_to_rgb(kelvin: float) -> np.ndarray:
    """Approximate colour of a black body (Tanner Helland's fit), normalised to max 1."""
    t = kelvin / 100.0
    r = 255.0 if t <= 66 else 329.698727446 * (t - 60) ** -0.1332047592
    g = 99.4708025861 * math.log(t) - 161.1195681661 if t <= 66 else 288.1221695283 * (t - 60) ** -0.0755148492
    b = 255.0 if t >= 66 else (0.0 if t <= 19 else 138.5177312231 * math.log(t - 10) - 305.0447927307)
    rgb = np.clip(np.array([r, g, b]), 0, 255) / 255.0
    return rgb / rgb.max()


@dataclass(frozen=True)
class LightSpec:
    direction: tuple[float, float, float]  # camera frame (OpenGL), the direction light travels
    colour: tuple[float, float, float]
    intensity: float


@dataclass(frozen=True)
class Lighting:
    key: LightSpec
    fill: LightSpec
    ambient: float
    temperature_k: float

    def to_json(self) -> dict:
        return {"temperature_k": self.temperature_k, "ambient": self.ambient,
                "key": {"direction": list(self.key.direction), "intensity": self.key.intensity},
                "fill": {"direction": list(self.fill.direction), "intensity": self.fill.intensity}}


def _direction(azimuth: float, elevation: float) -> tuple[float, float, float]:
    """Light travelling from a point at (azimuth, elevation) around the camera's view axis towards the scene."""
    src = np.array([math.sin(azimuth) * math.cos(elevation), math.sin(elevation), math.cos(azimuth) * math.cos(elevation)])
    d = -src / np.linalg.norm(src)  # from the source towards the scene (the scene is along -z)
    return tuple(float(v) for v in d / np.linalg.norm(d))  # type: ignore[return-value]


#: Ranges of the flat key/fill/ambient lighting (`draw_lighting`): uniform draws; angles in radians.
FLAT_TEMPERATURE_K = (3000.0, 7500.0)  # warm tungsten to overcast daylight
FLAT_KEY_AZIMUTH = (0.2, 1.1)  # off the view axis, on a random side
FLAT_KEY_ELEVATION = (0.3, 1.1)  # from above
FLAT_FILL_AZIMUTH = (0.3, 1.2)  # on the other side
FLAT_FILL_ELEVATION = (-0.1, 0.6)
FLAT_KEY_INTENSITY = (2.0, 3.6)
FLAT_FILL_RATIO = (0.3, 0.6)  # fill intensity / key intensity
FLAT_AMBIENT = (0.3, 0.5)  # x the light colour


def draw_lighting(rng: np.random.Generator) -> Lighting:
    """Key light from the upper front (left or right), fill from the other side, one colour temperature."""
    temp = float(rng.uniform(*FLAT_TEMPERATURE_K))
    colour = tuple(float(c) for c in kelvin_to_rgb(temp))
    side = 1.0 if rng.uniform() < 0.5 else -1.0
    key_dir = _direction(side * rng.uniform(*FLAT_KEY_AZIMUTH), rng.uniform(*FLAT_KEY_ELEVATION))
    fill_dir = _direction(-side * rng.uniform(*FLAT_FILL_AZIMUTH), rng.uniform(*FLAT_FILL_ELEVATION))
    key_i = float(rng.uniform(*FLAT_KEY_INTENSITY))
    fill_i = float(key_i * rng.uniform(*FLAT_FILL_RATIO))
    ambient = float(rng.uniform(*FLAT_AMBIENT))
    return Lighting(LightSpec(key_dir, colour, key_i), LightSpec(fill_dir, colour, fill_i), ambient, temp)


@functools.lru_cache(maxsize=256)
def _texture_layers(pattern: str, seed: int, size: int) -> tuple[np.ndarray, np.ndarray]:
    """The colour-free part of a procedural texture: (size, size) shade (fibre and blotch noise, mean 1) and
    the colour index of each texel (0 base, 1 second, 2 third colour). Cached (read-only arrays): the two
    wrap-around Gaussian filters are most of a texture's cost, and frames reuse a few seeds with new colours."""
    rng = np.random.default_rng(int(seed))
    yy, xx = np.mgrid[0:size, 0:size] / size
    # base: low-frequency blotches + fibres, the look of corrugated card
    from scipy.ndimage import gaussian_filter  # mode="wrap": the texture tiles without seams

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


def procedural_texture(pattern: str, seed: int, colors: Sequence[Sequence[float]], size: int = TEXTURE_SIZE) -> np.ndarray:
    """(size, size, 3) uint8 texture. Patterns: stripes, checker, dots, label (a printed band),
    anything else: cardboard fibre noise. Colours are 0..1 RGB; the first is the base (the second defaults to
    a darker, the third to a lighter base)."""
    cols = np.asarray(colors if len(colors) else [[0.62, 0.47, 0.30]], dtype=np.float64).reshape(-1, 3)
    c0 = cols[0]
    c1 = cols[1] if len(cols) > 1 else np.clip(c0 * 0.7, 0, 1)
    c2 = cols[2] if len(cols) > 2 else np.clip(c0 * 1.15, 0, 1)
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
FLAT_SCENE_AMBIENT = (0.3, 0.3, 0.3)  # pyrender's scene ambient before the first frame sets its own


def material_params(material: dict | None) -> dict:
    """The USD material dict -> pyrender PBR parameters (pure, for tests)."""
    material = material or {}
    kind = str(material.get("kind", "plastic")).lower()
    base = [float(c) for c in material.get("base_color", list(DEFAULT_BASE_COLOUR))][:3]
    rough = float(material.get("roughness", DEFAULT_ROUGHNESS))
    metal = float(material.get("metallic", 0.0))
    opacity = float(material.get("opacity", 1.0))
    if kind == "glass":
        opacity = (float(np.clip(GLASS_OPACITY_SCALE * opacity, *GLASS_OPACITY_RANGE)) if opacity < 1.0
                   else GLASS_OPAQUE_DEFAULT)
        return {"kind": kind, "base": base, "alpha": opacity, "roughness": min(rough, GLASS_MAX_ROUGHNESS),
                "metallic": 0.0, "blend": True}
    if kind == "ceramic":
        rough = min(rough, CERAMIC_MAX_ROUGHNESS)
    elif kind == "cardboard":
        rough = max(rough, CARDBOARD_MIN_ROUGHNESS)
    elif kind == "metal":
        metal = max(metal, METAL_MIN_METALLIC)
    return {"kind": kind, "base": base, "alpha": 1.0, "roughness": rough, "metallic": metal, "blend": opacity < 1.0}


# --------------------------------------------------------------------------- renderer


@dataclass(frozen=True)
class RgbItem:
    key: str  # cache key; the same key must mean the same mesh and material
    mesh: trimesh.Trimesh
    camera_from_mesh: np.ndarray  # 4x4 OpenGL camera, metres
    material: dict | None = None  # USD material dict
    skin_tone: tuple[float, float, float] | None = None  # arm: colour instead of a material
    #: arm: a per-frame look instead (plain arrays, `chocaff.scene.skin.ArmLook.arrays`): per face corner a
    #: linear colour and UV, per face a group, per group a texture and roughness; never cached by `key`.
    appearance: dict | None = None


#: pyrender internals this module replaces; pyproject pins arcade-pyrender to the 0.1 line where they exist.
_PYRENDER_INTERNALS = ("_configure_main_framebuffer", "_delete_main_framebuffer", "_read_main_framebuffer")


def _check_pyrender_internals() -> None:
    """Fail with one clear line, not an AttributeError mid-render, if a pyrender release renamed them."""
    import pyrender
    import pyrender.renderer as prr

    missing = [n for n in _PYRENDER_INTERNALS if not hasattr(prr.Renderer, n)]
    if not hasattr(prr, "glBlendFunc"):
        missing.append("renderer.glBlendFunc")
    if missing:
        raise RendererError(f"pyrender {getattr(pyrender, '__version__', '?')} lacks {', '.join(missing)}, which "
                            "the RGB renderer patches: install arcade-pyrender 0.1.x (pip install 'arcade-pyrender<0.2')")


def _patch_alpha_blending() -> None:
    """Make pyrender compose alpha with the over operator (see the module docstring); idempotent."""
    import pyrender.renderer as prr
    from OpenGL import GL

    _check_pyrender_internals()

    if getattr(prr.glBlendFunc, "_chocaff_over", False):
        return

    def blend(src, dst):
        GL.glBlendFuncSeparate(src, dst, GL.GL_ONE, GL.GL_ONE_MINUS_SRC_ALPHA)

    blend._chocaff_over = True  # type: ignore[attr-defined]
    prr.glBlendFunc = blend


#: Side of the shadow maps of directional lights (pyrender's default, 2048, costs 16x the fill on a CPU
#: rasteriser; 512 over the object and the arm, under a metre across, is about 2 mm per texel, and
#: pyrender's 3x3 percentage-closer filter softens the rest).
SHADOW_MAP_SIZE = 512


def _patch_shadow_map_size() -> None:
    """pyrender reads its shadow map size from module constants; set them (idempotent, process-wide: only
    this renderer draws shadows)."""
    import pyrender.light as prl
    import pyrender.renderer as prr

    prl.SHADOW_TEX_SZ = prr.SHADOW_TEX_SZ = SHADOW_MAP_SIZE


def _single_sample_offscreen(renderer) -> None:
    """Give one pyrender `Renderer` instance a single-sample main framebuffer and an RGBA-only read-back.

    pyrender draws into `_main_fb_ms` and resolves it into `_main_fb`; pointing both at one single-sample
    framebuffer removes the multisampling and the resolve blit. The read returns (rgba, None): no depth
    read-back and no per-pixel depth linearisation. Only EGL (framebuffer) rendering goes through these."""
    import types

    from OpenGL import GL

    def configure(self) -> None:
        w, h = self.viewport_width, self.viewport_height
        if self._main_fb is not None and self._main_fb_dims != (w, h):
            self._delete_main_framebuffer()
        if self._main_fb is None:
            cb, db = GL.glGenRenderbuffers(2)
            GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, cb)
            GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, GL.GL_RGBA8, w, h)
            GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, db)
            GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, GL.GL_DEPTH_COMPONENT24, w, h)
            fb = GL.glGenFramebuffers(1)
            GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, fb)
            GL.glFramebufferRenderbuffer(GL.GL_DRAW_FRAMEBUFFER, GL.GL_COLOR_ATTACHMENT0, GL.GL_RENDERBUFFER, cb)
            GL.glFramebufferRenderbuffer(GL.GL_DRAW_FRAMEBUFFER, GL.GL_DEPTH_ATTACHMENT, GL.GL_RENDERBUFFER, db)
            self._main_fb = self._main_fb_ms = fb
            self._main_cb = self._main_cb_ms = cb
            self._main_db = self._main_db_ms = db
            self._main_fb_dims = (w, h)

    def delete(self) -> None:
        if self._main_fb is not None:
            GL.glDeleteFramebuffers(1, [self._main_fb])
            GL.glDeleteRenderbuffers(2, [self._main_cb, self._main_db])
        self._main_fb = self._main_cb = self._main_db = None
        self._main_fb_ms = self._main_cb_ms = self._main_db_ms = None
        self._main_fb_dims = (None, None)

    def read(self, scene, flags):
        w, h = self._main_fb_dims
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, self._main_fb)
        GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
        rgba = np.empty((h, w, 4), np.uint8)
        GL.glReadPixels(0, 0, w, h, GL.GL_RGBA, GL.GL_UNSIGNED_BYTE, rgba)
        return rgba[::-1], None

    renderer._configure_main_framebuffer = types.MethodType(configure, renderer)
    renderer._delete_main_framebuffer = types.MethodType(delete, renderer)
    renderer._read_main_framebuffer = types.MethodType(read, renderer)


def _edge_band(img: np.ndarray, border: int) -> np.ndarray:
    """Pixels whose 3x3 neighbourhood holds more than one value of `img` (uint8)."""
    kernel = np.ones((3, 3), np.uint8)
    return cv2.dilate(img, kernel, borderType=border) != cv2.erode(img, kernel, borderType=border)


def feather_silhouette(fb: np.ndarray, regions: np.ndarray | None = None,
                       background: Sequence[float] | None = None) -> np.ndarray:
    """(H, W, 4) uint8 single-sample framebuffer -> a copy with anti-aliased edges (pure, deterministic).

    Silhouette (the edge of `alpha > 0`): the staircase is replaced by an estimate of each edge pixel's
    true coverage. The binary coverage is smoothed (Gaussian, sigma 1.5 px), whose 0.5 level line runs
    through the middle of the stairs; the signed distance of a pixel centre to that line, f - 0.5 over
    the gradient's length, gives coverage 0.5 + distance, clamped to [0.5, 1] for covered pixels and
    [0, 0.5] for the others (a sample at the centre says which half the true coverage is in, and thin
    parts do not vanish). Covered pixels keep their colour; uncovered ones take their covered
    neighbours' average (premultiplied 3x3 blur over the blurred coverage).
    Boundaries between the values of the optional (H, W) `regions` image (object/arm ids from the label
    renderer: occlusion edges inside the silhouette, where both sides are opaque) get a 3x3 binomial blur.
    `fb` holds premultiplied colour (drawn over transparent black), or colour drawn over the uniform
    `background` (0..1 RGB), converted to premultiplied in the edge band and back, so that `render_over`
    and compositing `render` agree."""
    a8 = fb[:, :, 3]
    cover = (a8 > 0).view(np.uint8)
    x, y, w, h = cv2.boundingRect(cover)
    out = fb.copy()
    if w == 0 or h == 0:
        return out
    H, W = cover.shape
    x0, y0, x1, y1 = max(x - 4, 0), max(y - 4, 0), min(x + w + 4, W), min(y + h + 4, H)
    m = cover[y0:y1, x0:x1]
    band = _edge_band(m, cv2.BORDER_REPLICATE)
    inner = None
    if regions is not None:
        if regions.shape != cover.shape:
            raise ValueError(f"regions {regions.shape} do not match the framebuffer {fb.shape}")
        inner = _edge_band(np.ascontiguousarray(regions[y0:y1, x0:x1], dtype=np.uint8), cv2.BORDER_REPLICATE)
        inner &= ~band
        inner &= m.astype(bool)
    sel = band if inner is None else band | inner
    ys, xs = np.nonzero(sel)
    if len(ys) == 0:
        return out
    roi8 = fb[y0:y1, x0:x1]
    bg = None
    if background is None:
        near = cv2.GaussianBlur(roi8, (3, 3), 0, borderType=cv2.BORDER_REPLICATE)[ys, xs].astype(np.float32)
        px = roi8[ys, xs].astype(np.float32)
    else:  # colour over bg -> premultiplied, c - (1 - a) * bg (the reference path; speed does not matter)
        bg = np.asarray(background, np.float32)[:3] * 255.0
        pre = roi8.astype(np.float32)
        pre[:, :, :3] -= (1.0 - pre[:, :, 3:] / 255.0) * bg
        near = cv2.GaussianBlur(pre, (3, 3), 0, borderType=cv2.BORDER_REPLICATE)[ys, xs]
        px = pre[ys, xs]
    mf = m.astype(np.float32)
    f = cv2.GaussianBlur(mf, (0, 0), 1.5, borderType=cv2.BORDER_REPLICATE)
    gx = cv2.Sobel(f, cv2.CV_32F, 1, 0, ksize=3, scale=0.125, borderType=cv2.BORDER_REPLICATE)[ys, xs]
    gy = cv2.Sobel(f, cv2.CV_32F, 0, 1, ksize=3, scale=0.125, borderType=cv2.BORDER_REPLICATE)[ys, xs]
    near_cover = cv2.GaussianBlur(mf, (3, 3), 0, borderType=cv2.BORDER_REPLICATE)[ys, xs]
    covered = m[ys, xs] > 0
    cov = 0.5 + (f[ys, xs] - 0.5) / np.maximum(np.hypot(gx, gy), 1e-3)
    cov = np.where(covered, np.clip(cov, 0.5, 1.0), np.clip(cov, 0.0, 0.5))
    on_band = band[ys, xs]
    res = np.where(covered[:, None], px * cov[:, None], near * (cov / np.maximum(near_cover, 1e-6))[:, None])
    res = np.where(on_band[:, None], res, near)  # off the silhouette band: an inner (region) edge
    if bg is not None:
        res[:, :3] += (1.0 - res[:, 3:] / 255.0) * bg
    out[y0 + ys, x0 + xs] = np.clip(np.rint(res), 0, 255).astype(np.uint8)
    return out


class RgbRenderer:
    """pyrender scene kept across frames: meshes are uploaded once per key; poses and lights change."""

    def __init__(self, intrinsics: Pinhole, *, platform: str = "auto", znear: float = 0.01, zfar: float = 20.0):
        from renderers.platform import select

        self.platform = select(platform)
        import pyrender

        _patch_alpha_blending()
        _patch_shadow_map_size()

        self._pyrender = pyrender
        self.intrinsics = intrinsics
        try:
            self._renderer = pyrender.OffscreenRenderer(intrinsics.width, intrinsics.height)
        except Exception as exc:
            raise RendererError(f"cannot create an offscreen {self.platform} renderer ({exc.__class__.__name__}: {exc})") from None
        context_opened(self.platform, self)
        _single_sample_offscreen(self._renderer._renderer)
        from renderers import ibl_gl

        self._ibl_state = ibl_gl.install(self._renderer._renderer)
        self._shadows = False
        self._scene = pyrender.Scene(bg_color=[0, 0, 0, 0], ambient_light=list(FLAT_SCENE_AMBIENT))
        cam = pyrender.IntrinsicsCamera(intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy, znear=znear, zfar=zfar)
        self._scene.add(cam, pose=np.eye(4))
        self._meshes: dict[str, object] = {}
        self._nodes: list = []

    def _mesh(self, item: RgbItem):
        if item.appearance is not None:  # changes every frame: built afresh (pyrender frees it once removed)
            return appearance_mesh(self._pyrender, item.mesh, item.appearance)
        cached = self._meshes.get(item.key)
        if cached is not None:
            return cached
        pr = self._pyrender
        if item.skin_tone is not None:
            mat = pr.MetallicRoughnessMaterial(baseColorFactor=[*map(float, item.skin_tone), 1.0], metallicFactor=0.0,
                                               roughnessFactor=SKIN_ROUGHNESS, doubleSided=True)
            mesh = pr.Mesh.from_trimesh(item.mesh, material=mat, smooth=True)
        else:
            p = material_params(item.material)
            tex = (item.material or {}).get("texture")
            texture = None
            tri = item.mesh
            if isinstance(tex, dict):
                pattern = str(tex.get("pattern", "cardboard"))
                seed = int(tex.get("seed", zlib.crc32(item.key.encode())))
                img = procedural_texture(pattern, seed, tex.get("colors") or [p["base"]])
                texture = pr.Texture(source=img, source_channels="RGB",
                                     sampler=pr.Sampler(wrapS=10497, wrapT=10497))  # GL_REPEAT
                tri = box_projected_uv(tri)
            colour = [1.0, 1.0, 1.0] if texture is not None else p["base"]
            mat = pr.MetallicRoughnessMaterial(
                baseColorFactor=[*colour, p["alpha"]], metallicFactor=p["metallic"], roughnessFactor=p["roughness"],
                alphaMode="BLEND" if p["blend"] else "OPAQUE", doubleSided=True, baseColorTexture=texture)
            smooth = texture is None and p["kind"] != "cardboard"
            if smooth:
                tri = tri.smooth_shaded if hasattr(tri, "smooth_shaded") else tri
            mesh = pr.Mesh.from_trimesh(tri, material=mat, smooth=smooth)
        self._meshes[item.key] = mesh
        return mesh

    def _place(self, items: Sequence[RgbItem]) -> list:
        """The scene holds exactly `items` (and no lights); returns their nodes."""
        scene = self._scene
        for node in self._nodes:
            scene.remove_node(node)
        self._nodes = [scene.add(self._mesh(item), pose=np.asarray(item.camera_from_mesh, dtype=np.float64))
                       for item in items]
        return list(self._nodes)

    def _setup(self, items: Sequence[RgbItem], lighting: "Lighting | Ibl") -> None:
        pr = self._pyrender
        scene = self._scene
        self._place(items)
        if isinstance(lighting, Ibl):
            self._ibl_state.ibl = lighting
            self._shadows = False
            for spec in lighting.lights:
                colour = np.asarray(spec.colour, np.float64)
                peak = float(colour.max())
                if peak <= 0:
                    continue
                light = pr.DirectionalLight(color=colour / peak, intensity=peak)
                self._nodes.append(scene.add(light, pose=_light_pose(np.asarray(spec.direction, np.float64))))
                self._shadows |= bool(spec.shadows)
            scene.ambient_light = np.zeros(3)
            return
        self._ibl_state.ibl = None
        self._shadows = False
        for spec in (lighting.key, lighting.fill):
            light = pr.DirectionalLight(color=np.asarray(spec.colour), intensity=spec.intensity)
            self._nodes.append(scene.add(light, pose=_light_pose(np.asarray(spec.direction))))
        scene.ambient_light = np.asarray(lighting.key.colour) * lighting.ambient

    def _draw(self, bg: Sequence[float], regions: np.ndarray | None = None) -> np.ndarray:
        """(H, W, 4) uint8 framebuffer: colour blended over `bg`, alpha composed over 0; edges feathered."""
        self._scene.bg_color = np.array([*map(float, bg), 0.0])
        flags = self._pyrender.RenderFlags.SKIP_CULL_FACES | self._pyrender.RenderFlags.RGBA
        if self._shadows:
            flags |= self._pyrender.RenderFlags.SHADOWS_DIRECTIONAL
        colour, _ = self._renderer.render(self._scene, flags=flags)
        return feather_silhouette(colour, regions, background=bg if any(bg) else None)

    def render_over(self, items: Sequence[RgbItem], lighting: "Lighting | Ibl", colour: Sequence[float]) -> np.ndarray:
        """(H, W, 3) uint8: the items drawn directly over a uniform colour (0..1); a reference for the alpha."""
        self._setup(items, lighting)
        return np.ascontiguousarray(self._draw(colour)[:, :, :3])

    def render(self, items: Sequence[RgbItem], lighting: "Lighting | Ibl", regions: np.ndarray | None = None) -> np.ndarray:
        """(H, W, 4) uint8 straight-alpha RGBA of the items under `lighting` (flat lights, or an environment:
        `renderers.ibl.Ibl`) (background alpha 0). `regions`:
        an optional (H, W) id image of the same view (the label renderer's instances) whose boundaries are
        anti-aliased as well as the silhouette."""
        self._setup(items, lighting)
        fb = self._draw((0.0, 0.0, 0.0), regions)
        out = np.zeros_like(fb)
        x, y, w, h = cv2.boundingRect(np.ascontiguousarray(fb[:, :, 3]))  # only the covered box needs work
        if w == 0 or h == 0:
            return out
        src, dst = fb[y:y + h, x:x + w], out[y:y + h, x:x + w]
        alpha = src[:, :, 3]
        full = alpha == 255
        dst[full] = src[full]
        part = (alpha > 0) & ~full
        if part.any():  # un-premultiply the partly covered pixels only (glass, feathered edges)
            a = alpha[part].astype(np.float32)[:, None]
            dst[part, :3] = np.clip(np.rint(src[part, :3].astype(np.float32) * 255.0 / a), 0, 255).astype(np.uint8)
            dst[part, 3] = alpha[part]
        return out

    def close(self) -> None:
        """Free the GL objects, then the context (the display stays up while other renderers use it)."""
        if self._renderer is not None:
            offscreen, self._renderer = self._renderer, None
            self._meshes.clear()
            ctx = offscreen._platform
            try:
                ctx.make_current()
                self._ibl_state.delete()
                offscreen._renderer.delete()
                # pyrender's delete leaves the shadow framebuffer's name set; the bound methods patched onto the
                # renderer keep it in a reference cycle, so the garbage collector runs its __del__ (delete again)
                # later, in whichever context is current then: it would delete that context's framebuffer of the
                # same name (a later run's shadow framebuffer: glBindFramebuffer fails with invalid operation).
                offscreen._renderer._shadow_fb = None
            finally:
                offscreen._renderer = offscreen._platform = None  # pyrender's own delete would terminate EGL
                close_context(ctx, self.platform)

    def __enter__(self) -> "RgbRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def appearance_mesh(pr, mesh: trimesh.Trimesh, look: dict):
    """A pyrender mesh of `mesh` with a per-frame look: one primitive per face group (skin, sleeve, cuff),
    unindexed, with the merged mesh's smooth normals (so the skin stays smooth across the unmerged corners),
    the corner colours as COLOR_0 (pyrender multiplies the lit colour by it, in linear light) and the group's
    tiling texture as base colour on the corner UVs."""
    faces = np.asarray(mesh.faces)
    normals = np.asarray(mesh.vertex_normals, np.float32)[faces]
    positions = np.asarray(mesh.vertices, np.float32)[faces]
    group = np.asarray(look["face_group"])
    prims = []
    for g, (img, rough) in enumerate(zip(look["textures"], look["roughness"])):
        sel = group == g
        if not sel.any():
            continue
        n = int(sel.sum()) * 3
        colour = np.concatenate([look["corner_colour"][sel].reshape(n, 3), np.ones((n, 1), np.float32)], axis=1)
        tex = pr.Texture(source=np.ascontiguousarray(img), source_channels="RGB",
                         sampler=pr.Sampler(wrapS=10497, wrapT=10497))  # GL_REPEAT
        mat = pr.MetallicRoughnessMaterial(baseColorFactor=[1.0, 1.0, 1.0, 1.0], metallicFactor=0.0,
                                           roughnessFactor=float(rough), doubleSided=True, baseColorTexture=tex)
        prims.append(pr.Primitive(positions=positions[sel].reshape(n, 3), normals=normals[sel].reshape(n, 3),
                                  texcoord_0=look["corner_uv"][sel].reshape(n, 2), color_0=colour, material=mat))
    return pr.Mesh(primitives=prims)


def _light_pose(direction: np.ndarray) -> np.ndarray:
    """A pose whose -z axis points along `direction` (pyrender directional lights shine along their -z)."""
    z = -direction / np.linalg.norm(direction)
    up = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.95 else np.array([1.0, 0.0, 0.0])
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2] = x, y, z
    return m

