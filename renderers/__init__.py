"""Offscreen OpenGL renderers for chocaff (pyrender on EGL or OSMesa).

Import `renderers.platform` and call `select()` before anything imports OpenGL;
the platform cannot change afterwards in the same process.
"""
