"""Frame indices: the `--indices` syntax, their order, and the chunks workers take.

Chunks are contiguous runs of indices, so a worker reuses what one frame loaded
for its neighbours; records and failures are always reported in `index_key` order.
"""

from __future__ import annotations

import math
import os
import re
import sys
from typing import Sequence

from chocaff.core.errors import ChocaffError


def parse_indices(spec: str) -> list[int]:
    """'1-5000,7001' -> [1, ..., 5000, 7001], sorted and without duplicates."""
    out: set[int] = set()
    text = (spec or "").strip()
    if not text:
        raise ChocaffError("empty frame index list (expected e.g. 1-5000,7001)")
    for part in text.split(","):
        part = part.strip()
        m = re.fullmatch(r"(\d+)(?:\s*-\s*(\d+))?", part)
        if not m:
            raise ChocaffError(f"bad frame index range {part!r} (expected e.g. 1-5000,7001)")
        lo = int(m.group(1))
        hi = int(m.group(2)) if m.group(2) is not None else lo
        if hi < lo:
            raise ChocaffError(f"bad frame index range {part!r}: end before start")
        out.update(range(lo, hi + 1))
    return sorted(out)


def default_workers() -> int:
    """All cores this process may use (the CPU affinity mask when the OS has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def index_key(index: str) -> tuple[int, str]:
    """Sort key: numeric indices in number order, any other name after them."""
    return (int(index), index) if index.isdigit() else (sys.maxsize, index)


def chunks(indices: Sequence[str], workers: int, cap: int) -> list[tuple[int, list[str]]]:
    """Contiguous runs of indices, small enough to balance load, large enough to be cheap."""
    if not indices:
        return []
    size = max(1, min(cap, math.ceil(len(indices) / (workers * 8))))
    return [(n, list(indices[i : i + size])) for n, i in enumerate(range(0, len(indices), size))]
