"""The stated limits of chocaff's inputs: ids, image sizes, frame counts, worker counts. One place for all.

Why: a number a user (or a file) gives chocaff becomes an allocation somewhere: CHOC's object table is a
dense list indexed by object id (`objects[id]`, so `--object-id 1000000000000` became a 20 GB table), a
frame count becomes a plan of that many frames before `--limit` cuts it, a crop side becomes a W x W x 3
buffer. Each such number is checked here, up front, against a limit chosen from what CHOC's and chocaff's
formats can hold, and a number past it is a one-line `ChocaffError` that names the option or file and
states the limit, before anything is read or written.

The limits (README "Safety" lists them too):

- object ids 0..MAX_OBJECT_ID (99,999): CHOC's object table is dense (`objects[id]`, a null per unused id,
  so at most ~0.5 MB of nulls); an object's grasps are numbered 6 x id + 0..5, so grasp ids stay within six
  digits (MAX_GRASP_ID 599,999), as do BOP object ids (id + 1, written as `obj_NNNNNN.ply`).
- frames 1..MAX_FRAMES (999,999) per run: CHOC numbers frames with six digits (`000001`, batch folders of
  1000), so a run cannot plan more, whatever `--frames-per-pair` x pairs or `--limit` say.
- image sides 1..MAX_SIDE (8192 px) for any size a user asks chocaff to make (render camera, `crop --size`,
  `train --size/--crop`): OpenGL renderbuffers and OpenCV's resizers are safe there, and 8192^2 pixels stay
  within `MAX_IMAGE_PIXELS` (100 Mpixel), the budget for any image chocaff decodes.
- workers 1..MAX_WORKERS (512) processes or actors; batches 1..MAX_BATCH (4096) images per step.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from chocaff.core.errors import ChocaffError

MAX_OBJECT_ID = 99_999
GRASPS_PER_OBJECT = 6
MAX_GRASP_ID = GRASPS_PER_OBJECT * MAX_OBJECT_ID + GRASPS_PER_OBJECT - 1
MAX_FRAMES = 999_999
MAX_SIDE = 8192
MAX_IMAGE_PIXELS = 100_000_000
MAX_WORKERS = 512
MAX_BATCH = 4096

_WHY = {
    "object id": "CHOC's object table holds one row per id up to the largest, and grasp ids are 6 x id + 0..5",
    "grasp id": "6 x the largest object id + 5",
    "frames": "CHOC numbers frames with six digits",
    "side": "the largest image side chocaff renders, crops or trains at",
    "workers": "worker processes or actors",
    "batch": "images held in memory per step",
}


def _is_int(value: Any) -> bool:
    import numbers

    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def check_int(value: Any, name: str, lo: int, hi: int, *, why: str = "", source: "str | Path | None" = None) -> int:
    """`value` as an int when lo <= value <= hi, else one line naming `name` (an option or field) and the range."""
    if not _is_int(value):
        raise ChocaffError(f"{name} must be an integer, got {value!r:.60}", source)
    if not lo <= int(value) <= hi:
        because = f" ({why})" if why else ""
        raise ChocaffError(f"{name} must be within {lo:,}..{hi:,}{because}, got {int(value):,}", source)
    return int(value)


def check_object_id(value: Any, name: str = "object id", source: "str | Path | None" = None) -> int:
    return check_int(value, name, 0, MAX_OBJECT_ID, why=_WHY["object id"], source=source)


def check_grasp_id(value: Any, name: str = "grasp id", source: "str | Path | None" = None) -> int:
    return check_int(value, name, 0, MAX_GRASP_ID, why=_WHY["grasp id"], source=source)


def check_frames(value: Any, name: str, source: "str | Path | None" = None) -> int:
    return check_int(value, name, 1, MAX_FRAMES, why=_WHY["frames"], source=source)


def check_side(value: Any, name: str, source: "str | Path | None" = None, lo: int = 1) -> int:
    return check_int(value, name, lo, MAX_SIDE, why=_WHY["side"], source=source)


def check_image_size(width: Any, height: Any, name: str, source: "str | Path | None" = None) -> tuple[int, int]:
    """A width x height chocaff is to make (a camera): both sides within 1..MAX_SIDE."""
    if not (_is_int(width) and _is_int(height)) or not (1 <= width <= MAX_SIDE and 1 <= height <= MAX_SIDE):
        raise ChocaffError(f"{name} {width!r:.20}x{height!r:.20} is not an image size within 1..{MAX_SIDE} pixels per "
                           f"side ({_WHY['side']})", source)
    return int(width), int(height)


def check_workers(value: Any, name: str = "--workers", source: "str | Path | None" = None) -> int:
    return check_int(value, name, 1, MAX_WORKERS, why=_WHY["workers"], source=source)


def check_batch(value: Any, name: str = "--batch-size", source: "str | Path | None" = None) -> int:
    return check_int(value, name, 1, MAX_BATCH, why=_WHY["batch"], source=source)
