"""Choosing the OpenGL platform (EGL or OSMesa) before OpenGL is imported.

PyOpenGL binds its platform at first import from PYOPENGL_PLATFORM, so this
module must run first in every process that renders (workers included).
"""

from __future__ import annotations

import atexit
import ctypes.util
import os
import sys
import weakref

from renderers.errors import RendererError

PLATFORMS = ("auto", "egl", "osmesa")


def _gl_imported() -> bool:
    return "OpenGL" in sys.modules or "pyrender" in sys.modules


def available(name: str) -> bool:
    """Whether the shared library for `name` can be found on this machine."""
    lib = {"egl": "EGL", "osmesa": "OSMesa"}[name]
    return ctypes.util.find_library(lib) is not None


def select(name: str = "auto") -> str:
    """Set PYOPENGL_PLATFORM for `name` (auto: EGL, then OSMesa) and return the platform used."""
    name = (name or "auto").lower()
    if name not in PLATFORMS:
        raise RendererError(f"unknown GL platform {name!r} (expected {', '.join(PLATFORMS)})")
    if name == "auto":
        current = os.environ.get("PYOPENGL_PLATFORM")
        if current in ("egl", "osmesa") and _gl_imported():
            return current
        name = next((p for p in ("egl", "osmesa") if available(p)), "")
        if not name:
            raise RendererError("no offscreen OpenGL found: install libegl1 (EGL) or libosmesa6 (OSMesa)")
    if _gl_imported() and os.environ.get("PYOPENGL_PLATFORM") != name:
        raise RendererError(
            f"OpenGL was already imported with platform {os.environ.get('PYOPENGL_PLATFORM')!r}; "
            f"cannot switch to {name!r} in the same process"
        )
    if not available(name):
        hint = "libegl1" if name == "egl" else "libosmesa6"
        raise RendererError(f"GL platform {name!r} requested but its library is missing (install {hint})")
    os.environ["PYOPENGL_PLATFORM"] = name
    return name


# ---------------------------------------------------------------- context lifetimes

#: Offscreen contexts this process holds, per platform (label and RGB renderers alike).
_LIVE: dict[str, int] = {"egl": 0, "osmesa": 0}
#: The renderers that own them (weakly: a renderer dropped without close() is no business of ours here).
_OWNERS: "weakref.WeakSet" = weakref.WeakSet()


def context_opened(platform: str, owner=None) -> None:
    """Record a new pyrender platform context (call once it is initialised); `owner`, an object with an
    idempotent close(), is closed at interpreter exit if it is still open then."""
    _LIVE[platform] += 1
    if owner is not None:
        _OWNERS.add(owner)


def close_context(ctx, platform: str) -> None:
    """Destroy a pyrender platform context without breaking the others of this process.

    pyrender's EGL `delete_context` calls eglTerminate, which invalidates every
    context on the shared display; a worker holds a label and an RGB renderer at
    once, so only the last EGL context to go may terminate the display. The
    context object's handles are cleared either way, so its __del__ (pyrender
    deletes the context again when the object is collected) has nothing left to
    destroy or terminate.
    """
    _LIVE[platform] -= 1
    if platform == "egl" and _LIVE["egl"] > 0:
        from OpenGL.EGL import EGL_NO_CONTEXT, EGL_NO_SURFACE, eglDestroyContext, eglMakeCurrent

        eglMakeCurrent(ctx._egl_display, EGL_NO_SURFACE, EGL_NO_SURFACE, EGL_NO_CONTEXT)
        eglDestroyContext(ctx._egl_display, ctx._egl_context)
        ctx._egl_context = ctx._egl_display = None
    else:
        ctx.delete_context()
        if platform == "osmesa":  # pyrender's __del__ would call OSMesaDestroyContext(NULL) once more
            ctx.delete_context = lambda: None


def close_all() -> None:
    """Close every renderer still open, then (with the last EGL context) terminate the display.

    Runs at interpreter exit (atexit, before modules are torn down): a renderer kept for the life of the
    process (`label_renderer.process_renderer`) would otherwise be destroyed by pyrender's __del__ during
    finalisation, in no fixed order and with half of PyOpenGL gone, which can crash the driver after the
    program's work is done (exit status 139 instead of 0)."""
    for owner in list(_OWNERS):
        try:
            owner.close()
        except Exception:  # noqa: BLE001 - at exit: a context the driver already lost must not hide the others
            pass
    _OWNERS.clear()


atexit.register(close_all)
