"""The one image reader and writer.

PNG bytes are encoded in memory (so encoding can run in worker processes) and
written atomically. Encoders are deterministic, so the same array always gives
the same bytes.

Class images (`affordance/`, `label/`, predictions) are plain 8-bit single-channel
greyscale PNGs of class ids, CHOC-AFF's own encoding: every reader gets the ids,
whether it is `cv2.imread(p, -1)` or `IMREAD_GRAYSCALE`, PIL `np.array` or
`.convert("L")`, imageio, torchvision or detectron2. An indexed (palette) PNG looks
nicer in a viewer but `cv2` expands it to BGR colours and `convert("L")` to
0/76/255, so tools read wrong labels without an error; colours therefore live only
in previews and contact sheets. Datasets written with palette class PNGs (chocaff
<= 0.2) stay readable here (`read_image(mode="label")` returns their indices) and
`chocaff upgrade` rewrites them.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from chocaff.core import atomic
from chocaff.core.errors import ChocaffError

cv2.setNumThreads(1)  # workers are processes; OpenCV's own threads only contend with them

# zlib level 1 with the SUB row filter only: libpng's default tries every filter on every row,
# which costs more than the compression itself (640x480 RGB: ~45 -> ~29 ms, uint16 depth ~19 -> ~7 ms,
# files ~4% larger; measured by benchmarks/bench_render.py). Lossless and deterministic either way.
#: Nearest-neighbour resampling for ids, masks and depth. It must sample at pixel centres, as the linear and
#: area filters used for RGB do: OpenCV's INTER_NEAREST maps output pixel x to source floor(x * scale), a grid
#: shifted by up to half a pixel, so resized labels drifted off the image they belong to (tests/test_alignment.py).
NEAREST = cv2.INTER_NEAREST_EXACT

_PNG_PARAMS = [cv2.IMWRITE_PNG_COMPRESSION, 1]
if hasattr(cv2, "IMWRITE_PNG_FILTER"):  # OpenCV >= 4.10
    _PNG_PARAMS += [cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_SUB]
# Colour photos (8-bit, 3 channels): zlib's run-length strategy on top (distance-1 matches only) skips the
# match search that a noisy, randomised RGB frame never profits from: ~14 -> ~9 ms and ~5% smaller files.
# Depth and masks keep the default strategy (their long runs compress better with real matches).
_PNG_PARAMS_RGB = _PNG_PARAMS + [cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE]


def encode_png(image: np.ndarray) -> bytes:
    """Encode an RGB (H,W,3 uint8), grey (H,W uint8) or depth (H,W uint16) array."""
    image = np.ascontiguousarray(image)
    if image.ndim == 3 and image.shape[2] == 3:
        image = image[:, :, ::-1]  # OpenCV stores BGR
    elif image.ndim == 3 and image.shape[2] == 4:
        image = image[:, :, [2, 1, 0, 3]]
    rgb8 = image.ndim == 3 and image.shape[2] == 3 and image.dtype == np.uint8
    ok, buf = cv2.imencode(".png", image, _PNG_PARAMS_RGB if rgb8 else _PNG_PARAMS)
    if not ok:
        raise ChocaffError(f"cannot encode a {image.dtype} image of shape {image.shape} as PNG")
    return buf.tobytes()


def encode_label_png(labels: np.ndarray) -> bytes:
    """Encode an (H,W) uint8 class-id array as a plain 8-bit greyscale PNG (colour type 0, no palette)."""
    if labels.ndim != 2 or labels.dtype != np.uint8:
        raise ValueError(f"labels must be an (H,W) uint8 array, got {labels.dtype} {labels.shape}")
    return encode_png(labels)


#: PNG colour types (IHDR byte 9): 0 grey, 2 RGB, 3 palette, 4 grey+alpha, 6 RGBA.
PNG_GREY, PNG_PALETTE = 0, 3


def png_colour_type(data: bytes) -> int | None:
    """The colour type of PNG bytes (read from the IHDR chunk), None if `data` is not a PNG."""
    if len(data) < 26 or data[:8] != b"\x89PNG\r\n\x1a\n" or data[12:16] != b"IHDR":
        return None
    return data[25]


def write_png(path: "str | Path", image: np.ndarray) -> bytes:
    data = encode_png(image)
    atomic.write_bytes(path, data)
    return data


def write_label_png(path: "str | Path", labels: np.ndarray) -> bytes:
    data = encode_label_png(labels)
    atomic.write_bytes(path, data)
    return data


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: "str | Path") -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def read_image(path: "str | Path", *, mode: str = "unchanged") -> np.ndarray:
    """Read a PNG/JPEG into numpy; raise a one-line ChocaffError naming the file otherwise.

    mode: "rgb" (H,W,3 uint8), "grey" (H,W uint8, first channel of a multi-channel
    file), "depth" (H,W uint16, first channel), "label" (H,W uint8 class ids of a
    greyscale PNG, or the indices of an old palette PNG, never expanded), or "unchanged".
    """
    path = Path(path)
    if not path.is_file():
        raise ChocaffError("file not found", path)
    data = np.fromfile(str(path), dtype=np.uint8)
    if data.size == 0:
        raise ChocaffError("empty image file", path)
    check_pixel_budget(path, bytes(data[:24]))
    if mode == "label":
        try:
            with Image.open(path) as im:
                im.load()
                if im.mode not in ("P", "L"):
                    raise ChocaffError(f"label image must be single-channel, found mode {im.mode}", path)
                return np.asarray(im, dtype=np.uint8).copy()
        except ChocaffError:
            raise
        except Exception as exc:  # noqa: BLE001 - PIL raises many types for corrupt files
            raise ChocaffError(f"cannot decode image ({exc.__class__.__name__}: {exc})", path) from None
    img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ChocaffError("cannot decode image (corrupt or truncated)", path)
    if not _png_complete(path, data):
        raise ChocaffError("truncated PNG (no IEND chunk)", path)
    if mode == "unchanged":
        if img.ndim == 3 and img.shape[2] >= 3:
            img = img[:, :, [2, 1, 0] + ([3] if img.shape[2] == 4 else [])]
        return img
    if mode == "rgb":
        if img.ndim == 2:
            img = np.repeat(img[:, :, None], 3, axis=2)
        elif img.shape[2] == 4:
            img = img[:, :, :3]
        if img.dtype != np.uint8:
            raise ChocaffError(f"expected an 8-bit colour image, found {img.dtype}", path)
        return np.ascontiguousarray(img[:, :, ::-1])
    if mode in ("grey", "depth"):
        if img.ndim == 3:
            img = img[:, :, 0]
        want = np.uint8 if mode == "grey" else np.uint16
        if img.dtype != want:
            raise ChocaffError(f"expected a {np.dtype(want).name} image, found {img.dtype}", path)
        return np.ascontiguousarray(img)
    raise ValueError(f"unknown read mode {mode!r}")


#: The most pixels chocaff decodes from one image file (100 Mpixel: a 300 MB RGB array; photos of
#: 12000x8000 pass). The size in the header is checked first, so a small file claiming a huge image
#: (a decompression bomb) is refused in one line before any decoding.
from chocaff.core.limits import MAX_IMAGE_PIXELS  # noqa: E402 (the one table of limits)


def header_size(path: "str | Path", head: bytes | None = None) -> "tuple[int, int] | None":
    """(width, height) an image file's header claims, without decoding it; None when unknown.

    PNG is read from its IHDR chunk by hand (`head`, the file's first bytes, saves reading it again),
    because PIL refuses to even open an image past twice its own bomb limit and the message should
    still say how large the file claims to be; other formats are opened lazily by PIL.
    """
    if head is None:
        with open(path, "rb") as fh:
            head = fh.read(24)
    if head[:8] == b"\x89PNG\r\n\x1a\n":
        if head[12:16] == b"IHDR" and len(head) >= 24:
            return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
        return None
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", Image.DecompressionBombWarning)
        try:
            with Image.open(path) as im:
                return im.size
        except Image.DecompressionBombError:
            return (1 << 31) - 1, 1  # past PIL's own limit: certainly past ours
        except Exception:  # noqa: BLE001 - not an image PIL recognises: the decoder reports it
            return None


def check_pixel_budget(path: "str | Path", head: bytes | None = None) -> None:
    """Refuse, before decoding, an image whose header claims more than MAX_IMAGE_PIXELS pixels."""
    size = header_size(path, head)
    if size is not None and size[0] * size[1] > MAX_IMAGE_PIXELS:
        w, h = size
        shown = f"{w}x{h}" if w < (1 << 31) - 1 else "more than 178 Mpixel"
        raise ChocaffError(f"image claims {shown} pixels, above chocaff's budget of {MAX_IMAGE_PIXELS // 1_000_000} "
                           "Mpixel per image (a decompression bomb, or a photo to downscale first); not decoded", path)


def _png_complete(path: Path, data: np.ndarray) -> bool:
    """OpenCV happily decodes some truncated PNGs; a PNG must end with its IEND chunk."""
    if path.suffix.lower() != ".png":
        return True
    return bytes(data[-12:]).endswith(b"IEND\xaeB`\x82")


def check_size(path: "str | Path", image: np.ndarray, size_wh: tuple[int, int]) -> None:
    h, w = image.shape[:2]
    if (w, h) != tuple(size_wh):
        raise ChocaffError(f"wrong image size {w}x{h}, expected {size_wh[0]}x{size_wh[1]}", path)
