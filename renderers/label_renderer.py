"""Exact label, instance and depth rendering: one flat-shaded pass, no anti-aliasing.

Why not pyrender's own `Renderer`: its offscreen framebuffer is multisampled,
it lights and blends colours, and it rebuilds per-node state every frame. A
label image must contain only class ids, so this module uses pyrender only for
what it does well here -- creating the offscreen EGL / OSMesa context -- and
draws into its own *single-sample* framebuffer with an integer colour target
(RG8UI: red = class id, green = instance) written by a flat shader. Integer
targets cannot be blended or filtered, so every pixel is exactly one id.

NOCS maps come from the same pass: a second, float colour target (RGBA32F)
receives each item's normalised object coordinates, an affine function of the
mesh vertex (`RenderItem.nocs_from_mesh`) interpolated perspective-correctly, so
a pixel holds the NOCS of exactly the surface point its centre sees, with the
same coverage and z-buffer as the label pixel. Items without a NOCS frame (the
arm) write 0. The target is written only when "nocs" is asked for.

Speed: meshes are uploaded once per cache key (vertex buffer + face indices
sorted by label, one draw call per label), nothing is rebuilt per frame (only
a 4x4 uniform changes), the projection is flipped vertically so rows come back
top-down without a copy, and only the channels asked for are read back.

Pixel convention: pixel (col i, row j) is covered when its centre
(i + 0.5, j + 0.5) lies inside the projected triangle, with
u = fx x/z + cx, v = fy y/z + cy (OpenCV axes) -- the GL rasterisation rule
and the same pixel grid as Blender.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import trimesh

from renderers.types import LabelledGeometry, Pinhole
from renderers.errors import RendererError
from renderers.platform import close_context, context_opened

OUTPUTS = ("labels", "depth", "instance", "nocs")
#: Open renderers per platform in this process (EGL contexts share one display).

_VERTEX_SHADER = """
#version 330 core
layout(location = 0) in vec3 position;
uniform mat4 mvp;
uniform mat4 nocs_from_mesh;
out vec3 v_nocs;
void main() {
    gl_Position = mvp * vec4(position, 1.0);
    v_nocs = (nocs_from_mesh * vec4(position, 1.0)).xyz;
}
"""

_FRAGMENT_SHADER = """
#version 330 core
uniform uvec2 ids;
in vec3 v_nocs;
layout(location = 0) out uvec2 out_ids;
layout(location = 1) out vec4 out_nocs;
void main() { out_ids = ids; out_nocs = vec4(v_nocs, 1.0); }
"""


@dataclass(frozen=True)
class RenderItem:
    """One mesh to draw.

    key: GPU cache key -- the same key must always mean the same mesh (e.g.
    "object:29", "grasp:0"); its buffers are uploaded on first use only. Reusing a
    key for other content (vertices, faces or labels) raises RendererError; call
    `forget(key)` first. A mesh object is not copied: change it in place after
    its first draw and the cache does not notice.
    camera_from_mesh: 4x4, metres, OpenGL camera (x right, y up, looking down -z).
    class_id: None = the LabelledGeometry's per-face labels; else one id for all faces.
    nocs_from_mesh: 4x4 affine map from mesh coordinates to the NOCS value drawn
    (0..1 per channel inside the object's normalised box); None draws 0.
    """

    key: str
    mesh: "LabelledGeometry | trimesh.Trimesh"
    camera_from_mesh: np.ndarray
    class_id: int | None = None
    instance: int = 1
    nocs_from_mesh: np.ndarray | None = None


@dataclass(frozen=True)
class RenderResult:
    """labels/instance: (H,W) uint8, 0 = nothing; depth: (H,W) float32 camera z in metres, 0 = nothing;
    nocs: (H,W,3) float32 NOCS of the front-most surface (0 where nothing, or an item without a NOCS frame).

    A field is None when `render(..., outputs=...)` did not ask for it.
    """

    labels: np.ndarray | None
    depth: np.ndarray | None
    instance: np.ndarray | None
    nocs: np.ndarray | None = None

    def need(self, output: str) -> np.ndarray:
        """The output `output` ("labels", "depth", "instance" or "nocs"), which `render` must have been asked for."""
        value = getattr(self, output)
        if value is None:
            raise RendererError(f"render(..., outputs=...) did not ask for {output!r}")
        return value


@dataclass
class _GpuMesh:
    vao: int
    buffers: tuple[int, int]
    # (label, byte offset into the index buffer, index count), faces sorted by label
    ranges: tuple[tuple[int, int, int], ...]
    digest: str  # of the uploaded arrays: what the key stands for
    source: object  # the mesh object last drawn under the key (the same object needs no digest)


def projection_matrix(intr: Pinhole, znear: float, zfar: float, *, flip_y: bool = True) -> np.ndarray:
    """OpenGL projection of a pinhole camera (pyrender IntrinsicsCamera's), optionally flipped so
    that glReadPixels returns image rows top-down."""
    w, h = intr.width, intr.height
    p = np.zeros((4, 4))
    p[0, 0] = 2.0 * intr.fx / w
    p[0, 2] = 1.0 - 2.0 * intr.cx / w
    p[1, 1] = 2.0 * intr.fy / h
    p[1, 2] = 2.0 * intr.cy / h - 1.0
    p[2, 2] = (zfar + znear) / (znear - zfar)
    p[2, 3] = 2.0 * zfar * znear / (znear - zfar)
    p[3, 2] = -1.0
    if flip_y:
        p[1] *= -1.0
    return p


def _mesh_arrays(mesh: "LabelledGeometry | trimesh.Trimesh", class_id: int | None, key: str):
    if isinstance(mesh, LabelledGeometry):
        tri, labels = mesh.mesh, mesh.labels
    elif isinstance(mesh, trimesh.Trimesh):
        if class_id is None:
            raise RendererError(f"render item {key!r}: a plain mesh needs a class_id")
        tri, labels = mesh, np.zeros(len(mesh.faces), dtype=np.uint8)
    else:
        raise RendererError(f"render item {key!r}: expected a LabelledGeometry or trimesh.Trimesh, got {type(mesh).__name__}")
    vertices = np.ascontiguousarray(tri.vertices, dtype=np.float32)
    faces = np.asarray(tri.faces, dtype=np.uint32)
    order = np.argsort(labels, kind="stable")
    faces = np.ascontiguousarray(faces[order])
    sorted_labels = labels[order]
    ranges = []
    for lab in np.unique(sorted_labels):
        idx = np.flatnonzero(sorted_labels == lab)
        ranges.append((int(lab), int(idx[0]) * 3 * 4, int(idx.size) * 3))
    return vertices, faces, tuple(ranges)


def _content_digest(vertices: np.ndarray, faces: np.ndarray, ranges: tuple) -> str:
    """Digest of exactly what a mesh's GPU buffers hold (float32 vertices, label-sorted faces, label ranges)."""
    h = hashlib.blake2b(digest_size=16)
    for part in (vertices, faces, np.asarray(ranges, dtype=np.int64)):
        h.update(str(part.shape).encode())
        h.update(np.ascontiguousarray(part).tobytes())
    return h.hexdigest()


class LabelRenderer:
    """Offscreen exact renderer; create one per process and reuse it for every frame."""

    def __init__(self, intrinsics: Pinhole, *, platform: str = "auto", znear: float = 0.01, zfar: float = 20.0):
        from renderers.platform import select

        self.platform = select(platform)
        self.intrinsics = intrinsics
        self.znear, self.zfar = float(znear), float(zfar)
        self._proj = projection_matrix(intrinsics, self.znear, self.zfar).astype(np.float64)
        self._meshes: dict[str, _GpuMesh] = {}
        self._ctx = None
        self._create_context()
        self._init_gl()

    # ------------------------------------------------------------------ setup

    def _create_context(self) -> None:
        w, h = self.intrinsics.width, self.intrinsics.height
        try:
            if self.platform == "egl":
                from pyrender.platforms import egl

                device = egl.get_device_by_index(int(os.environ.get("EGL_DEVICE_ID", "0")))
                ctx = egl.EGLPlatform(w, h, device=device)
            else:
                from pyrender.platforms.osmesa import OSMesaPlatform

                ctx = OSMesaPlatform(w, h)
            ctx.init_context()
            ctx.make_current()
        except RendererError:
            raise
        except Exception as exc:  # noqa: BLE001 - driver errors come in many types
            raise RendererError(f"cannot create an offscreen {self.platform} OpenGL context ({exc.__class__.__name__}: {exc})") from None
        self._ctx = ctx
        context_opened(self.platform, self)

    def _init_gl(self) -> None:
        from OpenGL import GL
        from OpenGL.GL import shaders

        w, h = self.intrinsics.width, self.intrinsics.height
        self._program = shaders.compileProgram(
            shaders.compileShader(_VERTEX_SHADER, GL.GL_VERTEX_SHADER),
            shaders.compileShader(_FRAGMENT_SHADER, GL.GL_FRAGMENT_SHADER),
            validate=False,
        )
        self._u_mvp = GL.glGetUniformLocation(self._program, "mvp")
        self._u_ids = GL.glGetUniformLocation(self._program, "ids")
        self._u_nocs = GL.glGetUniformLocation(self._program, "nocs_from_mesh")

        self._fbo = GL.glGenFramebuffers(1)
        self._rb_colour, self._rb_depth, self._rb_nocs = GL.glGenRenderbuffers(3)
        GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, self._rb_colour)
        GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, GL.GL_RG8UI, w, h)  # single sample, integer
        GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, self._rb_nocs)
        GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, GL.GL_RGBA32F, w, h)  # single sample, float NOCS
        GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, self._rb_depth)
        GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, GL.GL_DEPTH_COMPONENT32F, w, h)
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, self._fbo)
        GL.glFramebufferRenderbuffer(GL.GL_FRAMEBUFFER, GL.GL_COLOR_ATTACHMENT0, GL.GL_RENDERBUFFER, self._rb_colour)
        GL.glFramebufferRenderbuffer(GL.GL_FRAMEBUFFER, GL.GL_COLOR_ATTACHMENT1, GL.GL_RENDERBUFFER, self._rb_nocs)
        GL.glFramebufferRenderbuffer(GL.GL_FRAMEBUFFER, GL.GL_DEPTH_ATTACHMENT, GL.GL_RENDERBUFFER, self._rb_depth)
        status = GL.glCheckFramebufferStatus(GL.GL_FRAMEBUFFER)
        if status != GL.GL_FRAMEBUFFER_COMPLETE:
            raise RendererError(f"offscreen framebuffer incomplete on {self.platform} (status {status:#x})")
        self._draw_ids_only = np.array([GL.GL_COLOR_ATTACHMENT0, GL.GL_NONE], dtype=np.uint32)
        self._draw_ids_nocs = np.array([GL.GL_COLOR_ATTACHMENT0, GL.GL_COLOR_ATTACHMENT1], dtype=np.uint32)
        GL.glDrawBuffers(2, self._draw_ids_only)
        GL.glReadBuffer(GL.GL_COLOR_ATTACHMENT0)

        GL.glViewport(0, 0, w, h)
        GL.glDisable(GL.GL_BLEND)
        GL.glDisable(GL.GL_DITHER)
        GL.glDisable(GL.GL_CULL_FACE)  # open containers show their inside
        GL.glDisable(GL.GL_MULTISAMPLE)
        GL.glEnable(GL.GL_DEPTH_TEST)
        GL.glDepthFunc(GL.GL_LESS)
        GL.glDepthMask(GL.GL_TRUE)
        GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
        GL.glUseProgram(self._program)
        self._clear_ids = np.zeros(4, dtype=np.uint32)

    # ------------------------------------------------------------------ meshes

    def _gpu_mesh(self, item: RenderItem) -> _GpuMesh:
        cached = self._meshes.get(item.key)
        if cached is not None and cached.source is item.mesh:
            return cached  # the per-worker caches hand over the same object every frame: no digest needed
        vertices, faces, ranges = _mesh_arrays(item.mesh, item.class_id, item.key)
        digest = _content_digest(vertices, faces, ranges)
        if cached is not None:
            if cached.digest != digest:
                raise RendererError(f"render cache key {item.key!r} reused for a different mesh (other vertices, faces or "
                                    "labels); forget() the key first or use another one")
            cached.source = item.mesh
            return cached
        from OpenGL import GL

        vao = GL.glGenVertexArrays(1)
        vbo, ebo = GL.glGenBuffers(2)
        GL.glBindVertexArray(vao)
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, vbo)
        GL.glBufferData(GL.GL_ARRAY_BUFFER, vertices.nbytes, vertices, GL.GL_STATIC_DRAW)
        GL.glEnableVertexAttribArray(0)
        GL.glVertexAttribPointer(0, 3, GL.GL_FLOAT, GL.GL_FALSE, 12, None)
        GL.glBindBuffer(GL.GL_ELEMENT_ARRAY_BUFFER, ebo)
        GL.glBufferData(GL.GL_ELEMENT_ARRAY_BUFFER, faces.nbytes, faces, GL.GL_STATIC_DRAW)
        GL.glBindVertexArray(0)
        gm = _GpuMesh(int(vao), (int(vbo), int(ebo)), ranges, digest, item.mesh)
        self._meshes[item.key] = gm
        return gm

    def cached_keys(self) -> tuple[str, ...]:
        return tuple(self._meshes)

    # ------------------------------------------------------------------ rendering

    def render(self, items: Sequence[RenderItem], *, outputs: Sequence[str] = OUTPUTS) -> RenderResult:
        """Draw `items` (depth-tested against each other) and read back the requested images."""
        if self._ctx is None:
            raise RendererError("LabelRenderer used after close()")
        unknown = set(outputs) - set(OUTPUTS)
        if unknown:
            raise ValueError(f"unknown outputs {sorted(unknown)} (expected {OUTPUTS})")
        from OpenGL import GL

        self._ctx.make_current()
        GL.glBindFramebuffer(GL.GL_FRAMEBUFFER, self._fbo)
        GL.glUseProgram(self._program)
        want_nocs = "nocs" in outputs
        GL.glDrawBuffers(2, self._draw_ids_nocs if want_nocs else self._draw_ids_only)
        GL.glClearBufferuiv(GL.GL_COLOR, 0, self._clear_ids)
        if want_nocs:
            GL.glClearBufferfv(GL.GL_COLOR, 1, np.zeros(4, dtype=np.float32))
        GL.glClearBufferfv(GL.GL_DEPTH, 0, np.ones(1, dtype=np.float32))
        for item in items:
            if not 0 <= int(item.instance) <= 255 or (item.class_id is not None and not 0 <= int(item.class_id) <= 255):
                raise ValueError(f"render item {item.key!r}: class_id and instance must be 0..255")
            gm = self._gpu_mesh(item)
            pose = np.asarray(item.camera_from_mesh, dtype=np.float64)
            if pose.shape != (4, 4) or not np.isfinite(pose).all():
                raise RendererError(f"render item {item.key!r}: camera_from_mesh must be a finite 4x4 matrix")
            mvp = (self._proj @ pose).astype(np.float32)
            GL.glUniformMatrix4fv(self._u_mvp, 1, GL.GL_TRUE, mvp)
            if want_nocs:
                nocs = np.zeros((4, 4)) if item.nocs_from_mesh is None else np.asarray(item.nocs_from_mesh, np.float64)
                if nocs.shape != (4, 4) or not np.isfinite(nocs).all():
                    raise RendererError(f"render item {item.key!r}: nocs_from_mesh must be a finite 4x4 matrix")
                GL.glUniformMatrix4fv(self._u_nocs, 1, GL.GL_TRUE, nocs.astype(np.float32))
            GL.glBindVertexArray(gm.vao)
            for label, offset, count in gm.ranges:
                cls = label if item.class_id is None else int(item.class_id)
                GL.glUniform2ui(self._u_ids, cls, int(item.instance))
                GL.glDrawElements(GL.GL_TRIANGLES, count, GL.GL_UNSIGNED_INT, GL.GLvoidp(offset))
        GL.glBindVertexArray(0)
        w, h = self.intrinsics.width, self.intrinsics.height
        labels = depth = instance = nocs_img = None
        if "labels" in outputs:
            labels = np.empty((h, w), dtype=np.uint8)
            GL.glReadPixels(0, 0, w, h, GL.GL_RED_INTEGER, GL.GL_UNSIGNED_BYTE, labels)
        if "instance" in outputs:
            instance = np.empty((h, w), dtype=np.uint8)
            GL.glReadPixels(0, 0, w, h, GL.GL_GREEN_INTEGER, GL.GL_UNSIGNED_BYTE, instance)
        if "depth" in outputs:
            d = np.empty((h, w), dtype=np.float32)
            GL.glReadPixels(0, 0, w, h, GL.GL_DEPTH_COMPONENT, GL.GL_FLOAT, d)
            depth = self._linear_depth(d)
        if want_nocs:
            nocs_img = np.empty((h, w, 3), dtype=np.float32)
            GL.glReadBuffer(GL.GL_COLOR_ATTACHMENT1)
            GL.glReadPixels(0, 0, w, h, GL.GL_RGB, GL.GL_FLOAT, nocs_img)
            GL.glReadBuffer(GL.GL_COLOR_ATTACHMENT0)
        return RenderResult(labels, depth, instance, nocs_img)

    def _linear_depth(self, d: np.ndarray) -> np.ndarray:
        """Window depth (0..1) -> camera z distance in metres; background (1.0) -> 0."""
        n, f = self.znear, self.zfar
        ndc = d.astype(np.float64) * 2.0 - 1.0
        with np.errstate(divide="ignore", invalid="ignore"):
            z = (2.0 * n * f) / (f + n - ndc * (f - n))
        z[d >= 1.0] = 0.0
        return z.astype(np.float32)

    # ------------------------------------------------------------------ teardown

    def forget(self, key: str) -> None:
        """Free one cached mesh (for long runs over many distinct meshes)."""
        gm = self._meshes.pop(key, None)
        if gm is not None and self._ctx is not None:
            from OpenGL import GL

            self._ctx.make_current()
            GL.glDeleteVertexArrays(1, [gm.vao])
            GL.glDeleteBuffers(2, list(gm.buffers))

    def close(self) -> None:
        if self._ctx is None:
            return
        from OpenGL import GL

        try:
            self._ctx.make_current()
            for key in list(self._meshes):
                self.forget(key)
            GL.glDeleteFramebuffers(1, [self._fbo])
            GL.glDeleteRenderbuffers(3, [self._rb_colour, self._rb_depth, self._rb_nocs])
            GL.glDeleteProgram(self._program)
        finally:
            close_context(self._ctx, self.platform)
            self._ctx = None

    def __enter__(self) -> "LabelRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


_PROCESS_RENDERERS: dict[tuple, LabelRenderer] = {}


def process_renderer(intrinsics: Pinhole, *, platform: str = "auto", znear: float = 0.01, zfar: float = 20.0) -> LabelRenderer:
    """The process-wide renderer for these settings (one GL context per worker process)."""
    key = (intrinsics, platform, znear, zfar)
    r = _PROCESS_RENDERERS.get(key)
    if r is None or r._ctx is None:
        r = _PROCESS_RENDERERS[key] = LabelRenderer(intrinsics, platform=platform, znear=znear, zfar=zfar)
    return r
