"""Pinhole camera intrinsics: CHOC's defaults, or a user's camera file."""

from __future__ import annotations

from chocaff._compat import renamed

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from chocaff.core.errors import ChocaffError
from chocaff.core.jsonio import as_integer, as_number, read_json
from chocaff.core.limits import check_image_size


@dataclass(frozen=True)
class Intrinsics:
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def matrix(self) -> np.ndarray:
        """The 3x3 OpenCV camera matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def with_size(self, width: int, height: int) -> "Intrinsics":
        """Same focal lengths; principal point rescaled only if the size changes."""
        if (width, height) == (self.width, self.height):
            return self
        sx, sy = width / self.width, height / self.height
        return Intrinsics(self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy, int(width), int(height))

    def to_json(self) -> dict:
        return asdict(self)


#: The CHOC mixed-reality camera (CHOC-FORMAT.md section 1).
CHOC_INTRINSICS = Intrinsics(fx=605.408875, fy=604.509033, cx=320.0, cy=240.0, width=640, height=480)


def read_intrinsics(path: "str | Path") -> Intrinsics:
    """Read a camera JSON: {"fx", "fy", "cx", "cy", "width", "height"}."""
    path = Path(path)
    return intrinsics_from_json(read_json(path, "camera file", expect=dict), path)


def intrinsics_from_json(data: object, path: "str | Path | None", what: str = "camera file") -> Intrinsics:
    """Intrinsics from a parsed camera document (a camera file, or the one a dataset card records): strict
    number types, positive focal lengths, a size within chocaff.core.limits; one line naming `path`."""
    if not isinstance(data, dict):
        raise ChocaffError(f"{what} must be an object with fx, fy, cx, cy, width, height", path)
    missing = [k for k in ("fx", "fy", "cx", "cy", "width", "height") if k not in data]
    if missing:
        raise ChocaffError(f"{what} lacks {', '.join(missing)}", path)
    field = "camera field" if what == "camera file" else f"{what} field"
    fx, fy, cx, cy = (as_number(data[k], path, k, field) for k in ("fx", "fy", "cx", "cy"))
    width, height = (as_integer(data[k], path, k, field, minimum=1) for k in ("width", "height"))
    check_image_size(width, height, "camera image size", path)
    if min(fx, fy) <= 0:
        raise ChocaffError("focal lengths and image size must be positive", path)
    return Intrinsics(fx, fy, cx, cy, width, height)


__getattr__ = renamed(__name__, {"load_intrinsics": "read_intrinsics"})  # 0.1's verbs, for one release
