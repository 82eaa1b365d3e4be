"""The torch Dataset: manifest rows -> thesis crop -> resize -> (augment) -> (transform) -> normalised tensors.

`full_frame=True` skips the crop, the resize and the normalisation: the frame as its files hold it, for
pipelines that bring their own (`transform`, a callable applied to image and label together, is where).

Frames are decoded in `__getitem__` (inside loader workers) and dropped once
collated: nothing beyond the current batches is held in memory.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from chocaff.acanet.augment import augment, normalise, resize
from chocaff.core.errors import ChocaffError

try:  # the model/metrics work without torch; only the Dataset needs it
    import torch
    from torch.utils.data import Dataset as _TorchDataset
except ImportError:  # pragma: no cover - exercised only without the [train] extra
    torch = None  # type: ignore[assignment]  # mypy checks with torch installed; this runs without it
    _TorchDataset = object  # type: ignore[misc, assignment]  # without torch: a plain base class

#: Thesis crop window side (pixels of the original frame) before resizing to the network input.
THESIS_CROP = 480


@dataclass(frozen=True)
class FrameView:
    """One frame as the network sees it: the thesis crop at crop resolution."""

    rgb: np.ndarray  # (C,C,3) uint8
    label: np.ndarray  # (C,C) uint8 class ids


def thesis_crop(rgb: np.ndarray, label: np.ndarray, bbox_xywh: "list[int] | None", crop: int) -> FrameView:
    """Object-centred square window (chocaff.dataset.crop, the thesis rule); image centre if no object is visible."""
    from chocaff.dataset.crop import apply_crop, crop_window

    h, w = label.shape
    if bbox_xywh is None or bbox_xywh[2] <= 0 or bbox_xywh[3] <= 0:
        bbox_xywh = [w // 2, h // 2, 1, 1]
    window = crop_window(bbox_xywh, (w, h), crop)
    return FrameView(apply_crop(rgb, window, crop, nearest=False), apply_crop(label, window, crop, nearest=True))


def frame_seed(seed: int, epoch: int, index: str) -> np.random.Generator:
    """Augmentation draws per (run seed, epoch, frame): independent of worker count and order."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(epoch), int(index)]))


#: A joint transform: (rgb (H,W,3) uint8, label (H,W) uint8) -> (image, label), numpy arrays or tensors.
JointTransform = Callable[[np.ndarray, np.ndarray], "tuple[Any, Any]"]


class AffordanceDataset(_TorchDataset):
    """One split of a chocaff dataset as {"image", "label", "i"} items.

    Thesis mode (default): the object-centred crop of side `crop`, resized to `size`, thesis augmentation when
    `train`, then `transform`, then ImageNet normalisation: image (3,size,size) float32, label (size,size) int64.
    Full-frame mode: the whole frame, thesis augmentation only when `train`, then `transform`: image (3,H,W)
    uint8 (torchvision's layout for uint8 images), label (H,W) int64 class ids, values as in the files.

    `transform(rgb, label)` sees numpy arrays (H,W,3) uint8 and (H,W) uint8 and must return the pair, moved
    together (a flip, a crop, a rescale with nearest labels). Numpy results are converted as above (normalised
    in thesis mode); tensors are returned as the transform made them.
    """

    def __init__(self, root: "str | Path", split: str, *, size: "int | None" = None, crop: int = THESIS_CROP,
                 train: bool = False, seed: int = 0, full_frame: bool = False,
                 transform: "JointTransform | None" = None) -> None:
        from chocaff.dataset.reader import open_dataset

        if torch is None:
            raise ChocaffError("torch is not installed: pip install 'chocaff[train]'")
        if size is None and not full_frame:
            raise ChocaffError("AffordanceDataset needs size= (the network input side) unless full_frame=True")
        if transform is not None and not callable(transform):
            raise ChocaffError(f"transform must be a callable (rgb, label) -> (image, label), got {type(transform).__name__}")
        self.dataset = open_dataset(root)
        self.split = split
        self.records = self.dataset.records(split)
        self.size = None if size is None else int(size)
        self.crop = int(crop)
        self.train = train
        self.seed = int(seed)
        self.full_frame = bool(full_frame)
        self.transform = transform
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        """Call before building each epoch's loader iterator (workers copy the dataset then)."""
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.records)

    def view(self, i: int) -> FrameView:
        """The frame's thesis crop (the whole frame in full-frame mode), before resizing."""
        rec = self.records[i]
        rgb = self.dataset.read(rec, "rgb")
        label = self.dataset.read(rec, "label")
        if rgb.shape[:2] != label.shape:
            raise ChocaffError(f"rgb {rgb.shape[1]}x{rgb.shape[0]} and label {label.shape[1]}x{label.shape[0]} differ",
                               self.dataset.path(rec, "label"))
        if self.full_frame:
            return FrameView(rgb, label)
        return thesis_crop(rgb, label, rec.bbox_xywh, self.crop)

    def __getitem__(self, i: int) -> dict:
        v = self.view(i)
        rgb, label = v.rgb, v.label
        if not self.full_frame and self.size is not None:  # size is None only with full_frame (__init__)
            rgb = resize(rgb, (self.size, self.size), nearest=False)
            label = resize(label, (self.size, self.size), nearest=True)
        if self.train:
            rgb, label = augment(rgb, label, frame_seed(self.seed, self.epoch, self.records[i].index))
        if self.transform is not None:
            rgb, label = self.transform(rgb, label)
        return {"image": self._image_tensor(rgb), "label": self._label_tensor(label), "i": i}

    def _image_tensor(self, rgb: Any):
        if isinstance(rgb, torch.Tensor):
            return rgb
        rgb = np.ascontiguousarray(rgb)
        if self.full_frame:
            return torch.from_numpy(np.ascontiguousarray(rgb.transpose(2, 0, 1)))
        return torch.from_numpy(normalise(rgb))

    @staticmethod
    def _label_tensor(label: Any):
        if isinstance(label, torch.Tensor):
            return label
        return torch.from_numpy(np.ascontiguousarray(label).astype(np.int64))
