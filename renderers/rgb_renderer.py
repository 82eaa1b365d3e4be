"""PBR RGB rendering of the frame's meshes (container, arm, clutter) with flat lights or an environment.

Every mesh is drawn in one pyrender scene, so the depth buffer decides who hides whom. What a mesh
looks like is decided by chocaff (`renderers.types.Surface`, made by `chocaff.scene.materials`): this
module only draws it. The arm may carry a per-frame look (`appearance`: corner colours, textures and a
sleeve, drawn by `chocaff.scene.skin` and passed in as plain arrays).

`render` takes the flat key/fill/ambient `renderers.types.Lighting`, or a `renderers.ibl.Ibl`: the
environment's SH irradiance and prefiltered specular replace the ambient term in the PBR shader
(`renderers.ibl_gl`), and its directional lights are pyrender lights with shadow maps, so the arm
shadows the object and the object the arm. pyrender's alpha, shadow-map size and framebuffer are
patched (`renderers.pyrender_patches`); silhouettes are anti-aliased without multisampling
(`renderers.antialias`). `render_over` draws directly over a uniform colour: the reference the tests
compare the compositing against. Deterministic: nothing here draws a random number.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np
import trimesh

from renderers.antialias import feather_silhouette
from renderers.errors import RendererError
from renderers.ibl import Ibl
from renderers.platform import close_context, context_opened
from renderers.pyrender_patches import (focused_shadow_camera, patch_alpha_blending, patch_shadow_map_size,
                                        single_sample_offscreen)
from renderers.types import Lighting, Pinhole, Surface

#: pyrender's scene ambient before the first frame sets its own.
FLAT_SCENE_AMBIENT = (0.3, 0.3, 0.3)


@dataclass(frozen=True)
class RgbItem:
    key: str  # cache key; the same key must mean the same mesh and surface
    mesh: trimesh.Trimesh  # with UVs (mesh.visual.uv) where the surface has a texture
    camera_from_mesh: np.ndarray  # 4x4 OpenGL camera, metres
    surface: Surface
    #: arm: a per-frame look instead (plain arrays, `chocaff.scene.skin.ArmLook.arrays`): per face corner a
    #: linear colour and UV, per face a group, per group a texture and roughness; never cached by `key`.
    appearance: dict | None = None


class RgbRenderer:
    """pyrender scene kept across frames: meshes are uploaded once per key; poses and lights change."""

    def __init__(self, intrinsics: Pinhole, *, platform: str = "auto", znear: float = 0.01, zfar: float = 20.0):
        from renderers.platform import select

        self.platform = select(platform)
        import pyrender

        patch_alpha_blending()
        patch_shadow_map_size()

        self._pyrender = pyrender
        self.intrinsics = intrinsics
        try:
            self._renderer = pyrender.OffscreenRenderer(intrinsics.width, intrinsics.height)
        except Exception as exc:  # noqa: BLE001 - driver errors come in many types
            raise RendererError(f"cannot create an offscreen {self.platform} renderer ({exc.__class__.__name__}: {exc})") from None
        context_opened(self.platform, self)
        single_sample_offscreen(self._renderer._renderer)
        self._shadow_focus: tuple | None = None
        focused_shadow_camera(self._renderer._renderer, lambda: self._shadow_focus)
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
        s = item.surface
        texture = None
        if s.texture is not None:
            texture = pr.Texture(source=np.ascontiguousarray(s.texture), source_channels="RGB",
                                 sampler=pr.Sampler(wrapS=10497, wrapT=10497))  # GL_REPEAT
        normal = mr = None
        if s.normal_texture is not None:  # a scan's maps (tangent space; roughness in G, as glTF keeps it)
            normal = pr.Texture(source=np.ascontiguousarray(s.normal_texture), source_channels="RGB")
        if s.roughness_texture is not None:
            g = np.asarray(s.roughness_texture, np.uint8)
            mr = pr.Texture(source=np.ascontiguousarray(np.stack([g, g, np.full_like(g, 255)], axis=-1)),
                            source_channels="RGB")
        mat = pr.MetallicRoughnessMaterial(
            baseColorFactor=[*map(float, s.base_colour), float(s.alpha)], metallicFactor=float(s.metallic),
            roughnessFactor=1.0 if mr is not None else float(s.roughness),
            alphaMode="BLEND" if s.blend else "OPAQUE", doubleSided=True,
            baseColorTexture=texture, normalTexture=normal, metallicRoughnessTexture=mr)
        tri = item.mesh
        if s.smooth and texture is None and s.kind != "skin":  # skin: the grasp mesh's own normals
            tri = tri.smooth_shaded if hasattr(tri, "smooth_shaded") else tri
        mesh = pr.Mesh.from_trimesh(tri, material=mat, smooth=bool(s.smooth))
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
        for lamp in (lighting.key, lighting.fill):
            light = pr.DirectionalLight(color=np.asarray(lamp.colour), intensity=lamp.intensity)
            self._nodes.append(scene.add(light, pose=_light_pose(np.asarray(lamp.direction))))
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

    def render(self, items: Sequence[RgbItem], lighting: "Lighting | Ibl", regions: np.ndarray | None = None,
               shadow_focus: "tuple[np.ndarray | Sequence[float], float] | None" = None) -> np.ndarray:
        """(H, W, 4) uint8 straight-alpha RGBA of the items under `lighting` (flat lights, or an environment:
        `renderers.ibl.Ibl`) (background alpha 0). `regions`:
        an optional (H, W) id image of the same view (the label renderer's instances) whose boundaries are
        anti-aliased as well as the silhouette. `shadow_focus`: (centre, scale) in the camera frame that the
        lights' shadow maps cover (default: every item; see `renderers.pyrender_patches.focused_shadow_camera`)."""
        self._shadow_focus = shadow_focus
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

