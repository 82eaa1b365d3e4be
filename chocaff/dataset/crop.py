"""Object-centred crops by the thesis rule (Apicella 2024, section 4.3.3; CHOC-FORMAT.md section 3).

The rule, for an output of W x W pixels (W = 480 in the thesis):

1. A W x W window is centred on the object's bounding box and, where it leaves
   the image, slid back inside (never padded). No resizing happens.
2. A box larger than W on *both* sides is cropped exactly and resized to W x W
   (linear for RGB, nearest for labels, masks and depth): the thesis rule.
3. A box larger than W on only *one* side is ambiguous in the thesis (its release
   script crops the box itself, squashing the aspect ratio). Here, by default
   (``oversize="square"``), the window is the square of side max(w, h) centred on
   the box and slid inside the image, then resized: the object keeps its aspect
   ratio and gets context on its short side. Where that square is taller or
   wider than the image it is cut to the image on that axis (the only case that
   still changes the aspect ratio). ``oversize="box"`` reproduces the release
   script (crop the box, resize).
4. An image smaller than W on a side gets the largest square window that fits,
   resized up to W x W.

Centring is integral: the window starts at ``x + (w - W) // 2`` (floor), so for an
even difference the box sits exactly in the middle.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import cv2
import numpy as np

from chocaff.core.images import NEAREST
from chocaff.core.parallel import map_ordered

OVERSIZE_MODES = ("square", "box")


@dataclass(frozen=True)
class CropWindow:
    """A window in source-image pixels (x, y, width, height) and how it was chosen."""

    x: int
    y: int
    w: int
    h: int
    rule: str  # "window" (W x W, slid) | "box" (oversize: the box) | "square" (oversize: box squared) | "clamped"

    @property
    def xywh(self) -> list[int]:
        return [self.x, self.y, self.w, self.h]

    def resized(self, size: int) -> bool:
        return (self.w, self.h) != (size, size)


def _place(lo: int, extent: int, win: int, limit: int) -> int:
    """Start of a window of length `win` centred on [lo, lo+extent), slid inside [0, limit)."""
    start = lo + (extent - win) // 2
    return int(min(max(start, 0), limit - win))


def crop_window(bbox_xywh, image_wh, size: int, *, oversize: str = "square") -> CropWindow:
    """The crop window for an object box in an image (pure; see the module docstring for the rule)."""
    if oversize not in OVERSIZE_MODES:
        raise ValueError(f"oversize must be one of {OVERSIZE_MODES}, got {oversize!r}")
    if size <= 0:
        raise ValueError(f"crop size must be positive, got {size}")
    iw, ih = (int(v) for v in image_wh)
    x, y, w, h = (int(v) for v in bbox_xywh)
    # clip the box to the image: only its visible part can be cropped
    x0, y0, x1, y1 = max(x, 0), max(y, 0), min(x + w, iw), min(y + h, ih)
    if x1 <= x0 or y1 <= y0:
        raise ValueError(f"bounding box {list(bbox_xywh)} lies outside the {iw}x{ih} image")
    x, y, w, h = x0, y0, x1 - x0, y1 - y0

    side = min(size, iw, ih)
    if w <= side and h <= side:
        return CropWindow(_place(x, w, side, iw), _place(y, h, side, ih), side, side, "window" if side == size else "clamped")
    if oversize == "box" or (w > size and h > size):
        return CropWindow(x, y, w, h, "box")
    s = max(w, h)
    sw, sh = min(s, iw), min(s, ih)
    rule = "square" if (sw, sh) == (s, s) else "clamped"
    return CropWindow(_place(x, w, sw, iw), _place(y, h, sh, ih), sw, sh, rule)


def apply_crop(image: np.ndarray, window: CropWindow, size: int, *, nearest: bool) -> np.ndarray:
    """Cut `window` out of `image` and resize it to size x size when it is not already.

    nearest=True for anything holding ids or measurements (labels, masks, depth);
    False (bilinear) for RGB.
    """
    h_img, w_img = image.shape[:2]
    if window.x < 0 or window.y < 0 or window.x + window.w > w_img or window.y + window.h > h_img:
        raise ValueError(f"crop window {window.xywh} does not fit the {w_img}x{h_img} image")
    out = image[window.y : window.y + window.h, window.x : window.x + window.w]
    if window.resized(size):
        out = cv2.resize(out, (size, size), interpolation=NEAREST if nearest else cv2.INTER_LINEAR)
    return np.ascontiguousarray(out)


def crop_box_to_window(bbox_xywh, window: CropWindow, size: int) -> list[float]:
    """Map a source-pixel box into crop pixels (for annotations that are not re-derived from labels)."""
    sx, sy = size / window.w, size / window.h
    x, y, w, h = bbox_xywh
    return [(x - window.x) * sx, (y - window.y) * sy, w * sx, h * sy]


# ---- whole datasets (I/O) ---------------------------------------------------------------------

#: Kinds resampled with nearest neighbour (ids, masks and measurements); rgb is bilinear.
NEAREST_KINDS = frozenset({"mask", "affordance", "label", "depth", "amodal"})
_LABEL_KINDS = frozenset({"affordance", "label"})


def object_box_for_crop(ds, record) -> list[int] | None:
    """The box the window is centred on: the object in the affordance image (it includes the
    parts the hand hides, as the thesis crops do), else the manifest's visible box."""
    from chocaff.dataset.manifest import visible_bbox

    if "affordance" in record.files:
        return visible_bbox(ds.read(record, "affordance"))
    return record.bbox_xywh


def crop_frame(ds, record, out_root, size: int, *, oversize: str = "square"):
    """Crop every image of one frame into `out_root`; return its new FrameRecord (None: no object)."""
    import dataclasses
    from pathlib import Path

    from chocaff.core.images import write_label_png, write_png, sha256_bytes
    from chocaff.dataset.manifest import class_pixel_counts, visible_bbox

    box = object_box_for_crop(ds, record)
    if box is None:
        return None
    rgb_path = ds.path(record, "rgb") if "rgb" in record.files else None
    first = ds.read(record, "rgb" if rgb_path else next(iter(record.files)))
    window = crop_window(box, (first.shape[1], first.shape[0]), size, oversize=oversize)
    files, sha = {}, {}
    label_crop = None
    for kind, rel in record.files.items():
        img = first if (kind == "rgb" and rgb_path) else ds.read(record, kind)
        if img.shape[:2] != first.shape[:2]:
            from chocaff.core.errors import ChocaffError

            raise ChocaffError(f"{kind} is {img.shape[1]}x{img.shape[0]}, rgb is {first.shape[1]}x{first.shape[0]}", ds.path(record, kind))
        crop = apply_crop(img, window, size, nearest=kind in NEAREST_KINDS)
        new_rel = f"{record.split}/{kind}/{Path(rel).name}"
        data = write_label_png(Path(out_root) / new_rel, crop) if kind in _LABEL_KINDS else write_png(Path(out_root) / new_rel, crop)
        files[kind], sha[kind] = new_rel, sha256_bytes(data)
        if kind == "label":
            label_crop = crop
    extra = dict(record.extra)
    extra["crop"] = {"window_xywh": window.xywh, "rule": window.rule, "size": size, "object_box_xywh": list(box)}
    return dataclasses.replace(
        record,
        files=files,
        sha256=sha,
        class_pixels=class_pixel_counts(label_crop) if label_crop is not None else record.class_pixels,
        bbox_xywh=visible_bbox(label_crop) if label_crop is not None else None,
        extra=extra,
    )


_WORKER_DS: dict = {}


def _crop_one(src, out, size: int, oversize: str, record):
    """Worker-process entry: one frame, with the dataset opened once per process."""
    from chocaff.dataset.reader import open_dataset

    ds = _WORKER_DS.get(str(src))
    if ds is None:
        ds = _WORKER_DS[str(src)] = open_dataset(src)
    return record, crop_frame(ds, record, out, size, oversize=oversize)


def crop_dataset(src, out, size: int = 480, *, oversize: str = "square", progress: bool = True, workers: int = 1) -> dict:
    """Crop every frame of dataset `src` into a new dataset `out` (manifests + card).

    Frames without any object pixel cannot be centred and are left out; the card
    lists them under "crop" -> "skipped_no_object".
    """
    from pathlib import Path

    from chocaff.dataset.reader import open_dataset
    from chocaff.core.errors import ChocaffError
    from chocaff.dataset.manifest import write_dataset_card, write_split_manifests

    from chocaff.core.limits import check_side, check_workers

    check_side(size, "--size", lo=8)  # a W x W x 3 buffer per image: refused here, not by OpenCV's allocator
    check_workers(workers)
    src, out = Path(src), Path(out)
    if out.resolve() == src.resolve():
        raise ChocaffError("the crop output must be a different folder from the dataset", out)
    from chocaff.core.paths import refuse_linked_folders

    refuse_linked_folders(out)  # a planted link inside OUT must not redirect the crops elsewhere
    ds = open_dataset(src)
    records, skipped = [], []
    rows = ds.all_records()

    _WORKER_DS[str(src)] = ds  # in-process calls reuse the open dataset
    crop_one = partial(_crop_one, src, out, size, oversize)
    results = list(map_ordered(crop_one, rows, workers=workers, progress=progress, description="cropping",
                               chunksize=16, min_parallel=16))
    for r, new in results:
        if new is None:
            skipped.append(f"{r.split}/{r.index}")
        else:
            records.append(new)
    write_split_manifests(out, records, splits=ds.splits)
    config = {"source": ds.card.get("config"), "crop": {"size": size, "oversize": oversize}}
    return write_dataset_card(
        out,
        protocol=ds.card.get("protocol"),
        records=records,
        config=config,
        seed=ds.card.get("seed"),
        splits=ds.splits,
        extra={"crop": {"size": size, "oversize": oversize, "source_created": ds.card.get("created"),
                        "skipped_no_object": skipped}},
    )
