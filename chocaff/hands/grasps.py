"""The grasp table: which hand holds which container how, and the hand+forearm meshes.

Bundled grasps (cad_labels/grasps/, written by `chocaff build-grasps`) and the
grasps of a CHOC release (grasps/grasp_datastructure.json + meshes/NNNN.glb)
are read into the same records, so the renderer never needs to know where a
grasp came from. A grasp mesh is expressed in its object's frame (metres, z up,
origin at the bottom centre of the object); the renderer turns object and hand
by `alignment_angle` about the object z axis before applying the annotation
pose (CHOC-FORMAT.md section 2).

Bundled numbering: ``grasp id = 6 * object_id + 3 * hand_side + grasp_type``
with hand_side 0 right / 1 left and grasp_type 0 bottom / 1 natural / 2 top.
CHOC's own ids follow another order (grasp 0 belongs to object 29), which is why
both tables carry `object_id` explicitly and readers must never derive it.
"""

from __future__ import annotations

from chocaff._compat import renamed

import functools
from pathlib import Path
from typing import Any

import trimesh

from chocaff.choc.tables import (ANGLE_TABLE, DEFAULT_SKIN_TONE, GRASP_TABLE, OBJECT_MAP, Grasp,  # noqa: F401 - re-exported
                                  grasps_dir, read_grasp_table, parse_grasp_table)
from chocaff.core.errors import ChocaffError
from chocaff.core.jsonio import read_json

# The tables themselves are CHOC's and read by chocaff.choc.tables (one search order, one parser).
TABLE_NAME = GRASP_TABLE
ANGLE_TABLE_NAME = ANGLE_TABLE
OBJECT_MAP_NAME = OBJECT_MAP


def bundled_id(object_id: int, hand_side: int, grasp_type: int) -> int:
    """The bundled grasp id of (object, hand, type); see the module docstring."""
    return 6 * int(object_id) + 3 * int(hand_side) + int(grasp_type)


def bundled_grasps_dir() -> Path:
    return grasps_dir(None)


def _mesh_path(folder: Path, grasp_id: int) -> Path:
    return folder / "meshes" / f"{int(grasp_id):04d}.glb"


@functools.lru_cache(maxsize=512)
def _load_mesh_cached(path: Path, mtime_ns: int, size: int) -> trimesh.Trimesh:
    try:
        loaded = trimesh.load(str(path), force="mesh", process=False)
    except Exception as exc:  # noqa: BLE001 -- trimesh raises many types for corrupt files
        raise ChocaffError(f"cannot read grasp mesh ({type(exc).__name__}: {exc})", path) from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ChocaffError("grasp mesh holds no triangles", path)
    loaded.vertices.flags.writeable = False
    loaded.faces.flags.writeable = False
    return loaded


def read_grasp_mesh(grasp_id: int, root: str | Path | None = None) -> trimesh.Trimesh:
    """The hand+forearm mesh of `grasp_id` in its object's frame (metres), cached per file.

    The cached arrays are read-only; callers that want to move the mesh get a copy
    from `mesh.copy()` or transform a new Trimesh built from its arrays.
    """
    folder = grasps_dir(root).resolve()
    path = _mesh_path(folder, grasp_id)
    if not path.is_file():
        raise ChocaffError(f"grasp mesh for grasp {grasp_id} not found", path)
    st = path.stat()
    return _load_mesh_cached(path, st.st_mtime_ns, st.st_size)


def grasp_extras(root: str | Path | None = None) -> dict[int, dict[str, Any]]:
    """The raw rows of a grasp table by id (bundled rows carry fingertip vertex ids, forearm direction, ...)."""
    folder = grasps_dir(root)
    raw = read_json(folder / TABLE_NAME, "grasp table")
    rows = raw.get("grasps", []) if isinstance(raw, dict) else raw  # checked by read_grasp_table first
    return {int(r.get("id", r.get("grasp_id"))): r for r in rows}


__getattr__ = renamed(__name__, {"load_grasp_mesh": "read_grasp_mesh", "load_grasp_table": "read_grasp_table"})  # 0.1's verbs, for one release
