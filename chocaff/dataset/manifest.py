"""Manifest rows and the dataset card: what trainers and `chocaff check` read.

A FrameRecord is one frame of one split. Paths are relative to the dataset root
so a dataset can be moved or copied; sha256 per file lets a copy be verified.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field, is_dataclass
from datetime import datetime, timezone
from enum import Enum
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from chocaff.core import atomic
from chocaff.core.errors import ChocaffError
from chocaff.core.jsonio import iter_jsonl, read_json
from chocaff.core.limits import check_object_id
from chocaff.core.paths import relative_parts, safe_name

#: Image kinds a frame may carry, in manifest order.
FILE_KINDS: tuple[str, ...] = ("rgb", "mask", "affordance", "label", "depth", "amodal")
SPLITS: tuple[str, ...] = ("training", "validation", "test_background", "test_instances")


@dataclass(frozen=True)
class FrameRecord:
    index: str  # 6 digits, CHOC numbering
    split: str
    files: dict[str, str]  # kind -> path relative to the dataset root
    sha256: dict[str, str]  # kind -> hex digest of that file
    object_id: int
    category: str  # box | nonstem | stem
    grasp_id: int | None
    hand_side: str | None  # right | left | None (table-top)
    grasp_type: str | None  # bottom | natural | top | None
    background: str
    pose: dict[str, Any]  # the annotation's pose fields (+ alignment angle used)
    class_pixels: dict[str, int]  # class name -> pixel count in `label`
    bbox_xywh: list[int] | None  # visible object (graspable|contain) box, None if not visible
    occlusion_ratio: float  # percent of the amodal object hidden by the arm
    qc_iou: float | None = None  # rendered visible object vs CHOC object mask
    extra: dict[str, Any] = field(default_factory=dict)  # randomisation parameters etc.

    def to_json(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_json(cls, row: dict[str, Any]) -> "FrameRecord":
        """A row as written by to_json; TypeError naming the field when a row has the wrong shape
        (manifests travel with datasets and may be edited, so every field is checked at the door)."""
        if not isinstance(row, dict):
            raise TypeError(f"a row must be a JSON object, got {type(row).__name__}")
        problem = _row_problem(row)
        if problem:
            raise TypeError(problem)
        return cls(**row)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


#: field -> (test, what it must be) for every FrameRecord field.
_ROW_FIELDS: dict[str, tuple[Any, str]] = {
    "index": (lambda v: isinstance(v, str) and v.isdigit(), "a string of digits"),
    "split": (lambda v: isinstance(v, str), "a string"),
    "files": (lambda v: isinstance(v, dict) and all(isinstance(k, str) and isinstance(p, str) for k, p in v.items()),
              "an object of kind -> path strings"),
    "sha256": (lambda v: isinstance(v, dict) and all(isinstance(k, str) and isinstance(d, str) for k, d in v.items()),
               "an object of kind -> hex strings"),
    "object_id": (lambda v: _is_int(v) and v >= 0, "a non-negative integer"),
    "category": (lambda v: isinstance(v, str), "a string"),
    "grasp_id": (lambda v: v is None or _is_int(v), "an integer or null"),
    "hand_side": (lambda v: v is None or isinstance(v, str), "a string or null"),
    "grasp_type": (lambda v: v is None or isinstance(v, str), "a string or null"),
    "background": (lambda v: isinstance(v, str), "a string"),
    "pose": (lambda v: isinstance(v, dict), "an object"),
    "class_pixels": (lambda v: isinstance(v, dict) and all(isinstance(k, str) and _is_int(n) for k, n in v.items()),
                     "an object of class -> integer"),
    "bbox_xywh": (lambda v: v is None or (isinstance(v, list) and len(v) == 4 and all(_is_int(x) for x in v)),
                  "[x, y, w, h] integers or null"),
    "occlusion_ratio": (_is_num, "a number"),
    "qc_iou": (lambda v: v is None or _is_num(v), "a number or null"),
    "extra": (lambda v: isinstance(v, dict), "an object"),
}
_REQUIRED_FIELDS = frozenset(_ROW_FIELDS) - {"qc_iou", "extra"}


def _row_problem(row: dict[str, Any]) -> str | None:
    unknown = sorted(set(row) - set(_ROW_FIELDS))
    if unknown:
        return f"unknown fields {unknown}"
    missing = sorted(_REQUIRED_FIELDS - set(row))
    if missing:
        return f"missing fields {missing}"
    for name, value in row.items():
        test, what = _ROW_FIELDS[name]
        if not test(value):
            return f"field {name} must be {what}, got {value!r:.60}"
    return None


def write_manifest(path: "str | Path", records: "list[FrameRecord]") -> None:
    """Rows sorted by index, so the bytes do not depend on worker order."""
    rows = [r.to_json() for r in sorted(records, key=lambda r: r.index)]
    atomic.write_jsonl(path, rows)


def read_manifest(path: "str | Path") -> list[FrameRecord]:
    path = Path(path)
    records = []
    for n, row in iter_jsonl(path, "manifest"):
        try:
            records.append(FrameRecord.from_json(row))
        except (TypeError, AttributeError) as exc:
            raise ChocaffError(f"line {n}: bad manifest row ({exc})", path) from None
        r = records[-1]
        safe_name(r.split, f"line {n}: split", path)
        check_object_id(r.object_id, f"line {n}: object_id", path)
        for kind, rel in r.files.items():  # every reader (upgrade, export, crop, ...) gets rows inside the root
            relative_parts(rel, source=path, row=f"line {n}: frame {r.index}, {kind}")
    return records


# ---- split manifests and the dataset card -------------------------------------------------------

CARD_NAME = "dataset.json"
MANIFEST_NAME = "manifest.jsonl"
CARD_SCHEMA = 1


def manifest_path(root: "str | Path", split: str) -> Path:
    return Path(root) / split / MANIFEST_NAME


def write_split_manifests(
    root: "str | Path", records: "Iterable[FrameRecord]", *, splits: "Iterable[str] | None" = None
) -> dict[str, Path]:
    """Write `<root>/<split>/manifest.jsonl` for every split of `records` (and every name in `splits`,
    empty if it has no frames), rows in index order, and beside each the HuggingFace `datasets` metadata
    (chocaff.dataset.hf) so the split folders load there as they are. Returns split -> manifest path."""
    from chocaff.dataset.hf import write_split_metadata

    by_split: dict[str, list[FrameRecord]] = {s: [] for s in (splits or ())}
    for r in records:
        by_split.setdefault(r.split, []).append(r)
    out = {}
    for split, rows in by_split.items():
        dup = _duplicates(r.index for r in rows)
        if dup:
            raise ChocaffError(f"split {split}: frame indices repeated: {', '.join(dup[:10])}", manifest_path(root, split))
        out[split] = manifest_path(root, split)
        write_manifest(out[split], rows)
        write_split_metadata(root, split, sorted(rows, key=lambda r: r.index))
    return out


def _duplicates(items: "Iterable[str]") -> list[str]:
    seen: set[str] = set()
    dup: set[str] = set()
    for i in items:
        (dup if i in seen else seen).add(i)
    return sorted(dup)


def created_timestamp() -> str:
    """ISO-8601 UTC creation time; SOURCE_DATE_EPOCH (reproducible-builds convention) pins it."""
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    if epoch:
        try:
            t = datetime.fromtimestamp(int(epoch), tz=timezone.utc)
        except ValueError:
            raise ChocaffError(f"SOURCE_DATE_EPOCH must be an integer, got {epoch!r}") from None
    else:
        t = datetime.now(tz=timezone.utc).replace(microsecond=0)
    return t.isoformat().replace("+00:00", "Z")


def _json_safe(obj: Any) -> Any:
    """Configs hold Paths, tuples, enums and dataclasses; the card stores plain JSON."""
    if is_dataclass(obj) and not isinstance(obj, type):
        return _json_safe(asdict(obj))
    if isinstance(obj, dict):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, set, frozenset)):
        items = [_json_safe(v) for v in obj]
        return sorted(items, key=repr) if isinstance(obj, (set, frozenset)) else items
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, Enum):
        return obj.value if isinstance(obj.value, (int, str)) else obj.name
    if isinstance(obj, (str, int, float, bool)) or obj is None:
        return obj
    if hasattr(obj, "item") and callable(obj.item):  # numpy scalars
        return obj.item()
    return str(obj)


def protocol_json(protocol: Any) -> Any:
    """How a card records a protocol (its full definition, JSON-safe)."""
    if protocol is None or isinstance(protocol, (dict, str)):
        return protocol
    return _json_safe(protocol.to_json())


def dataset_card(
    root: "str | Path",
    *,
    protocol: Any,
    records: "Iterable[FrameRecord]",
    config: "dict[str, Any] | None",
    seed: "int | None",
    splits: "Iterable[str] | None" = None,
    extra: "dict[str, Any] | None" = None,
) -> dict[str, Any]:
    """The card as a dict (not written). Manifests must already be on disk: their sha256s go in.

    Integrity chain: the card holds the sha256 of every split manifest, and every manifest
    row holds the sha256 of each of its files, so one card verifies every file of a copy
    without a card that grows by hundreds of thousands of entries.
    """
    from chocaff import __version__
    from chocaff.core.classes import CLASSES
    from chocaff.core.images import sha256_file

    root = Path(root)
    records = list(records)
    if splits is None:
        splits = list(getattr(protocol, "splits", None) or [])
    names = list(splits) + sorted({r.split for r in records} - set(splits))
    counts = {s: 0 for s in names}
    class_pixels: dict[str, dict[str, int]] = {s: {c.name: 0 for c in CLASSES} for s in names}
    categories: dict[str, dict[str, int]] = {s: {} for s in names}
    objects: dict[str, set[int]] = {s: set() for s in names}
    backgrounds: dict[str, set[str]] = {s: set() for s in names}
    n_files = 0
    for r in records:
        counts[r.split] += 1
        for k, v in r.class_pixels.items():
            class_pixels[r.split][k] = class_pixels[r.split].get(k, 0) + int(v)
        categories[r.split][r.category] = categories[r.split].get(r.category, 0) + 1
        objects[r.split].add(int(r.object_id))
        backgrounds[r.split].add(r.background)
        n_files += len(r.files)
    sha = {}
    for s in names:
        mp = manifest_path(root, s)
        if not mp.is_file():
            raise ChocaffError("manifest missing: write the split manifests before the card", mp)
        sha[f"{s}/{MANIFEST_NAME}"] = sha256_file(mp)
    card = {
        "schema": CARD_SCHEMA,
        "chocaff_version": __version__,
        "created": created_timestamp(),
        "protocol": protocol_json(protocol),
        "splits": names,
        "counts": {**counts, "total": sum(counts.values())},
        "files": n_files,
        "categories": categories,
        "objects": {s: sorted(v) for s, v in objects.items()},
        "backgrounds": {s: sorted(v) for s, v in backgrounds.items()},
        "class_pixels": class_pixels,
        "classes": [{"id": c.id, "name": c.name, "colour": list(c.colour)} for c in CLASSES],
        "config": _json_safe(config or {}),
        "seed": seed,
        "sha256": sha,
    }
    if (root / HASH_LIST).is_file():  # files written beside the splits (a new-data run's CHOC root)
        sha[HASH_LIST] = sha256_file(root / HASH_LIST)
    state = read_run_state(root)
    if state is not None:  # the render that wrote these frames: planned vs written, failures
        card["completion"] = {k: state[k] for k in COMPLETION_FIELDS if k in state}
    if extra:
        card.update(_json_safe(extra))
    return card


def write_dataset_card(
    root: "str | Path",
    *,
    protocol: Any,
    records: "Iterable[FrameRecord]",
    config: "dict[str, Any] | None",
    seed: "int | None",
    splits: "Iterable[str] | None" = None,
    extra: "dict[str, Any] | None" = None,
) -> dict[str, Any]:
    """Write `<root>/dataset.json` atomically; return the card. Only "created" varies between
    identical runs, and SOURCE_DATE_EPOCH pins it."""
    from chocaff.dataset.hf import write_readme

    card = dataset_card(root, protocol=protocol, records=records, config=config, seed=seed, splits=splits, extra=extra)
    atomic.write_json(Path(root) / CARD_NAME, card)
    write_readme(root, card["splits"])
    return card


def read_dataset_card(root: "str | Path") -> dict[str, Any]:
    path = Path(root) / CARD_NAME
    if not path.is_file():
        if read_run_state(root) is not None:  # a render wrote here and was killed (or is running) before the card
            raise ChocaffError(incomplete_problem(root, {}) or "dataset card not found", Path(root))
        raise ChocaffError("dataset card not found (not a chocaff dataset?)", path)
    card = read_json(path, "dataset card", expect=dict)
    if not isinstance(card.get("splits"), list):
        raise ChocaffError("dataset card has no splits list", path)
    for s in card["splits"]:
        safe_name(s, "split", path)  # split names become folder names under the root
    for key in ("counts", "sha256", "config", "completion"):
        if card.get(key) is not None and not isinstance(card[key], dict):
            raise ChocaffError(f"dataset card field {key!r} must be an object, got {type(card[key]).__name__}", path)
    return card


# ---- per-frame statistics from a label image (pure) ---------------------------------------------


def class_pixel_counts(label: "np.ndarray") -> dict[str, int]:
    """Class name -> pixel count of a 0..3 label image (every class present as a key)."""
    from chocaff.core.classes import CLASSES

    counts = np.bincount(np.asarray(label, dtype=np.uint8).ravel(), minlength=256)
    return {c.name: int(counts[c.id]) for c in CLASSES}


def visible_bbox(label: "np.ndarray") -> list[int] | None:
    """[x, y, w, h] of the visible object (graspable or contain pixels), None when none is visible."""
    obj = (label == 1) | (label == 2)
    if not obj.any():
        return None
    ys = np.flatnonzero(obj.any(axis=1))
    xs = np.flatnonzero(obj.any(axis=0))
    return [int(xs[0]), int(ys[0]), int(xs[-1] - xs[0] + 1), int(ys[-1] - ys[0] + 1)]


# ---- did the run that wrote this dataset finish? --------------------------------------------------

#: `sha256sum` list of the files a run wrote outside the split folders (the CHOC root of new data), by the runner.
HASH_LIST = "files.sha256"
#: Written by the runner (chocaff.runner.driver) when a run starts ("running") and when it ends.
RUN_STATE = ".chocaff-journal/run.json"
#: The run-state fields a card copies (deterministic: a resumed run's card equals an uninterrupted one's).
COMPLETION_FIELDS = ("state", "expected", "written", "empty", "failed", "pending", "complete", "failures")
FINISHED = "finished"


def write_run_state(root: "str | Path", state: dict[str, Any]) -> None:
    """The runner's record of a run; with the command line that started it (when the CLI did), so `check`
    can say which command finishes it (chocaff.core.invocation)."""
    from chocaff.core.invocation import command_line

    command = command_line()
    atomic.write_json(Path(root) / RUN_STATE, {**state, **({"command": command} if command else {})})


def read_run_state(root: "str | Path") -> dict[str, Any] | None:
    """The runner's record of the last run into `root`, None when there is none (or it is unreadable)."""
    path = Path(root) / RUN_STATE
    if not path.is_file():
        return None
    try:
        state = read_json(path, "run state", expect=dict)
    except ChocaffError:
        return {"state": "unknown"}
    return state


def incomplete_problem(root: "str | Path", card: dict[str, Any], *, failures: bool = True) -> str | None:
    """Why the dataset at `root` is not the finished output of its run (None when it is).

    Unfinished: the runner's state file says a run into this folder is still running, was killed, or
    stopped (signal, full disk, --strict) with frames left to do; or the card says frames are pending.
    With `failures`, frames that failed (bad input, listed in failures.jsonl) count too.
    """
    from chocaff.core.invocation import again_hint

    state = read_run_state(root)
    done = card.get("completion") if isinstance(card.get("completion"), dict) else None
    again = again_hint((state or {}).get("command"))
    if state is not None and state.get("state") != FINISHED:
        how = {"running": "is still running or was killed", "disk full": "stopped: the disk was full",
               "interrupted": "was interrupted", "stopped": "stopped at a failed frame (--strict)"}
        why = how.get(str(state.get("state")), f"ended in state {state.get('state')!r}")
        return f"incomplete: the run that writes this dataset {why}; {_counts(state)}; {again}"
    if not card:  # the run's frames are done but it stopped before writing the card
        return f"incomplete: the run that writes this dataset stopped before writing its card; {_counts(state or {})}; {again}"
    if done is not None:
        if _int(done.get("pending")) > 0:
            return f"incomplete: {_counts(done)}; {again}"
        if failures and _int(done.get("failed")) > 0:
            return (f"{_int(done['failed'])} of {_int(done.get('expected'))} frames failed (listed in failures.jsonl "
                    "and the card); fix their inputs and run the same command again")
    return None


def _int(v: Any) -> int:
    return int(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else 0


def _counts(d: dict[str, Any]) -> str:
    expected, written = _int(d.get("expected")), _int(d.get("written"))
    # a run still going (or killed) has not counted what is present yet: no number rather than a wrong one
    parts = [f"{expected} frames expected" + (f", {written} present" if "written" in d else "")]
    if _int(d.get("failed")):
        parts.append(f"{_int(d['failed'])} failed")
    if d.get("pending") is not None:
        parts.append(f"{_int(d['pending'])} not rendered")
    return ", ".join(parts)
