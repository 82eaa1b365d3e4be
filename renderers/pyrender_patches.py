"""pyrender internals the RGB renderer replaces: alpha blending, shadow map size, a single-sample framebuffer.

Why a module of its own: these reach into pyrender's private attributes, so they break when pyrender
changes; pyproject pins arcade-pyrender to the 0.1 line where they exist, and `check_pyrender_internals`
turns a rename into one clear line instead of an AttributeError mid-render.

Correct alpha. pyrender blends with glBlendFunc(SRC_ALPHA, ONE_MINUS_SRC_ALPHA), which also applies to the
alpha channel and squares it, so its RGBA is wrong for glass. `patch_alpha_blending` swaps pyrender's
module-level glBlendFunc for glBlendFuncSeparate(src, dst, ONE, ONE_MINUS_SRC_ALPHA): colours blend as
before, alpha composes with the "over" operator. Rendered over transparent black, the framebuffer then
holds premultiplied colour and true coverage (edges included), so straight rgb = colour / alpha.

No multisampling. pyrender's offscreen framebuffer is 4x multisampled, which under Mesa llvmpipe (CPU
rasterising) doubles the cost of the pass; it also reads back and linearises a depth image the renderer
never uses. `single_sample_offscreen` swaps, on one renderer instance only, pyrender's framebuffer set-up
for a single-sample one and its read-back for an RGBA-only read (edges are anti-aliased afterwards by
`renderers.antialias`).
"""

from __future__ import annotations

import numpy as np

from renderers.errors import RendererError

#: pyrender internals this module replaces; pyproject pins arcade-pyrender to the 0.1 line where they exist.
_PYRENDER_INTERNALS = ("_configure_main_framebuffer", "_delete_main_framebuffer", "_read_main_framebuffer",
                       "_get_light_cam_matrices")


def check_pyrender_internals() -> None:
    """Fail with one clear line, not an AttributeError mid-render, if a pyrender release renamed them."""
    import pyrender
    import pyrender.renderer as prr

    missing = [n for n in _PYRENDER_INTERNALS if not hasattr(prr.Renderer, n)]
    if not hasattr(prr, "glBlendFunc"):
        missing.append("renderer.glBlendFunc")
    if missing:
        raise RendererError(f"pyrender {getattr(pyrender, '__version__', '?')} lacks {', '.join(missing)}, which "
                            "the RGB renderer patches: install arcade-pyrender 0.1.x (pip install 'arcade-pyrender<0.2')")


def patch_alpha_blending() -> None:
    """Make pyrender compose alpha with the over operator (see the module docstring); idempotent."""
    import pyrender.renderer as prr
    from OpenGL import GL

    check_pyrender_internals()

    if getattr(prr.glBlendFunc, "_chocaff_over", False):
        return

    def blend(src, dst):
        GL.glBlendFuncSeparate(src, dst, GL.GL_ONE, GL.GL_ONE_MINUS_SRC_ALPHA)

    blend._chocaff_over = True  # type: ignore[attr-defined]  # the marker that stops a second patch (above)
    prr.glBlendFunc = blend


#: Side of the shadow maps of directional lights (pyrender's default, 2048, costs 16x the fill on a CPU
#: rasteriser; 512 over the object and the arm, under a metre across, is about 2 mm per texel, and
#: pyrender's 3x3 percentage-closer filter softens the rest).
SHADOW_MAP_SIZE = 512


def patch_shadow_map_size() -> None:
    """pyrender reads its shadow map size from module constants; set them (idempotent, process-wide: only
    this renderer draws shadows)."""
    import pyrender.light as prl
    import pyrender.renderer as prr

    prl.SHADOW_TEX_SZ = prr.SHADOW_TEX_SZ = SHADOW_MAP_SIZE


def single_sample_offscreen(renderer) -> None:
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




def focused_shadow_camera(renderer, focus) -> None:
    """Aim one pyrender `Renderer` instance's directional-light shadow cameras at `focus()`: a (centre, scale)
    pair (camera frame, metres) or None for pyrender's own choice (the whole scene's centroid and diagonal).

    Why: pyrender sizes a directional light's shadow map to every mesh in the scene, so adding meshes far away
    (clutter on the table) coarsens the shadow map over the held object and changes its self-shadowing; a
    shadow map aimed at the held object alone gives it the same shadows whatever else stands in the frame.
    pyrender's orthographic light camera keeps its proportions (xmag = scale, depth range 9.99 x scale)."""
    import types

    import numpy as _np
    from pyrender.light import DirectionalLight

    original = renderer._get_light_cam_matrices

    def light_cam_matrices(self, scene, light_node, flags):
        target = focus()
        light = light_node.light
        if target is None or not isinstance(light, DirectionalLight):
            return original(scene, light_node, flags)
        centre, s = target
        pose = scene.get_pose(light_node).copy()
        camera = light._get_shadow_camera(float(s))
        pose[:3, 3] = _np.asarray(centre, _np.float64) + pose[:3, 2] * float(s)  # upstream of the light
        return _np.linalg.inv(pose), camera.get_projection_matrix()

    renderer._get_light_cam_matrices = types.MethodType(light_cam_matrices, renderer)
