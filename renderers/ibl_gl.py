"""pyrender hook for image-based lighting: its mesh shader swapped for `shaders/ibl.frag`, fed per frame.

Why a hook and not a fork: pyrender picks a program per primitive from its `ShaderProgramCache` and
binds it before setting its own uniforms, so a cache that hands out a subclass of its `ShaderProgram`
(compiled from pyrender's `mesh.vert` and our fragment shader, a superset of pyrender's `mesh.frag`) can
add the environment's uniforms and atlas texture at bind time; everything else (materials, lights,
shadow maps, blending) stays pyrender's. With no environment set the shader takes pyrender's own path.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from renderers.ibl import Ibl

SHADER_DIR = Path(__file__).resolve().parent / "shaders"


class IblState:
    """The environment of the frame being drawn, and its atlas texture on the GL context (one per key)."""

    def __init__(self) -> None:
        self.ibl: Ibl | None = None
        self._tex: int | None = None
        self._tex_key: str | None = None
        self.unit: int | None = None

    def atlas_texture(self) -> int:
        from OpenGL import GL

        ibl = self.ibl
        assert ibl is not None and ibl.atlas is not None
        if self._tex is None:
            self._tex = int(GL.glGenTextures(1))
        if self._tex_key != ibl.atlas_key or not ibl.atlas_key:
            data = np.ascontiguousarray(ibl.atlas, np.float32)
            GL.glBindTexture(GL.GL_TEXTURE_2D, self._tex)
            GL.glPixelStorei(GL.GL_UNPACK_ALIGNMENT, 1)
            GL.glTexImage2D(GL.GL_TEXTURE_2D, 0, GL.GL_RGB32F, data.shape[1], data.shape[0], 0, GL.GL_RGB,
                            GL.GL_FLOAT, data)
            GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_MIN_FILTER, GL.GL_LINEAR)
            GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_MAG_FILTER, GL.GL_LINEAR)
            GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_WRAP_S, GL.GL_REPEAT)
            GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_WRAP_T, GL.GL_CLAMP_TO_EDGE)
            self._tex_key = ibl.atlas_key
        return self._tex

    def delete(self) -> None:
        if self._tex is not None:
            from OpenGL import GL

            GL.glDeleteTextures(1, [self._tex])
        self._tex = self._tex_key = None


def install(renderer) -> IblState:
    """Give one pyrender `Renderer` the IBL-capable mesh shader; returns the state the caller sets per frame."""
    from pyrender.shader_program import ShaderProgram, ShaderProgramCache

    state = IblState()
    pyrender_dir = Path(ShaderProgramCache().shader_dir)

    class IblProgram(ShaderProgram):
        def _bind(self):
            super()._bind()
            _set_uniforms(self._program_id, state)

    class IblProgramCache(ShaderProgramCache):
        def get_program(self, vertex_shader, fragment_shader, geometry_shader=None, defines=None):
            if fragment_shader != "mesh.frag":
                return super().get_program(vertex_shader, fragment_shader, geometry_shader, defines)
            import OpenGL

            defines = dict(defines or {})
            key = ("ibl", OpenGL.contextdata.getContext(), tuple(sorted(defines.items())))
            prog = self._program_cache.get(key)
            if prog is None:
                prog = self._program_cache[key] = IblProgram(
                    str(pyrender_dir / vertex_shader), str(SHADER_DIR / "ibl.frag"), None, defines)
            return prog

    renderer._program_cache = IblProgramCache()
    return state


def _set_uniforms(program_id: int, state: IblState) -> None:
    from OpenGL import GL

    def loc(name: str) -> int:
        return GL.glGetUniformLocation(program_id, name)

    ibl = state.ibl
    GL.glUniform1i(loc("ibl_on"), 0 if ibl is None else 1)
    if ibl is None:
        return
    gain = np.asarray(ibl.gain, np.float32)
    GL.glUniform3fv(loc("ibl_sh"), 9, np.ascontiguousarray(np.asarray(ibl.sh, np.float32)))
    GL.glUniformMatrix3fv(loc("env_from_camera"), 1, GL.GL_TRUE,
                          np.ascontiguousarray(np.asarray(ibl.camera_from_env, np.float32).T))
    GL.glUniform3fv(loc("ibl_gain"), 1, gain)
    atlas = ibl.atlas if ibl.specular else None
    GL.glUniform1i(loc("ibl_specular"), 0 if atlas is None else 1)
    if atlas is not None:
        if state.unit is None:
            state.unit = int(GL.glGetIntegerv(GL.GL_MAX_TEXTURE_IMAGE_UNITS)) - 1
        GL.glActiveTexture(GL.GL_TEXTURE0 + state.unit)
        GL.glBindTexture(GL.GL_TEXTURE_2D, state.atlas_texture())
        GL.glUniform1i(loc("ibl_atlas"), state.unit)
        GL.glUniform1i(loc("ibl_bands"), int(atlas.shape[0] // (atlas.shape[1] // 2)))
        GL.glActiveTexture(GL.GL_TEXTURE0)
