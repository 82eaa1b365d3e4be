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

import functools
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from chocaff.classes import GRASP_TYPES, HAND_SIDES
from chocaff.errors import ChocaffError

TABLE_NAME = "grasp_datastructure.json"
ANGLE_TABLE_NAME = "mapping_graspID_2_changeAngle.json"
OBJECT_MAP_NAME = "graspId_2_objectId.json"
_TABLES_DIR = Path(__file__).resolve().parent / "tables"

#: Skin tone given to grasps whose table has none (CHOC's MANO hands are untextured here).
DEFAULT_SKIN_TONE: tuple[float, float, float] = (0.80, 0.62, 0.50)


@dataclass(frozen=True)
class Grasp:
    """One row of a grasp table.

    `alignment_angle` (radians) turns object and hand together about the object z
    axis before the annotation pose, so that the forearm faces the camera side.
    `skin_tone` is linear-ish sRGB in 0..1, used as the arm's base colour.
    """

    id: int
    object_id: int
    hand_side: str  # "right" | "left"
    grasp_type: str  # "bottom" | "natural" | "top"
    alignment_angle: float
    skin_tone: tuple[float, float, float] = DEFAULT_SKIN_TONE

    @property
    def hand_index(self) -> int:
        return HAND_SIDES.index(self.hand_side)

    @property
    def type_index(self) -> int:
        return GRASP_TYPES.index(self.grasp_type)


def bundled_id(object_id: int, hand_side: int, grasp_type: int) -> int:
    """The bundled grasp id of (object, hand, type); see the module docstring."""
    return 6 * int(object_id) + 3 * int(hand_side) + int(grasp_type)


def bundled_grasps_dir() -> Path:
    from chocaff.assets import cad_labels_dir

    return cad_labels_dir() / "grasps"


def grasps_dir(root: str | Path | None = None) -> Path:
    """The folder holding grasp_datastructure.json for `root`.

    `root` may be None (bundled grasps), a CHOC root (grasps/ at its top, or under
    mixed-reality/extra/ as in the release archive), or a grasp folder itself.
    """
    if root is None:
        return bundled_grasps_dir()
    root = Path(root)
    for cand in (root, root / "grasps", root / "mixed-reality" / "extra" / "grasps", root / "extra" / "grasps"):
        if (cand / TABLE_NAME).is_file():
            return cand
    raise ChocaffError(f"no grasp table found (looked for {TABLE_NAME} in ., grasps/, mixed-reality/extra/grasps/)", root)


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ChocaffError("file not found", path) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ChocaffError(f"not valid JSON ({exc})", path) from None


def _angle_table(folder: Path) -> tuple[dict[int, float], Path | None]:
    """CHOC's per-grasp alignment angles, from beside the grasp table or above it."""
    for cand in (folder, folder.parent, folder.parent.parent, folder.parent.parent.parent):
        path = cand / ANGLE_TABLE_NAME
        if path.is_file():
            break
    else:
        path = _TABLES_DIR / ANGLE_TABLE_NAME  # the CHOC toolkit's table, bundled
    raw = _read_json(path)
    if not isinstance(raw, dict):
        raise ChocaffError("expected an object mapping grasp id to angle", path)
    try:
        return {int(k): float(v) for k, v in raw.items()}, path
    except (TypeError, ValueError):
        raise ChocaffError("grasp ids must be integers and angles numbers", path) from None


def _enum(value: Any, names: tuple[str, ...], what: str, path: Path, gid: Any) -> str:
    if isinstance(value, str) and value.strip().lower() in names:
        return value.strip().lower()
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool) and 0 <= int(value) < len(names):
        return names[int(value)]
    if isinstance(value, str) and value.strip().isdigit() and int(value) < len(names):
        return names[int(value)]
    raise ChocaffError(f"grasp {gid}: {what} {value!r} is not one of {', '.join(names)} (or 0..{len(names) - 1})", path)


def parse_grasp_table(raw: Any, path: Path, angles: dict[int, float] | None = None) -> dict[int, Grasp]:
    """Turn a grasp_datastructure.json document into records (pure; `path` only names errors)."""
    rows = raw.get("grasps") if isinstance(raw, dict) else raw
    if not isinstance(rows, list) or not rows:
        raise ChocaffError('expected {"grasps": [...]} with at least one grasp', path)
    table: dict[int, Grasp] = {}
    for row in rows:
        if not isinstance(row, dict):
            raise ChocaffError(f"grasp entry {row!r} is not an object", path)
        gid = row.get("id", row.get("grasp_id"))
        try:
            gid = int(gid)
            object_id = int(row["object_id"])
        except (KeyError, TypeError, ValueError):
            raise ChocaffError(f"grasp {gid!r}: needs integer 'id' and 'object_id'", path) from None
        if gid in table:
            raise ChocaffError(f"grasp id {gid} appears twice", path)
        for key in ("hand_side", "grasp_type"):
            if key not in row:
                raise ChocaffError(f"grasp {gid}: missing '{key}'", path)
        side = _enum(row["hand_side"], HAND_SIDES, "hand_side", path, gid)
        gtype = _enum(row["grasp_type"], GRASP_TYPES, "grasp_type", path, gid)
        if "alignment_angle" in row:
            angle = row["alignment_angle"]
        elif angles is not None and gid in angles:
            angle = angles[gid]
        else:
            raise ChocaffError(f"grasp {gid}: no alignment angle (neither in the table nor in {ANGLE_TABLE_NAME})", path)
        try:
            angle = float(angle)
        except (TypeError, ValueError):
            raise ChocaffError(f"grasp {gid}: alignment angle {angle!r} is not a number", path) from None
        if not math.isfinite(angle):
            raise ChocaffError(f"grasp {gid}: alignment angle is not finite", path)
        tone = row.get("skin_tone", DEFAULT_SKIN_TONE)
        try:
            tone_t = tuple(float(c) for c in tone)
        except (TypeError, ValueError):
            raise ChocaffError(f"grasp {gid}: skin_tone {tone!r} is not [r, g, b]", path) from None
        if len(tone_t) != 3 or not all(0.0 <= c <= 1.0 for c in tone_t):
            raise ChocaffError(f"grasp {gid}: skin_tone {tone!r} is not [r, g, b] in 0..1", path)
        table[gid] = Grasp(gid, object_id, side, gtype, angle, tone_t)  # type: ignore[arg-type]
    return dict(sorted(table.items()))


@functools.lru_cache(maxsize=8)
def _load_table_cached(folder: Path, mtime_ns: int, size: int) -> dict[int, Grasp]:
    path = folder / TABLE_NAME
    raw = _read_json(path)
    rows = raw.get("grasps") if isinstance(raw, dict) else raw
    needs_angles = isinstance(rows, list) and any(isinstance(r, dict) and "alignment_angle" not in r for r in rows)
    angles = _angle_table(folder)[0] if needs_angles else None
    return parse_grasp_table(raw, path, angles)


def load_grasp_table(root: str | Path | None = None) -> dict[int, Grasp]:
    """All grasps of the bundled library (root None) or of a CHOC root, by grasp id.

    Alignment angles come from each row's `alignment_angle` (bundled tables) or
    else from mapping_graspID_2_changeAngle.json (CHOC; next to the table, above
    it, or the copy of the toolkit's table shipped in chocaff/tables/).
    """
    folder = grasps_dir(root).resolve()
    path = folder / TABLE_NAME
    st = path.stat()
    return dict(_load_table_cached(folder, st.st_mtime_ns, st.st_size))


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


def load_grasp_mesh(grasp_id: int, root: str | Path | None = None) -> trimesh.Trimesh:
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
    raw = _read_json(folder / TABLE_NAME)
    rows = raw.get("grasps") if isinstance(raw, dict) else raw
    return {int(r.get("id", r.get("grasp_id"))): r for r in rows}
