"""One writer per output folder: the lock a command takes before its first write into a dataset folder.

Why: two runs writing one folder fight over its files. 0.2 refused the second `render`, but only once
its frames were about to start: by then it had rewritten `mixed-reality/extra/` (the running render's
object and grasp tables) and left temporary hard links behind. So the lock is taken before anything is
written into the folder -- by `render` (both modes), `upgrade` and `split` -- and a refused run leaves
the folder as it found it (the lock file of the running run is opened, never changed).

The lock is `OUT/.chocaff-journal/lock` (flock), exclusive even within one process, except that code
running inside a `with acquire(out):` block may take it again (the runner's journal, chocaff.runner.journal, takes
it for the frames while `render` holds it for the whole run, from its first write to its card).
Where the file system has no locks (some network file systems) the run goes on unlocked and says so.
"""

from __future__ import annotations

import contextvars
import os
import threading
from pathlib import Path

from chocaff.core.errors import ChocaffError

STATE_DIR = ".chocaff-journal"
LOCK_NAME = "lock"

_held: dict[str, "_Held"] = {}
_guard = threading.Lock()
#: Folders whose lock a `with acquire(...)` block around this code holds (contextvars: per thread).
_inside: contextvars.ContextVar[frozenset] = contextvars.ContextVar("chocaff_folder_locks", default=frozenset())


class _Held:
    def __init__(self, fh, warning: "str | None") -> None:
        self.fh, self.warning, self.count = fh, warning, 0


class FolderLock:
    """A hold on an output folder's lock; `close()` (or leaving the `with` block) lets it go. Inside the
    `with` block, `acquire` of the same folder hands out a nested hold instead of refusing."""

    def __init__(self, key: str, warning: "str | None") -> None:
        self._key, self.warning, self._open = key, warning, True
        self._token: contextvars.Token[frozenset] | None = None

    def close(self) -> None:
        with _guard:
            if not self._open:
                return
            self._open = False
            held = _held[self._key]
            held.count -= 1
            if held.count == 0:
                del _held[self._key]
                held.fh.close()  # closing the file releases the flock

    def __enter__(self) -> "FolderLock":
        self._token = _inside.set(_inside.get() | {self._key})
        return self

    def __exit__(self, *exc) -> None:
        if self._token is not None:
            _inside.reset(self._token)
        self.close()


def acquire(out: "str | Path") -> FolderLock:
    """Hold the lock of the existing folder `out`, or one line when another run holds it.

    The lock's folder is made if missing (the only write before the lock is held); a symbolic link
    planted in its place is refused, never written through."""
    out = Path(out)
    key = os.path.realpath(out)
    with _guard:
        held = _held.get(key)
        if held is not None and key not in _inside.get():
            raise _refusal(out)  # another run of this process (as flock itself refuses another process)
        if held is None:
            held = _held[key] = _Held(*_lock(out))
        held.count += 1
        return FolderLock(key, held.warning)


def _refusal(out: Path) -> ChocaffError:
    return ChocaffError("another chocaff run is writing to this output folder; nothing was written "
                        "(wait for it to finish, or choose another output folder)", out)


def _lock(out: Path):
    state = out / STATE_DIR
    for planted in (state, state / LOCK_NAME):
        if planted.is_symlink():
            raise ChocaffError(f"is a symbolic link to {os.readlink(planted)}; chocaff never writes through a link "
                               "inside its output folder: remove the link or choose another output folder", planted)
    try:
        state.mkdir(exist_ok=True)
        fh = open(state / LOCK_NAME, "a+")
    except OSError as exc:
        raise ChocaffError(f"cannot create the output folder's lock ({exc.strerror or type(exc).__name__})",
                           state / LOCK_NAME) from None
    try:
        import fcntl

        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        fh.close()
        raise _refusal(out) from None
    except (ImportError, OSError) as exc:
        return fh, (f"{out}: no file lock available here ({type(exc).__name__}: {exc}); running unlocked, "
                    "so make sure no other chocaff run writes to this folder at the same time")
    return fh, None
