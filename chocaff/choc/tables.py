"""The one reader of CHOC's tables: grasps, objects and grasp alignment angles.

A CHOC download keeps `grasp_datastructure.json`, `object_datastructure.json`
and `mapping_graspID_2_changeAngle.json` in one of several layouts (the release
archive's `mixed-reality/extra/...`, a flattened `grasps/` at the top, a grasp
folder handed over on its own). Every command that needs a table asks this
module, which searches ONE order (`search_folders`) for every table and says
which file it used (`TableSources`), so `render --grasps ROOT` and
`render --choc ROOT` can never place the same grasp with different angles.

Alignment angles: a grasp row's own `alignment_angle` (bundled tables) wins;
else the source's angle table; else the CHOC toolkit's table shipped in
`chocaff/choc/data/` (MIT), which is CHOC's own (288 grasps).
"""

from __future__ import annotations

from chocaff._compat import renamed

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from chocaff.core.classes import GRASP_TYPES, HAND_SIDES, Category
from chocaff.core.errors import ChocaffError
from chocaff.core.jsonio import as_integer, as_number, as_numbers, read_json
from chocaff.core.limits import check_grasp_id, check_object_id
from chocaff.core.vectors import vec3

GRASP_TABLE = "grasp_datastructure.json"
OBJECT_TABLE = "object_datastructure.json"
ANGLE_TABLE = "mapping_graspID_2_changeAngle.json"
OBJECT_MAP = "graspId_2_objectId.json"
#: The CHOC toolkit's alignment-angle table (CHOC dataset toolkit, MIT), used when a source has none.
TOOLKIT_ANGLE_TABLE = Path(__file__).resolve().parent / "data" / ANGLE_TABLE
#: The sub-folder each table lives in, in the release layout.
_SUBFOLDER = {GRASP_TABLE: "grasps", ANGLE_TABLE: "grasps", OBJECT_MAP: "grasps", OBJECT_TABLE: "object_models"}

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


@dataclass(frozen=True)
class ObjectInfo:
    """One row of an object table (dimensions in metres, None where the table has none)."""

    id: int
    category: Category
    name: str
    width: float | None = None
    height: float | None = None
    depth: float | None = None


# --------------------------------------------------------------------------- where tables are


def search_folders(root: "str | Path", table: str) -> list[Path]:
    """Folders searched for `table` under `root`, in order (the same order for every table).

    `root` may be a CHOC root, its `mixed-reality/` folder, a grasp folder or a
    folder holding the table itself.
    """
    root = Path(root)
    sub = _SUBFOLDER.get(table, "")
    mr = root if root.name == "mixed-reality" else root / "mixed-reality"
    order = [root, root / sub, mr / "extra" / sub, mr / "extra", root / "extra" / sub, root / "extra", mr / sub]
    if table == ANGLE_TABLE:
        order.append(root.parent)  # the CHOC toolkit keeps it beside the download; a grasp folder's parent
    seen: list[Path] = []
    for folder in order:
        if folder not in seen:
            seen.append(folder)
    return seen


def find_table(root: "str | Path", table: str) -> Path | None:
    """The first `table` file in `search_folders(root, table)`, None if absent."""
    for folder in search_folders(root, table):
        if (folder / table).is_file():
            return folder / table
    return None


def grasps_dir(root: "str | Path | None" = None) -> Path:
    """The folder holding the grasp table of `root` (None: the bundled grasps); meshes are in its `meshes/`."""
    if root is None:
        from chocaff.core.assets import cad_labels_dir

        return cad_labels_dir() / "grasps"
    path = find_table(root, GRASP_TABLE)
    if path is None:
        raise ChocaffError(f"no grasp table found (looked for {GRASP_TABLE} in "
                           f"{', '.join(str(f) for f in search_folders(root, GRASP_TABLE))})", root)
    return path.parent


# --------------------------------------------------------------------------- parsing (pure)


def _enum(value: Any, names: tuple[str, ...], what: str, path: Path, gid: Any) -> str:
    if isinstance(value, str) and value.strip().lower() in names:
        return value.strip().lower()
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool) and 0 <= int(value) < len(names):
        return names[int(value)]
    if isinstance(value, str) and value.strip().isdigit() and int(value) < len(names):
        return names[int(value)]
    raise ChocaffError(f"grasp {gid}: {what} {value!r} is not one of {', '.join(names)} (or 0..{len(names) - 1})", path)


def parse_angle_table(raw: Any, path: Path) -> dict[int, float]:
    """grasp id -> alignment angle (radians) from a mapping_graspID_2_changeAngle.json document."""
    if not isinstance(raw, dict):
        raise ChocaffError("expected an object mapping grasp id to angle", path)
    table = {}
    for k, v in raw.items():
        try:
            gid = int(k)
        except (TypeError, ValueError):
            raise ChocaffError(f"grasp id {k!r} is not an integer", path) from None
        table[check_grasp_id(gid, "grasp id", path)] = as_number(v, path, str(k), "alignment angle of grasp")
    return table


def parse_grasp_table(raw: Any, path: Path, angles: Mapping[int, float] | None = None) -> dict[int, Grasp]:
    """Turn a grasp_datastructure.json document into records (pure; `path` only names errors)."""
    rows = raw.get("grasps") if isinstance(raw, dict) else raw
    if not isinstance(rows, list) or not rows:
        raise ChocaffError('expected {"grasps": [...]} with at least one grasp', path)
    table: dict[int, Grasp] = {}
    for row in rows:
        if not isinstance(row, dict):
            raise ChocaffError(f"grasp entry {row!r} is not an object", path)
        gid = row.get("id", row.get("grasp_id"))
        if gid is None or "object_id" not in row:
            raise ChocaffError(f"grasp {gid!r}: needs integer 'id' and 'object_id'", path)
        gid = check_grasp_id(as_integer(gid, path, "id", "grasp field"), "grasp id", path)
        object_id = check_object_id(as_integer(row["object_id"], path, "object_id", f"grasp {gid}: field"),
                                    f"grasp {gid}: object_id", path)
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
            raise ChocaffError(f"grasp {gid}: no alignment angle (neither in the table nor in {ANGLE_TABLE})", path)
        angle = as_number(angle, path, "alignment_angle", f"grasp {gid}: field")
        tone = row.get("skin_tone", list(DEFAULT_SKIN_TONE))
        tone_t = as_numbers(tone, 3, path, "skin_tone", f"grasp {gid}: field")
        if not all(0.0 <= c <= 1.0 for c in tone_t):
            raise ChocaffError(f"grasp {gid}: skin_tone {tone!r} is not [r, g, b] in 0..1", path)
        table[gid] = Grasp(gid, object_id, side, gtype, angle, vec3(tone_t))
    return dict(sorted(table.items()))


def parse_object_table(raw: Any, path: Path) -> dict[int, ObjectInfo]:
    """An object_datastructure.json document (`objects[]`: id, category 0/1/2, name, width, height, depth)."""
    rows = raw.get("objects") if isinstance(raw, dict) else None
    if not isinstance(rows, list):
        raise ChocaffError("object table has no 'objects' list", path)
    out: dict[int, ObjectInfo] = {}
    for n, row in enumerate(rows):
        if row is None:  # a generated root's table keeps list position == id, null where no object has that id
            continue
        try:
            oid = int(row["id"])
            cat = Category.parse(row["category"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ChocaffError(f"object row {n}: needs id and category ({exc})", path) from None
        oid = check_object_id(as_integer(row["id"], path, "id", f"object row {n}: field"), f"object row {n}: id", path)
        dims = {k: (None if row.get(k) is None else as_number(row[k], path, k, f"object row {n}: field"))
                for k in ("width", "height", "depth")}
        out[oid] = ObjectInfo(oid, cat, str(row.get("name", "")), **dims)
    return out


# --------------------------------------------------------------------------- loading (I/O)


@dataclass(frozen=True)
class AngleTable:
    """Alignment angles and the file they came from (recorded in the run report)."""

    angles: Mapping[int, float]
    path: Path

    @property
    def bundled(self) -> bool:
        return self.path == TOOLKIT_ANGLE_TABLE


@functools.lru_cache(maxsize=16)
def _read_angles(path: Path, mtime_ns: int, size: int) -> dict[int, float]:
    return parse_angle_table(read_json(path, "alignment-angle table"), path)


def read_angle_table(root: "str | Path | None" = None) -> AngleTable:
    """The alignment angles of `root` (a CHOC root or grasp folder), else CHOC's own (the toolkit's table)."""
    path = find_table(root, ANGLE_TABLE) if root is not None else None
    path = (path or TOOLKIT_ANGLE_TABLE).resolve()
    st = path.stat() if path.is_file() else None
    if st is None:
        raise ChocaffError("alignment-angle table not found", path)
    return AngleTable(dict(_read_angles(path, st.st_mtime_ns, st.st_size)), path)


@functools.lru_cache(maxsize=8)
def _read_grasps(path: Path, mtime_ns: int, size: int, angle_path: Path | None) -> dict[int, Grasp]:
    raw = read_json(path, "grasp table")
    angles = None
    if angle_path is not None:
        st = angle_path.stat()
        angles = _read_angles(angle_path, st.st_mtime_ns, st.st_size)
    return parse_grasp_table(raw, path, angles)


def _needs_angles(path: Path) -> bool:
    raw = read_json(path, "grasp table")
    rows = raw.get("grasps") if isinstance(raw, dict) else raw
    return isinstance(rows, list) and any(isinstance(r, dict) and "alignment_angle" not in r for r in rows)


def read_grasp_table(root: "str | Path | None" = None) -> dict[int, Grasp]:
    """All grasps of the bundled library (root None) or of a CHOC root / grasp folder, by grasp id."""
    folder = grasps_dir(root).resolve()
    path = folder / GRASP_TABLE
    # angles are searched from the root the user named, exactly as `render --choc ROOT` does
    angle_path = read_angle_table(root).path if _needs_angles(path) else None
    st = path.stat()
    return dict(_read_grasps(path, st.st_mtime_ns, st.st_size, angle_path))


def read_object_table(root: "str | Path") -> dict[int, ObjectInfo] | None:
    """The CHOC root's object table, None when the download has none."""
    path = find_table(root, OBJECT_TABLE)
    return None if path is None else parse_object_table(read_json(path, "object table"), path)


def table_sources(root: "str | Path | None") -> dict[str, str]:
    """Which file each table of `root` comes from ("" when absent): recorded in the report and card."""
    out: dict[str, str] = {}
    for name in (GRASP_TABLE, OBJECT_TABLE):
        p = (grasps_dir(None) / name if name == GRASP_TABLE else None) if root is None else find_table(root, name)
        out[name] = "" if p is None or not p.is_file() else str(p.resolve())
    out[ANGLE_TABLE] = str(read_angle_table(root).path)
    return out


__getattr__ = renamed(__name__, {"load_angle_table": "read_angle_table", "load_grasp_table": "read_grasp_table",  # 0.1's verbs,
                                  "load_object_table": "read_object_table"})  # for one release
