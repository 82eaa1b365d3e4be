"""Atomic file writes: write to a temporary name in the same folder, then rename.

An interrupted run therefore never leaves a half-written file under its final
name, and an existing file is only replaced once its successor is complete.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import tempfile
from pathlib import Path
from typing import IO, Any, Iterator


def _read_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_FILE_MODE = 0o666 & ~_read_umask()


@contextlib.contextmanager
def atomic_path(path: "str | Path") -> Iterator[Path]:
    """Yield a temporary path beside `path`; rename it onto `path` if the block succeeds.

    For writers that insist on a file name (USD, GLB exporters). The temporary
    name keeps the suffix so format detection by extension still works.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        # mkstemp creates 0600 files; outputs get the usual umask-derived mode, like open() would give.
        os.chmod(tmp_path, _FILE_MODE)
        os.replace(tmp_path, path)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        if isinstance(exc, OSError) and exc.filename is None:
            exc.filename = str(path)  # a failed write() names no file: say which one (e.g. "disk full while writing X")
        raise


@contextlib.contextmanager
def atomic_open(path: "str | Path", mode: str = "wb") -> Iterator[IO[Any]]:
    """Open a temporary file for writing; it becomes `path` only when the block succeeds."""
    with atomic_path(path) as tmp:
        with open(tmp, mode) as fh:
            yield fh
            fh.flush()
            if os.environ.get("CHOCAFF_FSYNC"):  # durability on power loss costs speed; opt in
                os.fsync(fh.fileno())


def write_bytes(path: "str | Path", data: bytes) -> None:
    with atomic_open(path, "wb") as fh:
        fh.write(data)


def write_text(path: "str | Path", text: str) -> None:
    write_bytes(path, text.encode("utf-8"))


def write_json(path: "str | Path", obj: Any) -> None:
    """Deterministic JSON (sorted keys, fixed indent) so reruns give identical bytes."""
    write_text(path, json.dumps(obj, indent=2, sort_keys=True, allow_nan=False) + "\n")


def write_jsonl(path: "str | Path", rows: "list[dict[str, Any]]") -> None:
    write_text(path, "".join(json.dumps(r, sort_keys=True, allow_nan=False) + "\n" for r in rows))


_LINK_FALLBACK_ERRNOS = (errno.EXDEV, errno.EPERM, errno.EMLINK, errno.ENOTSUP, errno.EACCES)


def link_or_write(src: "str | Path", data: bytes, dst: "str | Path") -> None:
    """Hard-link `src` onto `dst` atomically (same bytes, no second copy on disk).

    Where links are impossible (another file system, no permission, link limit)
    `data`, the bytes of `src` the caller already holds, is written instead.
    The temporary name follows `atomic_path`'s pattern so resume sweeps strays.
    """
    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    with contextlib.suppress(OSError):
        if not dst.is_symlink() and os.path.samefile(src, dst):
            return  # already that file: rename(2) of one hard link onto another of the same file does nothing
                    # and would leave the temporary link behind
    tmp = dst.with_name(f".{dst.stem}.{os.getpid():08x}.tmp{dst.suffix}")
    try:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        os.link(src, tmp)
        os.replace(tmp, dst)
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()  # still there only when dst became the same file meanwhile (see above)
        return
    except OSError as exc:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        if exc.errno not in _LINK_FALLBACK_ERRNOS:
            raise
    write_bytes(dst, data)
