"""Plain-numpy reader of a chocaff dataset, driven by its manifests.

Trainers and tools never list folders: the manifest is the dataset, so a split
holds exactly the frames its `manifest.jsonl` names, in index order. The torch
Dataset (chocaff.acanet.data) is built on this reader.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from chocaff.core.classes import CLASSES, Affordance
from chocaff.core.errors import ChocaffError
from chocaff.core.images import read_image
from chocaff.core.paths import inside
from chocaff.dataset.manifest import FrameRecord, manifest_path, read_dataset_card, read_manifest

#: The largest class id per class-image kind: `label` 0..3 (with the arm), `affordance` 0..2 (CHOC-AFF).
CLASS_RANGE: dict[str, int] = {"label": int(Affordance.ARM), "affordance": int(Affordance.CONTAIN)}

#: read_image mode per file kind.
READ_MODES: dict[str, str] = {
    "rgb": "rgb",
    "mask": "grey",
    "affordance": "label",
    "label": "label",
    "depth": "depth",
    "amodal": "grey",
}


def read_kind(path: "str | Path", kind: str) -> np.ndarray:
    """Read one dataset file as its kind's array (READ_MODES).

    Class images are greyscale PNGs of ids here (palette PNGs of chocaff <= 0.2 read
    as their indices); datasets from elsewhere may store them as RGB; their first
    channel holds the class ids, so those are accepted too.
    """
    mode = READ_MODES.get(kind, "unchanged")
    if mode != "label":
        return read_image(path, mode=mode)
    try:
        img = read_image(path, mode="label")
    except ChocaffError as exc:
        if "single-channel" not in exc.problem:
            raise
        img = read_image(path, mode="grey")
    top = CLASS_RANGE.get(kind)
    if top is not None and img.size and int(img.max()) > top:  # one pass: cheap next to the decode
        bad = sorted(int(v) for v in np.unique(img[img > top]))
        raise ChocaffError(f"{kind} values {bad[:8]} outside {list(range(top + 1))} "
                           f"({', '.join(c.name for c in CLASSES[: top + 1])}): not a chocaff class image", path)
    return img


def check_same_size(paths: "dict[str, Path]") -> None:
    """One line when a frame's files (kind -> path) are not all one size, read from their headers (nothing is
    decoded, so exporters check every frame up front): the file named is the one that differs from the first."""
    from chocaff.core.images import header_size

    sizes = {}
    for kind, path in paths.items():
        try:
            header = header_size(path)
        except OSError as exc:
            raise ChocaffError(f"cannot read the image ({exc.strerror or type(exc).__name__})", path) from None
        sizes[kind] = tuple(header) if header is not None else read_kind(path, kind).shape[1::-1]
    ref = next(iter(paths))
    for kind, size in sizes.items():
        if size != sizes[ref]:
            raise ChocaffError(f"{kind} is {size[0]}x{size[1]} but the frame's {ref} {paths[ref]} is "
                               f"{sizes[ref][0]}x{sizes[ref][1]}", paths[kind])


class Dataset:
    """A dataset root: its card, its splits and their manifest rows (read once, on demand)."""

    def __init__(self, root: "str | Path", card: dict[str, Any]) -> None:
        self.root = Path(root)
        self.card = card
        self.splits: tuple[str, ...] = tuple(card["splits"])
        self._records: dict[str, list[FrameRecord]] = {}

    def __repr__(self) -> str:
        return f"Dataset({str(self.root)!r}, splits={self.splits})"

    @classmethod
    def of_records(cls, root: "str | Path", splits: "tuple[str, ...]", records) -> "Dataset":
        """The dataset a run just wrote, from the rows it holds in memory (no card or manifest read)."""
        ds = cls(root, {"splits": list(splits)})
        for s in ds.splits:
            ds._records[s] = sorted((r for r in records if r.split == s), key=lambda r: r.index)
        return ds

    def records(self, split: str) -> list[FrameRecord]:
        if split not in self.splits:
            raise ChocaffError(f"no split {split!r} (the card lists {', '.join(self.splits) or 'none'})", self.root / "dataset.json")
        if split not in self._records:
            self._records[split] = read_manifest(manifest_path(self.root, split))
        return self._records[split]

    def all_records(self) -> list[FrameRecord]:
        return [r for s in self.splits for r in self.records(s)]

    def path(self, record: FrameRecord, kind: str) -> Path:
        if kind not in record.files:
            raise ChocaffError(f"frame {record.index} ({record.split}) has no {kind} file", manifest_path(self.root, record.split))
        return inside(self.root, record.files[kind], source=manifest_path(self.root, record.split),
                      row=f"frame {record.index}, {kind}")

    def read(self, record: FrameRecord, kind: str) -> np.ndarray:
        """rgb (H,W,3) uint8; label/affordance/mask/amodal (H,W) uint8; depth (H,W) uint16 (mm)."""
        return read_kind(self.path(record, kind), kind)

    def __len__(self) -> int:
        return sum(len(self.records(s)) for s in self.splits)


def open_dataset(root: "str | Path", *, allow_incomplete: bool = False) -> Dataset:
    """Open a dataset by its `dataset.json` card; ChocaffError if the folder is not one.

    A dataset whose render did not finish (interrupted, disk full, killed, still running) is
    refused with one line saying how many frames are missing and how to finish it, unless
    `allow_incomplete` (previews of a partial run). Frames that failed on bad input do not
    make a dataset incomplete here (they are permanent, and listed in the card); `check` reports them.
    """
    from chocaff.dataset.manifest import incomplete_problem

    root = Path(root)
    if not root.is_dir():
        raise ChocaffError("dataset folder not found", root)
    card = read_dataset_card(root)
    problem = None if allow_incomplete else incomplete_problem(root, card, failures=False)
    if problem:
        raise ChocaffError(problem, root)
    return Dataset(root, card)


# ---- re-splitting an existing dataset -----------------------------------------------------------

_STAGING = ".chocaff-split-new"
_RETIRED = ".chocaff-split-old"
_READY = "READY"
DROPPED = "dropped"


def resplit_dataset(root: "str | Path", protocol: Any) -> dict[str, Any]:
    """Re-assign every frame of a dataset with `protocol`, without rendering again.

    The new split folders are built beside the old ones from hard links (copies
    where links are impossible) with their manifests and card; only then are the
    old split folders retired and the new ones renamed into place. A READY marker
    makes an interrupted swap resumable: the next run finishes it, and when that
    interrupted re-split was to the same protocol, that is all it does (splitting
    again would record the half-done protocol as the "previous" one). Frames the
    protocol drops go to `dropped/` (with a manifest) rather than being deleted.
    Returns the new card.
    """
    from chocaff.core import folder_lock
    from chocaff.core.paths import make_output_dir

    root = Path(root)
    if not root.is_dir():
        raise ChocaffError("dataset folder not found", root)
    make_output_dir(root, "dataset")  # writable, no folder linked elsewhere; then the lock, before any write
    with folder_lock.acquire(root):
        return _resplit(root, protocol)


def _resplit(root: Path, protocol: Any) -> dict[str, Any]:
    import dataclasses
    import os
    import shutil

    from chocaff.core import atomic
    from chocaff.core.jsonio import read_json
    from chocaff.dataset.manifest import CARD_NAME, dataset_card, protocol_json, write_split_manifests

    staging, retired = root / _STAGING, root / _RETIRED
    for planted in (staging, retired):  # links here would redirect the new splits (or the deletion) elsewhere
        if planted.is_symlink():
            planted.unlink()
    if (staging / _READY).is_file():
        # the staged card, or already in place when the kill came after moving it
        staged = read_json(staging / CARD_NAME if (staging / CARD_NAME).is_file() else root / CARD_NAME,
                           "dataset card", expect=dict)
        _finish_swap(root)
        if staged.get("protocol") == json.loads(json.dumps(protocol_json(protocol))):
            return staged
    shutil.rmtree(staging, ignore_errors=True)
    shutil.rmtree(retired, ignore_errors=True)

    ds = open_dataset(root)
    records = ds.all_records()
    old_splits = set(ds.splits) | ({DROPPED} if (root / DROPPED / "manifest.jsonl").is_file() else set())
    if DROPPED in old_splits:
        records += read_manifest(manifest_path(root, DROPPED))
    assignment = protocol.check_frames((r.object_id, r.background, r.category) for r in records)
    for s in (*protocol.splits, DROPPED):
        if (root / s).exists() and s not in old_splits:
            raise ChocaffError(f"protocol split {s!r} would overwrite a folder that is not a split of this dataset", root / s)

    new_records = []
    for r in records:
        split = assignment[(int(r.object_id), r.background)] or DROPPED
        files = {}
        for kind, rel in r.files.items():
            src = inside(root, rel, source=manifest_path(root, r.split), row=f"frame {r.index}, {kind}")
            head, _, tail = rel.partition("/")
            if head == r.split and tail:
                new_rel = f"{split}/{tail}"
                dst = staging / new_rel
                if not src.is_file():
                    raise ChocaffError(f"frame {r.index}: {kind} file missing, cannot re-split", src)
                dst.parent.mkdir(parents=True, exist_ok=True)
                if src.is_symlink():
                    # a frame linked to its source (render --choc --files link): keep it a link;
                    # relative targets stay valid because the folder depth does not change
                    os.symlink(os.readlink(src), dst)
                else:
                    try:
                        os.link(src, dst)
                    except OSError:
                        shutil.copy2(src, dst)
                files[kind] = new_rel
            else:
                files[kind] = rel  # a file shared outside the split folders stays where it is
        new_records.append(dataclasses.replace(r, split=split, files=files))

    kept = [r for r in new_records if r.split != DROPPED]
    dropped = [r for r in new_records if r.split == DROPPED]
    write_split_manifests(staging, kept, splits=protocol.splits)
    if dropped:
        write_split_manifests(staging, dropped)
    previous = ds.card.get("protocol")
    extra = {"previous_protocol": previous.get("name") if isinstance(previous, dict) else previous}
    if dropped:
        extra["dropped"] = {"count": len(dropped), "manifest": f"{DROPPED}/manifest.jsonl"}
    card = dataset_card(staging, protocol=protocol, records=kept, config=ds.card.get("config"), seed=ds.card.get("seed"),
                        splits=protocol.splits, extra=extra)
    atomic.write_json(staging / CARD_NAME, card)
    (staging / "OLD_SPLITS").write_text("\n".join(sorted(old_splits)) + "\n")
    atomic.write_text(staging / _READY, "ready\n")
    _finish_swap(root)
    return card


def _finish_swap(root: Path) -> None:
    """Retire the old split folders, move the staged ones in, then the card, then rewrite README.md; idempotent.

    Staging (with its READY marker) goes last, so a swap killed at any step is finished by the next run."""
    import os
    import shutil

    from chocaff.core.jsonio import read_json
    from chocaff.dataset.hf import write_readme

    staging, retired = root / _STAGING, root / _RETIRED
    retired.mkdir(exist_ok=True)
    old = [s for s in (staging / "OLD_SPLITS").read_text().split() if s]
    for s in old:
        if (root / s).is_dir() and not (retired / s).exists():
            os.replace(root / s, retired / s)
    for entry in sorted(staging.iterdir()):
        if entry.is_dir():
            if (root / entry.name).exists():
                raise ChocaffError(f"cannot finish re-splitting: {entry.name}/ already exists and is not a split folder", root / entry.name)
            os.replace(entry, root / entry.name)
    if (staging / "dataset.json").is_file():
        os.replace(staging / "dataset.json", root / "dataset.json")
    write_readme(root, read_json(root / "dataset.json", "dataset card", expect=dict)["splits"])
    shutil.rmtree(retired, ignore_errors=True)
    shutil.rmtree(staging, ignore_errors=True)
