"""The output-folder lock: one chocaff run writes to an OUT at a time.

Why: two runs into one folder would fight over the same files and journal. The
lock is an exclusive `flock` on a file inside OUT's journal folder, held for the
whole run and released by the operating system when the run ends, however it ends.
"""

from __future__ import annotations

from pathlib import Path
from typing import IO

from chocaff.core.errors import ChocaffError

#: The lock file's name inside OUT/.chocaff-journal/.
LOCK_FILE = "lock"


def take_output_lock(path: Path, out: Path) -> tuple[IO[str], str | None]:
    """Refuse a second run writing to the same OUT at the same time (they would fight over files).

    Returns (open lock file, warning). Where the file system offers no lock (some
    network file systems), the run goes on unlocked, but says so: the warning is
    printed and recorded in report.json.
    """
    fh = open(path, "a+")
    try:
        import fcntl

        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        fh.close()
        raise ChocaffError("another chocaff run is writing to this output folder", out) from None
    except (ImportError, OSError) as exc:
        return fh, (f"{out}: no file lock available here ({type(exc).__name__}: {exc}); running unlocked, "
                    "so make sure no other chocaff run writes to this folder at the same time")
    return fh, None

