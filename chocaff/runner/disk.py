"""A full disk: told apart from a frame's own failure, and how much more space the run needs.

Why: a full file system is no frame's fault. The run stops, nothing is
half-written, and the message says roughly how much space the frames left need,
measured from what the frames done so far took.
"""

from __future__ import annotations

import errno
import math
import os
from pathlib import Path


def is_disk_full(exc: BaseException) -> bool:
    """ENOSPC (no space left) or EDQUOT (quota): the run must stop, no frame is to blame."""
    return isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT)


class DiskUse:
    """How much space the rest of a run needs, from what the frames done so far took on this file system."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.free0 = self._free()

    def _free(self) -> int | None:
        try:
            st = os.statvfs(self.out)
        except (OSError, AttributeError):
            return None
        return st.f_bavail * st.f_frsize

    def needed(self, frames_done: int, frames_left: int) -> str:
        free = self._free()
        if self.free0 is None or free is None or frames_done <= 0:
            return f"{frames_left} frames still to write (the space they need is unknown: no frame finished this run)"
        per_frame = max(self.free0 - free, 0) / frames_done
        mb = math.ceil(per_frame * frames_left * 1.1 / 1e6)  # 10% margin: frames differ in size
        return f"about {mb} MB more needed for the {frames_left} frames left ({free // 1_000_000} MB free now)"
