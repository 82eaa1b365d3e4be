"""Manifest rows and the dataset card: what trainers and `chocaff check` read.

A FrameRecord is one frame of one split. Paths are relative to the dataset root
so a dataset can be moved or copied; sha256 per file lets a copy be verified.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from chocaff import atomic
from chocaff.errors import ChocaffError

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
        return cls(**row)


def write_manifest(path: "str | Path", records: "list[FrameRecord]") -> None:
    """Rows sorted by index, so the bytes do not depend on worker order."""
    rows = [r.to_json() for r in sorted(records, key=lambda r: r.index)]
    atomic.write_jsonl(path, rows)


def read_manifest(path: "str | Path") -> list[FrameRecord]:
    path = Path(path)
    if not path.is_file():
        raise ChocaffError("manifest not found", path)
    records = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            records.append(FrameRecord.from_json(json.loads(line)))
        except (json.JSONDecodeError, TypeError) as exc:
            raise ChocaffError(f"line {n}: bad manifest row ({exc})", path) from None
    return records
