"""Background photos and the support plane each one implies.

A background is a photo plus a guess of where a table (or floor) would be in
front of the camera: the camera's height above that horizontal plane and its
downward pitch, plus the band of image rows where that surface actually shows
in the photo. The sampler stands table-top objects on the plane within that
band and keeps hand-held objects above the plane.

Size rule: photos that are not the target size (640x480 by default) are, with
`on_wrong_size="fit"` (the default), centre-cropped to the target aspect ratio
and then resized, so a photo is never stretched; with `on_wrong_size="error"`
they raise a ChocaffError naming the file.
"""

from __future__ import annotations

from chocaff._compat import renamed

import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from PIL import Image, UnidentifiedImageError

from chocaff.core.errors import ChocaffError
from chocaff.core.images import check_pixel_budget
from chocaff.core.jsonio import as_number, as_numbers, read_json

PHOTO_SUFFIXES = (".png", ".jpg", ".jpeg")
DEFAULT_SIZE = (640, 480)
#: Used when a photo has no JSON (e.g. CHOC's backgrounds): a camera at table height plus half a metre, looking down a little.
DEFAULT_CAMERA_HEIGHT_M = 0.5
DEFAULT_CAMERA_PITCH_DEG = 20.0
#: Image rows (fractions of the height) where the support surface shows; table-top objects stand there.
DEFAULT_SUPPORT_ROWS = (0.5, 1.0)
WRONG_SIZE_RULES = ("fit", "error")


@dataclass(frozen=True)
class Background:
    """One photo (pixels are read on demand so the records stay small when sent to workers)."""

    name: str  # file name, as CHOC's annotation `background_id` ("000001.png")
    file: Path
    size: tuple[int, int]  # (width, height) of the file as stored
    target_size: tuple[int, int]  # (width, height) the image is delivered at
    camera_height_m: float
    camera_pitch_deg: float  # positive = looking down
    support_rows: tuple[float, float] = DEFAULT_SUPPORT_ROWS
    licence: str | None = None
    source: str | None = None
    author: str | None = None
    plane_from_json: bool = False  # False: the support plane is the documented default
    #: "photo": the photo shows the support surface within `support_rows`; "virtual": it shows none (a room
    #: seen from table-to-chest height) and every frame lays a table on the plane (chocaff.scene.tables)
    surface: str = "photo"
    scene: str | None = None  # "indoor" | "outdoor", as the JSON says
    #: the bundled HDRI the photo is a view of and the turn that shows it (JSON "environment": {"hdri", "yaw_deg"})
    environment: tuple[str, float] | None = None

    def read(self) -> np.ndarray:
        """(H, W, 3) uint8 RGB at `target_size` (crop to aspect, then resize; never stretched)."""
        return fit_image(_read_rgb(self.file), self.target_size)

    def plane_json(self) -> dict:
        out = {"camera_height_m": self.camera_height_m, "camera_pitch_deg": self.camera_pitch_deg,
               "rows": list(self.support_rows), "from_json": self.plane_from_json}
        if self.surface != "photo":
            out["surface"] = self.surface
        return out


def fit_image(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Centre-crop to the aspect ratio of `size`, then resize to `size` (area filter down, cubic up)."""
    h, w = image.shape[:2]
    tw, th = size
    if (w, h) == (tw, th):
        return image
    if w * th >= h * tw:
        cw, ch = (h * tw) // th, h
    else:
        cw, ch = w, (w * th) // tw
    x0, y0 = (w - cw) // 2, (h - ch) // 2
    crop = image[y0 : y0 + ch, x0 : x0 + cw]
    interp = cv2.INTER_AREA if cw >= tw else cv2.INTER_CUBIC
    return np.ascontiguousarray(cv2.resize(crop, (tw, th), interpolation=interp))


def _read_rgb(path: Path) -> np.ndarray:
    try:
        check_pixel_budget(path)  # before PIL decodes (or warns about) a decompression bomb
        with Image.open(path) as im:
            im.load()
            return np.asarray(im.convert("RGB"), dtype=np.uint8).copy()
    except FileNotFoundError:
        raise ChocaffError("background photo not found", path) from None
    except (UnidentifiedImageError, OSError, ValueError) as exc:
        raise ChocaffError(f"cannot read background photo ({exc.__class__.__name__}: {exc})", path) from None


def _read_json(path: Path) -> dict:
    return read_json(path, "background JSON", expect=dict)


def _plane(data: dict, path: Path) -> tuple[float, float, tuple[float, float]]:
    """Accept {"support_plane": {"camera_height_m", "camera_pitch_deg", "rows"}} or the keys at top level."""
    plane = data.get("support_plane", data)
    if not isinstance(plane, dict):
        raise ChocaffError("support_plane must be an object", path)
    height = as_number(plane.get("camera_height_m", DEFAULT_CAMERA_HEIGHT_M), path, "camera_height_m", "support_plane")
    pitch = as_number(plane.get("camera_pitch_deg", DEFAULT_CAMERA_PITCH_DEG), path, "camera_pitch_deg", "support_plane")
    if not 0.05 <= height <= 5.0:
        raise ChocaffError(f"camera_height_m {height} outside 0.05..5 m", path)
    if not -10.0 <= pitch <= 80.0:
        raise ChocaffError(f"camera_pitch_deg {pitch} outside -10..80 degrees", path)
    rows = plane.get("rows", list(DEFAULT_SUPPORT_ROWS))
    r0, r1 = as_numbers(rows, 2, path, "rows", "support_plane")  # [top, bottom] fractions of the height
    if not 0.0 <= r0 < r1 <= 1.0 or r1 - r0 < 0.05:
        raise ChocaffError(f"support_plane rows {rows!r} must satisfy 0 <= top < bottom <= 1, at least 0.05 apart", path)
    return height, pitch, (r0, r1)


SURFACES = ("photo", "virtual")


def _surface(data: dict, path: Path) -> str:
    plane = data.get("support_plane", data)
    surface = plane.get("surface", "photo") if isinstance(plane, dict) else "photo"
    if surface not in SURFACES:
        raise ChocaffError(f"support_plane surface {surface!r} is not one of {', '.join(SURFACES)}", path)
    return surface


def _environment(data: dict, path: Path) -> tuple[str, float] | None:
    env = data.get("environment")
    if env is None:
        return None
    try:
        return str(env["hdri"]), float(env["yaw_deg"])
    except (TypeError, KeyError, ValueError):
        raise ChocaffError(f"environment must be {{\"hdri\": NAME, \"yaw_deg\": DEGREES}}, got {env!r}", path) from None


def horizon_row(pitch_deg: float, fy: float, cy: float) -> float:
    """Image row of the horizon of a pinhole camera pitched down by `pitch_deg` (negative: above the image)."""
    return cy - fy * math.tan(math.radians(pitch_deg))


def pitch_from_horizon(row: float, fy: float, cy: float) -> float:
    """The camera pitch (degrees down) that puts the horizon on image row `row` (inverse of horizon_row)."""
    return math.degrees(math.atan2(cy - row, fy))


def read_backgrounds(folder: "str | Path", *, size: tuple[int, int] = DEFAULT_SIZE,
                     on_wrong_size: str = "fit") -> tuple[Background, ...]:
    """Every photo (.png/.jpg) in `folder`, sorted by name, each checked to decode.

    A `<stem>.json` beside a photo supplies its licence/source and support plane;
    without one the defaults above apply (`plane_from_json=False`).
    """
    folder = Path(folder)
    if on_wrong_size not in WRONG_SIZE_RULES:
        raise ValueError(f"on_wrong_size must be one of {WRONG_SIZE_RULES}")
    if not folder.is_dir():
        raise ChocaffError("background folder not found", folder)
    photos = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in PHOTO_SUFFIXES)
    if not photos:
        raise ChocaffError(f"no background photos ({', '.join(PHOTO_SUFFIXES)}) in folder", folder)
    out = []
    for photo in photos:
        img = _read_rgb(photo)
        h, w = img.shape[:2]
        if (w, h) != tuple(size) and on_wrong_size == "error":
            raise ChocaffError(f"wrong background size {w}x{h}, expected {size[0]}x{size[1]}", photo)
        if min(w, h) < 16:
            raise ChocaffError(f"background photo too small ({w}x{h})", photo)
        meta_path = photo.with_suffix(".json")
        data = _read_json(meta_path) if meta_path.is_file() else {}
        height, pitch, rows = (_plane(data, meta_path) if data else
                               (DEFAULT_CAMERA_HEIGHT_M, DEFAULT_CAMERA_PITCH_DEG, DEFAULT_SUPPORT_ROWS))
        has_plane = bool(data) and ("support_plane" in data or "camera_height_m" in data)
        surface = _surface(data, meta_path)
        out.append(Background(
            name=photo.name, file=photo.resolve(), size=(w, h), target_size=(int(size[0]), int(size[1])),
            camera_height_m=height, camera_pitch_deg=pitch, support_rows=rows,
            licence=data.get("licence"), source=data.get("source"), author=data.get("author"),
            plane_from_json=has_plane, surface=surface, scene=data.get("scene"),
            environment=_environment(data, meta_path),
        ))
    return tuple(out)


def bundled_backgrounds() -> tuple[Background, ...]:
    from chocaff.core.assets import backgrounds_dir

    return read_backgrounds(backgrounds_dir())


__getattr__ = renamed(__name__, {"load_backgrounds": "read_backgrounds"})  # 0.1's verbs, for one release
