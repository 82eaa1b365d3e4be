"""GPU cache keys for the renderers.

A renderer lives for a whole worker process and uploads each mesh once per
key, so a key must name the mesh's content, not just its CHOC id: two runs in
one process (tests, a notebook, the in-process worker of `--workers 1`) may
mean different meshes by "object 29". The key is the id for people plus a
digest of the geometry, its UVs and (for a labelled mesh) its material record, whose texture entries carry
the maps' sha256 (`chocaff.mesh.usd_io`), computed once when the mesh is loaded: the same key always means
the same mesh drawn the same way.
"""

from __future__ import annotations

import hashlib

import numpy as np


def mesh_key(kind: str, ident: "int | str", mesh) -> str:
    """"object:29:<digest>" for `mesh` (a trimesh.Trimesh, or anything with .mesh that is one)."""
    import json

    tri = getattr(mesh, "mesh", mesh)
    h = hashlib.blake2b(digest_size=8)
    h.update(np.ascontiguousarray(tri.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(tri.faces, dtype=np.int64).tobytes())
    uv = getattr(tri.visual, "uv", None)
    if uv is not None:
        h.update(b"uv" + np.ascontiguousarray(uv, dtype=np.float64).tobytes())
    material = (getattr(mesh, "meta", None) or {}).get("material")
    if material:
        h.update(json.dumps(material, sort_keys=True, default=str).encode())
    return f"{kind}:{ident}:{h.hexdigest()}"
