"""Builds small real datasets for the dataset-tool tests (shared by test_manifest, test_check, ...).

Frames are tiny (64x48) but real: PNGs written with chocaff.core.images, rows and card with
chocaff.dataset.manifest, so the tools under test read exactly what `chocaff render` writes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from chocaff.core.classes import MASK_HAND, MASK_VALUE_BY_CATEGORY, Category
from chocaff.core.images import sha256_bytes, write_label_png, write_png
from chocaff.dataset.manifest import (
    FrameRecord,
    class_pixel_counts,
    visible_bbox,
    write_dataset_card,
    write_split_manifests,
)

W, H = 64, 48
CATEGORY_OF = {4: "box", 21: "box", 1: "nonstem", 29: "nonstem", 33: "stem", 10: "box", 0: "stem", 3: "box", 11: "stem"}


def draw_frame(object_id: int, category: str, box: tuple[int, int, int, int], arm: tuple[int, int, int, int] | None, seed: int,
               fill: int = 1):
    """(rgb, mask, affordance, label, depth) for one object rectangle and an optional arm rectangle.

    fill=2 draws an object that shows only contain pixels (to test the no-graspable flag)."""
    x, y, w, h = box
    aff = np.zeros((H, W), np.uint8)
    aff[max(y, 0) : y + h, max(x, 0) : x + w] = fill
    if Category.parse(category).is_open and w > 4 and h > 4:
        aff[max(y + 2, 0) : y + h - 2, max(x + 2, 0) : x + w - 2] = 2
    label = aff.copy()
    mask = np.where(aff > 0, MASK_VALUE_BY_CATEGORY[Category.parse(category)], 0).astype(np.uint8)
    if arm is not None:
        ax, ay, aw, ah = arm
        label[ay : ay + ah, ax : ax + aw] = 3
        mask[ay : ay + ah, ax : ax + aw] = MASK_HAND
    rgb = np.random.default_rng(seed).integers(0, 256, (H, W, 3), dtype=np.uint8)
    depth = np.where(mask > 0, 500 + object_id, 0).astype(np.uint16)
    return rgb, mask, aff, label, depth


def write_frame(root: Path, split: str, index: str, object_id: int, background: str, *,
                box=(20, 10, 16, 20), arm=(30, 25, 12, 10), category: str | None = None, fill: int = 1,
                location=(0.0, 1.0, 0.0)) -> FrameRecord:
    category = category or CATEGORY_OF.get(object_id, "box")
    rgb, mask, aff, label, depth = draw_frame(object_id, category, box, arm, int(index), fill)
    files, sha = {}, {}
    amodal = np.where(aff > 0, MASK_VALUE_BY_CATEGORY[Category.parse(category)], 0).astype(np.uint8)
    for kind, arr in (("rgb", rgb), ("mask", mask), ("affordance", aff), ("label", label), ("depth", depth), ("amodal", amodal)):
        rel = f"{split}/{kind}/{index}.png"
        data = write_label_png(root / rel, arr) if kind in ("affordance", "label") else write_png(root / rel, arr)
        files[kind], sha[kind] = rel, sha256_bytes(data)
    hidden = int(((aff > 0) & (mask == MASK_HAND)).sum())
    occ = 100.0 * hidden / max(int((aff > 0).sum()), 1)
    return FrameRecord(
        index=index, split=split, files=files, sha256=sha, object_id=object_id, category=category,
        grasp_id=object_id * 6 if arm else None, hand_side="right" if arm else None,
        grasp_type="natural" if arm else None, background=background,
        pose={"location_xyz": list(location), "pose_quaternion_wxyz": [1.0, 0.0, 0.0, 0.0]},
        class_pixels=class_pixel_counts(label), bbox_xywh=visible_bbox(label), occlusion_ratio=occ,
    )


#: A small CHOC-AFF-consistent dataset: (index, split, object, background[, box, arm]).
DEFAULT_FRAMES = [
    ("000001", "training", 29, "000016.png"),
    ("000002", "training", 0, "000003.png"),
    ("000003", "validation", 4, "000001.png"),
    ("000004", "validation", 33, "000016.png"),
    ("000005", "test_background", 29, "000009.png"),
    ("000006", "test_instances", 10, "000016.png"),
]


def build_dataset(root: Path, frames=DEFAULT_FRAMES, *, protocol="choc_aff", seed: int = 7,
                  config: dict | None = None) -> list[FrameRecord]:
    from chocaff.dataset.protocol import read_protocol

    proto = read_protocol(protocol) if isinstance(protocol, str) else protocol
    records = []
    for f in frames:
        kw = f[4] if len(f) > 4 else {}
        records.append(write_frame(root, f[1], f[0], f[2], f[3], **kw))
    write_split_manifests(root, records, splits=proto.splits)
    write_dataset_card(root, protocol=proto, records=records, config=config or {"renderer": "test", "size": [W, H]},
                       seed=seed)
    return records


#: A two-split protocol for the re-split tests (objects 4 and 10 held out, 33 dropped).
TWO_SPLITS = """
name = "two"
[[split]]
name = "train"
role = "training"
objects = "rest"
backgrounds = "all"
[[split]]
name = "heldout"
role = "test_instances"
objects = [4, 10]
backgrounds = "all"
[[drop]]
objects = [33]
"""


def tamper_rows(root: Path, split: str, change) -> None:
    """Edit a split's manifest rows as an attacker would and re-sign them (the card's manifest sha256s), so
    only the rows' content can give the attack away. Rows are read raw (`change` gets and returns JSON
    dicts): chocaff's own reader refuses rows that leave the dataset, which is what the tests check."""
    import json

    from chocaff.dataset.manifest import FrameRecord, dataset_card
    from chocaff.dataset.protocol import read_protocol
    from chocaff.core.atomic import write_json, write_jsonl

    def raw(s: str) -> list[dict]:
        path = root / s / "manifest.jsonl"
        return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]

    write_jsonl(root / split / "manifest.jsonl", [change(r) for r in raw(split)])
    card = json.loads((root / "dataset.json").read_text())
    proto = read_protocol(card["protocol"]["name"]) if isinstance(card.get("protocol"), dict) else None
    records = [FrameRecord.from_json(r) for s in card["splits"] for r in raw(s)]
    new = dataset_card(root, protocol=proto, records=records, config=card["config"], seed=card["seed"],
                       splits=card["splits"])
    write_json(root / "dataset.json", {**card, "sha256": new["sha256"]})
