"""COCO export (pycocotools RLE masks), in two conventions:

* ``class`` (default): one annotation per class present per image (graspable, contain, arm), category ids
  = chocaff class ids, so a model's outputs map straight back to label values. A class mask may have several
  pieces (a graspable surface cut in two by a finger): it is the class's pixels, not an object.
* ``instance``: the detectron2 / mmdetection instance-segmentation convention, one annotation per object
  instance: the container (category box, nonstem or stem: its CHOC category) and the arm. An instance keeps
  its whole visible mask even when occlusion cuts it into pieces, as COCO annotates occluded objects: splitting
  it into connected components would teach a detector that one cup is several. Each container annotation
  carries its part masks (`parts`: graspable, contain, as RLE with areas), the part segmentation within the
  instance; tools that do not know the field ignore it.

Segmentations are compressed RLE with ``iscrowd = 0``: detectron2 and mmdetection train on such annotations
(``iscrowd = 1`` ones are ignored in training). detectron2 reads RLE only with ``INPUT.MASK_FORMAT=bitmask``
(its default, ``polygon``, fails on RLE).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable

import numpy as np

from chocaff.core.classes import CLASSES, Affordance, Category
from chocaff.core.errors import ChocaffError

if TYPE_CHECKING:
    from chocaff.dataset.manifest import FrameRecord

COCO_CLASSES = tuple(c for c in CLASSES if c.id != 0)
MODES = ("class", "instance")
#: Instance-mode category ids: CHOC category + 1 (COCO ids start at 1), then the arm.
INSTANCE_CATEGORIES: tuple[tuple[int, str, str], ...] = (
    *((int(c) + 1, c.label, "container") for c in Category),
    (len(Category) + 1, "arm", "arm"),
)
ARM_INSTANCE_ID = INSTANCE_CATEGORIES[-1][0]
PART_CLASSES = (int(Affordance.GRASPABLE), int(Affordance.CONTAIN))


def coco_categories(mode: str = "class") -> list[dict[str, Any]]:
    if mode == "instance":
        return [{"id": i, "name": n, "supercategory": s} for i, n, s in INSTANCE_CATEGORIES]
    return [{"id": c.id, "name": c.name, "supercategory": "affordance"} for c in COCO_CLASSES]


def _rle(mask: np.ndarray) -> tuple[dict[str, Any], int, list[float]]:
    """(COCO segmentation, area, bbox) of a boolean mask."""
    from pycocotools import mask as mask_utils

    rle = mask_utils.encode(np.asfortranarray(mask.astype(np.uint8)))
    seg = {"size": [int(v) for v in rle["size"]], "counts": rle["counts"].decode("ascii")}
    return seg, int(mask_utils.area(rle)), [float(v) for v in mask_utils.toBbox(rle)]


def _annotation(ann_id: int, image_id: int, category_id: int, mask: np.ndarray) -> dict[str, Any]:
    seg, area, bbox = _rle(mask)
    return {"id": ann_id, "image_id": image_id, "category_id": category_id, "segmentation": seg, "area": area,
            "bbox": bbox, "iscrowd": 0}


def label_annotations(label: np.ndarray, image_id: int, first_id: int) -> list[dict[str, Any]]:
    """Class mode: annotations (RLE, area, bbox) of every class present in one 0..3 label image."""
    out: list[dict[str, Any]] = []
    for c in COCO_CLASSES:
        m = label == c.id
        if m.any():
            out.append(_annotation(first_id + len(out), image_id, c.id, m))
    return out


def instance_annotations(label: np.ndarray, category: "Category | str", image_id: int, first_id: int) -> list[dict[str, Any]]:
    """Instance mode: the container (graspable | contain pixels, with its part masks) and the arm, if visible.

    A chocaff frame holds one container and at most one arm, so the label image alone says which pixels
    belong to which instance.
    """
    category = Category.parse(category)
    out = []
    container = np.isin(label, PART_CLASSES)
    if container.any():
        ann = _annotation(first_id, image_id, int(category) + 1, container)
        parts = {}
        for cid in PART_CLASSES:
            m = label == cid
            if m.any():
                seg, area, _ = _rle(m)
                parts[CLASSES[cid].name] = {"segmentation": seg, "area": area, "class_id": cid}
        ann["parts"] = parts
        out.append(ann)
    arm = label == int(Affordance.ARM)
    if arm.any():
        out.append(_annotation(first_id + len(out), image_id, ARM_INSTANCE_ID, arm))
    return out


def export_coco(root: "str | Path", *, split: str | None = None, mode: str = "class", progress: bool = False) -> dict[str, Any]:
    """The COCO dict for one split (or all splits, each image carrying its "split")."""
    from chocaff.dataset.reader import check_same_size, open_dataset

    if mode not in MODES:
        raise ChocaffError(f"unknown COCO mode {mode!r} (expected {' or '.join(MODES)})")
    ds = open_dataset(root)
    splits = [split] if split else list(ds.splits)
    records = [r for s in splits for r in ds.records(s)]
    items: Iterable[FrameRecord] = records
    if progress:
        from rich.progress import track

        items = track(records, description="exporting", transient=True)
    images: list[dict[str, Any]] = []
    annotations: list[dict[str, Any]] = []
    for image_id, r in enumerate(items, 1):
        if "label" not in r.files or "rgb" not in r.files:
            raise ChocaffError(f"frame {r.index} has no label or rgb file: nothing to export", ds.root / r.split / "manifest.jsonl")
        label = ds.read(r, "label")  # class values 0..3, or one line (chocaff.dataset.reader.read_kind)
        check_same_size({"rgb": ds.path(r, "rgb"), "label": ds.path(r, "label")})  # file_name inside the dataset too
        h, w = label.shape
        images.append(
            {
                "id": image_id,
                "file_name": r.files["rgb"],
                "width": int(w),
                "height": int(h),
                "split": r.split,
                "frame_index": r.index,
                "object_id": r.object_id,
                "category": r.category,
                "background": r.background,
            }
        )
        if mode == "instance":
            annotations += instance_annotations(label, r.category, image_id, len(annotations) + 1)
        else:
            annotations += label_annotations(label, image_id, len(annotations) + 1)
    return {
        "info": {
            "description": f"chocaff dataset {ds.root.name}" + (f", split {split}" if split else "") + f", {mode} annotations",
            "version": str(ds.card.get("chocaff_version", "")),
            "date_created": str(ds.card.get("created", "")),
        },
        "licenses": [],
        "images": images,
        "annotations": annotations,
        "categories": coco_categories(mode),
    }


def write_coco(root: "str | Path", out: "str | Path", **kw) -> dict[str, Any]:
    from chocaff.core import atomic

    coco = export_coco(root, **kw)
    atomic.write_text(out, json.dumps(coco, sort_keys=True, separators=(",", ":")) + "\n")
    return coco
