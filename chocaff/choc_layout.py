"""Paths inside a CHOC download, and its object/grasp tables (CHOC-FORMAT.md section 1).

    ROOT/mixed-reality/{rgb,mask,depth,nocs,annotations}/b_000001_001000/000251.{png,json}

ROOT may be the download itself or its `mixed-reality/` folder. Indices are
1-based and written with 6 digits; batch folders hold blocks of 1000.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from chocaff.classes import GRASP_TYPES, HAND_SIDES, Category
from chocaff.errors import ChocaffError

MIXED_REALITY = "mixed-reality"
BATCH_SIZE = 1000
MAX_INDEX = 999_999
#: Per-frame folders and their file suffix.
KINDS: dict[str, str] = {"rgb": ".png", "mask": ".png", "depth": ".png", "nocs": ".png", "annotations": ".json",
                         "amodal": ".png"}
_BATCH_RE = re.compile(r"^b_(\d{6})_(\d{6})$")
_INDEX_RE = re.compile(r"^(\d{6})$")


def _index_int(i: "int | str") -> int:
    if isinstance(i, bool):
        raise ValueError(f"bad frame index {i!r}")
    try:
        n = int(i)
    except (TypeError, ValueError):
        raise ValueError(f"bad frame index {i!r}") from None
    if not 1 <= n <= MAX_INDEX:
        raise ValueError(f"frame index {n} out of range 1..{MAX_INDEX}")
    return n


def index_name(i: "int | str") -> str:
    """251 -> "000251"."""
    return f"{_index_int(i):06d}"


def batch_folder(i: "int | str") -> str:
    """251 -> "b_000001_001000"; 1001 -> "b_001001_002000"."""
    n = _index_int(i)
    start = (n - 1) // BATCH_SIZE * BATCH_SIZE + 1
    return f"b_{start:06d}_{start + BATCH_SIZE - 1:06d}"


def mixed_reality_dir(root: "str | Path") -> Path:
    """The `mixed-reality` folder of a CHOC root (or ROOT itself when it already is one)."""
    root = Path(root)
    if root.name == MIXED_REALITY and (root / "annotations").is_dir():
        return root
    return root / MIXED_REALITY


def frame_path(root: "str | Path", kind: str, i: "int | str") -> Path:
    """ROOT/mixed-reality/<kind>/<batch>/<index>.<png|json>."""
    if kind not in KINDS:
        raise ValueError(f"unknown CHOC folder {kind!r} (expected {', '.join(KINDS)})")
    return mixed_reality_dir(root) / kind / batch_folder(i) / (index_name(i) + KINDS[kind])


def check_root(root: "str | Path") -> Path:
    """The mixed-reality folder, or a ChocaffError saying what is missing."""
    mr = mixed_reality_dir(root)
    if not mr.is_dir():
        raise ChocaffError(f"not a CHOC root: no {MIXED_REALITY}/ folder", root)
    for kind in ("annotations", "mask"):
        if not (mr / kind).is_dir():
            raise ChocaffError(f"CHOC root lacks {MIXED_REALITY}/{kind}/", root)
    return mr


def list_indices(root: "str | Path", kind: str = "annotations") -> list[int]:
    """Every frame index present under ROOT/mixed-reality/<kind>/ (batch folders scanned, sorted)."""
    base = mixed_reality_dir(root) / kind
    if not base.is_dir():
        raise ChocaffError(f"CHOC folder {kind}/ not found", base)
    suffix = KINDS[kind]
    found: list[int] = []
    for batch in sorted(p for p in base.iterdir() if p.is_dir() and _BATCH_RE.match(p.name)):
        for f in batch.iterdir():
            if f.suffix == suffix and _INDEX_RE.match(f.stem):
                found.append(int(f.stem))
    return sorted(found)


# --------------------------------------------------------------------------- tables


@dataclass(frozen=True)
class ObjectInfo:
    id: int
    category: Category
    name: str
    width: float | None = None
    height: float | None = None
    depth: float | None = None


@dataclass(frozen=True)
class GraspInfo:
    id: int
    object_id: int
    hand_side: str  # right | left
    grasp_type: str  # bottom | natural | top


def _candidates(root: Path, name: str, sub: str) -> list[Path]:
    mr = mixed_reality_dir(root)
    return [mr / "extra" / sub / name, mr / "extra" / name, root / sub / name, root / name, mr / sub / name]


def find_table(root: "str | Path", name: str, sub: str) -> Path | None:
    """Where a CHOC root keeps `name` (several layouts are in circulation), None if absent."""
    for p in _candidates(Path(root), name, sub):
        if p.is_file():
            return p
    return None


def _load_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ChocaffError(f"cannot read JSON table ({exc.__class__.__name__}: {exc})", path) from None


def _enum(value: Any, names: tuple[str, ...], path: Path, what: str) -> str:
    if isinstance(value, str) and value.lower() in names:
        return value.lower()
    if isinstance(value, int) and not isinstance(value, bool) and 0 <= value < len(names):
        return names[value]
    raise ChocaffError(f"bad {what} {value!r} (expected {' / '.join(names)} or 0..{len(names) - 1})", path)


def read_grasp_table(path: "str | Path") -> dict[int, GraspInfo]:
    """A CHOC grasp_datastructure.json (`grasps[]`: id, object_id, hand_side 0/1, grasp_type 0/1/2)."""
    path = Path(path)
    data = _load_json(path)
    rows = data.get("grasps") if isinstance(data, dict) else None
    if not isinstance(rows, list):
        raise ChocaffError("grasp table has no 'grasps' list", path)
    out: dict[int, GraspInfo] = {}
    for n, row in enumerate(rows):
        try:
            gid, oid = int(row["id"]), int(row["object_id"])
        except (KeyError, TypeError, ValueError):
            raise ChocaffError(f"grasp row {n}: needs integer id and object_id", path) from None
        out[gid] = GraspInfo(gid, oid, _enum(row.get("hand_side"), HAND_SIDES, path, "hand_side"),
                             _enum(row.get("grasp_type"), GRASP_TYPES, path, "grasp_type"))
    return out


def read_object_table(path: "str | Path") -> dict[int, ObjectInfo]:
    """A CHOC object_datastructure.json (`objects[]`: id, category 0/1/2, name, width, height, depth)."""
    path = Path(path)
    data = _load_json(path)
    rows = data.get("objects") if isinstance(data, dict) else None
    if not isinstance(rows, list):
        raise ChocaffError("object table has no 'objects' list", path)
    out: dict[int, ObjectInfo] = {}
    for n, row in enumerate(rows):
        try:
            oid = int(row["id"])
            cat = Category.parse(row["category"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ChocaffError(f"object row {n}: needs id and category ({exc})", path) from None
        dims = {k: (float(row[k]) if isinstance(row.get(k), (int, float)) else None) for k in ("width", "height", "depth")}
        out[oid] = ObjectInfo(oid, cat, str(row.get("name", "")), **dims)
    return out


def load_grasp_table(root: "str | Path") -> dict[int, GraspInfo] | None:
    """The CHOC root's grasp table, None when the download has none."""
    p = find_table(root, "grasp_datastructure.json", "grasps")
    return None if p is None else read_grasp_table(p)


def load_object_table(root: "str | Path") -> dict[int, ObjectInfo] | None:
    p = find_table(root, "object_datastructure.json", "object_models")
    return None if p is None else read_object_table(p)
