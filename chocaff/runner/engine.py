"""Run a per-frame job over many frames: worker processes or Ray, resumable, deterministic.

Why it is built this way:
- One process per worker (multiprocessing "spawn", never fork: a forked GL
  context is undefined behaviour), each calling `job.setup()` once so it owns its
  renderer and reuses it for every frame it draws.
- Outputs depend only on the job and the frame index (`frame_rng`), never on
  which worker drew a frame or when, so any worker count gives the same bytes;
  records come back sorted by index.
- The driver is the only writer of the resume journal (append-only JSONL under
  `OUT/.chocaff-journal/`, flushed per frame). A frame is journalled only after
  its worker has renamed every file into place, so on the next run a journalled
  frame whose files still hash to the recorded sha256 is complete and is skipped.
- SIGINT/SIGTERM stop the run cleanly: no new frames start, workers finish the
  frame they are on, and the caller gets `interrupted=True` with the records of
  what is done, so it can still write a valid manifest.
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import pickle
import queue
import re
import signal
import sys
import threading
import time
import traceback
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Protocol, Sequence, runtime_checkable

import numpy as np

from chocaff.core import atomic
from chocaff.core.errors import USER_ERRORS, ChocaffError
from chocaff.core.images import sha256_file
from chocaff.core.paths import make_output_dir, refuse_linked_folders
from chocaff.dataset.manifest import FINISHED, HASH_LIST, FrameRecord, write_run_state

JOURNAL_DIR = ".chocaff-journal"
JOURNAL_FILE = "journal.jsonl"
FAILURES_FILE = "failures.jsonl"
JOURNAL_VERSION = 1
EXECUTORS = ("local", "ray")

#: Temporary names a killed run may leave: chocaff.core.atomic's ".<stem>.<8 random chars>.tmp<suffix>",
#: and the hard-link staging names ".<stem>.<hex pid>.tmp<suffix>" / ".<stem>.<hex pid>.lnk<suffix>".
_TMP_NAME = re.compile(r"^\..+\.([a-z0-9_]{8}\.tmp|[0-9a-f]+\.(tmp|lnk))(\.[^.]+)?$")


# --------------------------------------------------------------------------- records


@dataclass(frozen=True)
class Failure:
    """One failed frame; a line of OUT/failures.jsonl."""

    frame: str
    file: str
    reason: str

    def to_json(self) -> dict[str, str]:
        return asdict(self)


@dataclass(frozen=True)
class FrameOutcome:
    """What one frame produced.

    record None and failure None means the frame intentionally produced nothing
    (for example a frame the protocol drops); it is journalled and not redone.
    `extra_files` (path relative to OUT -> sha256) lists files the frame wrote
    that are not in `record.files` (for example a CHOC root beside the splits),
    so resume verifies them too.
    """

    index: str
    record: FrameRecord | None
    failure: Failure | None
    extra_files: dict[str, str] = field(default_factory=dict)
    disk_full: str | None = None  # set instead of a failure: the file system filled up (the frame stays to do)


@dataclass(frozen=True)
class RunResult:
    records: tuple[FrameRecord, ...]  # sorted by index: this run's and the verified skipped ones
    failures: tuple[Failure, ...]  # sorted by frame
    skipped: int  # frames found complete in the journal and not redone
    interrupted: bool  # stopped by SIGINT/SIGTERM before every frame was done
    seconds: float
    signum: int | None = None  # the signal that interrupted the run
    empty: int = 0  # frames that intentionally produced nothing
    pending: int = 0  # requested frames neither done nor failed (interrupted or strict stop)
    warnings: tuple[str, ...] = ()  # things the user must know (e.g. ran without the output-folder lock)

    @property
    def exit_code(self) -> int:
        """The CLI's exit status: 128+signal when interrupted (130 for SIGINT), 1 on failures, else 0."""
        if self.interrupted:
            return 128 + (self.signum or signal.SIGINT)
        return 1 if (self.failures or self.pending) else 0


@runtime_checkable
class FrameJob(Protocol):
    """A picklable per-frame job, built in the driver and shipped to every worker.

    Optional: `fingerprint() -> str`, a stable digest of the job's configuration;
    a journal written with another fingerprint is discarded instead of resumed.
    """

    def setup(self) -> None: ...

    def process(self, index: str) -> FrameOutcome: ...

    def teardown(self) -> None: ...


# --------------------------------------------------------------------------- pure helpers


def frame_rng(run_seed: int, index: "str | int") -> np.random.Generator:
    """The frame's own random generator: a function of (run seed, frame index) only."""
    seed, idx = int(run_seed), int(index)
    if seed < 0 or idx < 0:
        raise ValueError(f"seed and frame index must be non-negative, got {seed}, {idx}")
    return np.random.default_rng(np.random.SeedSequence([seed, idx]))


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


def _index_key(index: str) -> tuple[int, str]:
    return (int(index), index) if index.isdigit() else (sys.maxsize, index)


def _chunks(indices: Sequence[str], workers: int, cap: int) -> list[tuple[int, list[str]]]:
    """Contiguous runs of indices, small enough to balance load, large enough to be cheap."""
    if not indices:
        return []
    size = max(1, min(cap, math.ceil(len(indices) / (workers * 8))))
    return [(n, list(indices[i : i + size])) for n, i in enumerate(range(0, len(indices), size))]


def _failure_from_exception(index: str, exc: BaseException) -> Failure:
    if isinstance(exc, USER_ERRORS):
        return Failure(index, "" if exc.path is None else str(exc.path), exc.problem)
    reason = " ".join(f"{type(exc).__name__}: {exc}".split())
    return Failure(index, "", f"internal error: {reason}")


_TRACEBACK_SHOWN = False


def is_disk_full(exc: BaseException) -> bool:
    """ENOSPC (no space left) or EDQUOT (quota): the run must stop, no frame is to blame."""
    return isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT)


def process_one(job: FrameJob, index: str) -> FrameOutcome:
    """job.process(index), with any exception turned into the frame's Failure.

    Bad input must never stop a long run; an unexpected exception (a bug) is a
    failure too, and its first traceback per process goes to stderr for the bug report.
    """
    global _TRACEBACK_SHOWN
    try:
        outcome = job.process(index)
    except USER_ERRORS as exc:
        return FrameOutcome(index, None, _failure_from_exception(index, exc))
    except OSError as exc:
        if is_disk_full(exc):  # not the frame's fault: the run stops, the frame stays to do (see run_frames)
            return FrameOutcome(index, None, None, disk_full=exc.filename or "")
        if not _TRACEBACK_SHOWN:
            _TRACEBACK_SHOWN = True
            print(f"chocaff: unexpected error on frame {index}:", file=sys.stderr)
            traceback.print_exc(file=sys.stderr)
        return FrameOutcome(index, None, _failure_from_exception(index, exc))
    except Exception as exc:  # noqa: BLE001 - see docstring
        if not _TRACEBACK_SHOWN:
            _TRACEBACK_SHOWN = True
            print(f"chocaff: unexpected error on frame {index}:", file=sys.stderr)
            traceback.print_exc(file=sys.stderr)
        return FrameOutcome(index, None, _failure_from_exception(index, exc))
    if not isinstance(outcome, FrameOutcome) or outcome.index != index:
        got = getattr(outcome, "index", type(outcome).__name__)
        return FrameOutcome(index, None, Failure(index, "", f"internal error: job returned {got!r} for frame {index}"))
    return outcome


# --------------------------------------------------------------------------- journal


class Journal:
    """OUT/.chocaff-journal/journal.jsonl: the frames completed so far, one JSON line each.

    Only the driver writes it. A torn last line (a killed driver) is dropped when
    the journal is reopened, and the file is compacted then, so appends always
    start on a fresh line.
    """

    def __init__(self, out: Path, fingerprint: str | None, *, resume: bool) -> None:
        self.dir = out / JOURNAL_DIR
        self.path = self.dir / JOURNAL_FILE
        self.fingerprint = fingerprint
        self.dir.mkdir(parents=True, exist_ok=True)
        self._lock, lock_warning = _lock_folder(self.dir / "lock", out)
        self.warnings: tuple[str, ...] = (lock_warning,) if lock_warning else ()
        self.entries: dict[str, str] = self._load() if resume else {}
        header = {"kind": "header", "version": JOURNAL_VERSION, "fingerprint": fingerprint}
        lines = [_dumps(header)] + [self.entries[k] for k in sorted(self.entries, key=_index_key)]
        atomic.write_text(self.path, "".join(lines))
        self._fh = open(self.path, "a", encoding="utf-8")

    def _load(self) -> dict[str, str]:
        """frame -> its journal line (kept as text: a parsed row costs several times more memory)."""
        if not self.path.is_file():
            return {}
        entries: dict[str, str] = {}
        with open(self.path, encoding="utf-8", errors="replace") as fh:
            for n, line in enumerate(fh):
                try:
                    row = json.loads(line)
                except json.JSONDecodeError:
                    continue  # a torn line from a killed driver
                if not isinstance(row, dict):
                    continue
                kind, frame = row.get("kind"), row.get("frame")
                if kind == "header":
                    if n == 0 and (row.get("version") != JOURNAL_VERSION or row.get("fingerprint") != self.fingerprint):
                        return {}  # another job configuration wrote these outputs: redo everything
                elif isinstance(frame, str) and kind in ("record", "empty"):
                    entries[frame] = line if line.endswith("\n") else line + "\n"
                elif isinstance(frame, str) and kind == "failure":
                    entries.pop(frame, None)  # a later failure supersedes an older completion
        return entries

    def entry(self, frame: str) -> dict[str, Any]:
        return json.loads(self.entries[frame])

    def append(self, outcome: FrameOutcome) -> None:
        if outcome.failure is not None:
            row: dict[str, Any] = {"kind": "failure", "frame": outcome.index, "failure": outcome.failure.to_json()}
        elif outcome.record is not None:
            row = {"kind": "record", "frame": outcome.index, "record": outcome.record.to_json()}
        else:
            row = {"kind": "empty", "frame": outcome.index}
        if outcome.extra_files:
            row["extra_files"] = dict(outcome.extra_files)
        self._fh.write(_dumps(row))
        self._fh.flush()
        if os.environ.get("CHOCAFF_FSYNC"):
            os.fsync(self._fh.fileno())

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._fh.close()
        with contextlib.suppress(Exception):
            self._lock.close()


def _dumps(row: dict[str, Any]) -> str:
    return json.dumps(row, sort_keys=True) + "\n"


def _lock_folder(path: Path, out: Path) -> tuple[Any, str | None]:
    """Refuse a second run writing to the same OUT at the same time: chocaff.core.folder_lock (re-entrant, so
    a caller that took it before its first write, as `render` does, keeps it). Returns (hold, warning)."""
    from chocaff.core.folder_lock import acquire

    hold = acquire(out)
    return hold, hold.warning


def _entry_files(entry: dict[str, Any]) -> dict[str, str] | None:
    """rel path -> sha256 of everything a journalled frame wrote, None if it cannot be verified."""
    files: dict[str, str] = dict(entry.get("extra_files") or {})
    if entry["kind"] == "record":
        rec = entry.get("record") or {}
        paths, digests = rec.get("files") or {}, rec.get("sha256") or {}
        for kind, rel in paths.items():
            if kind not in digests:
                return None
            files[rel] = digests[kind]
    return files


def _verified(out: Path, entry: dict[str, Any]) -> bool:
    files = _entry_files(entry)
    if files is None:
        return False
    for rel, digest in files.items():
        path = out / rel
        try:
            if not path.is_file() or sha256_file(path) != digest:
                return False
        except OSError:
            return False
    return True


def remove_stray_temp_files(out: Path) -> int:
    """Delete chocaff.core.atomic temporary files a killed run left behind; return how many."""
    removed = 0
    for root, dirs, files in os.walk(out):
        dirs[:] = [d for d in dirs if d != JOURNAL_DIR]
        for name in files:
            if _TMP_NAME.match(name):
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(os.path.join(root, name))
                    removed += 1
    return removed


# --------------------------------------------------------------------------- progress


class _Progress:
    """A rich bar (frames done, frames/s, time left) on a terminal; silent otherwise."""

    def __init__(self, enabled: bool, description: str, total: int, done: int = 0) -> None:
        self._bar = None
        if not enabled:
            return
        from rich.console import Console

        console = Console(stderr=True)
        if not console.is_terminal:
            return
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            ProgressColumn,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )
        from rich.text import Text

        class _Rate(ProgressColumn):
            def render(self, task):  # type: ignore[no-untyped-def]
                speed = task.finished_speed or task.speed
                return Text("  -- frames/s" if speed is None else f"{speed:6.1f} frames/s")

        self._bar = Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            _Rate(),
            TimeElapsedColumn(),
            TextColumn("elapsed,"),
            TimeRemainingColumn(),
            TextColumn("left  {task.fields[note]}"),
            console=console,
        )
        # Frames done before start at `done` without counting towards the rate.
        self._task = self._bar.add_task(description, total=total, completed=done, note="")
        self._bar.start()

    def advance(self, n: int = 1) -> None:
        if self._bar is not None:
            self._bar.advance(self._task, n)

    def note(self, text: str) -> None:
        if self._bar is not None:
            self._bar.update(self._task, note=text)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()


# --------------------------------------------------------------------------- signals


class _StopFlag:
    """Set by SIGINT/SIGTERM (first: stop cleanly; second: stop now) or by a strict failure."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signum: int | None = None
        self.hard = False

    def trigger(self, signum: int | None = None) -> None:
        if signum is not None:
            if self.signum is not None:
                self.hard = True
            self.signum = signum
        self.event.set()

    @property
    def is_set(self) -> bool:
        return self.event.is_set()


def _handler_for(flag: _StopFlag):  # type: ignore[no-untyped-def]
    def handler(signum, _frame):  # type: ignore[no-untyped-def]
        if flag.signum is None:
            name = signal.Signals(signum).name
            print(f"\nchocaff: {name}: finishing the frames in progress, then stopping (again to stop now)", file=sys.stderr)
        flag.trigger(signum)

    return handler


def _reinstall_signals(flag: _StopFlag) -> None:
    """Put our handlers back after a library (Ray) replaced them."""
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, _handler_for(flag))


@contextlib.contextmanager
def _signals(flag: _StopFlag) -> Iterator[None]:
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    _reinstall_signals(flag)
    try:
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h if h is not None else signal.SIG_DFL)


# --------------------------------------------------------------------------- executors

OnOutcome = Callable[[FrameOutcome], None]


def _run_inprocess(job: FrameJob, indices: Sequence[str], flag: _StopFlag, on_outcome: OnOutcome) -> None:
    job.setup()
    try:
        for index in indices:
            if flag.is_set:
                break
            on_outcome(process_one(job, index))
    finally:
        job.teardown()


def _worker_main(wid: int, job_bytes: bytes, inq: Any, conn: Any, stop: Any) -> None:
    """A local worker: set the job up once, then draw the chunks the driver sends.

    Results go back over a pipe with synchronous sends (not a Queue, whose feeder
    thread may still hold messages when a crashing worker dies), so the driver
    knows exactly which frame a dead worker was on.
    """
    import multiprocessing as mp

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the driver decides when to stop
    own_stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: own_stop.set())
    parent = mp.parent_process()

    def orphaned() -> bool:
        return parent is not None and not parent.is_alive()

    def stopping() -> bool:
        return stop.is_set() or own_stop.is_set() or orphaned()

    try:
        job: FrameJob = pickle.loads(job_bytes)
        job.setup()
    except BaseException as exc:  # noqa: BLE001 - reported to the driver, which raises
        path = str(exc.path) if isinstance(exc, ChocaffError) and exc.path is not None else None
        problem = exc.problem if isinstance(exc, ChocaffError) else f"{type(exc).__name__}: {exc}"
        conn.send(("setup_failed", problem, path, traceback.format_exc()))
        return
    conn.send(("ready",))
    reason = "done"
    try:
        while reason == "done":
            try:
                task = inq.get(timeout=0.5)
            except queue.Empty:
                if stopping():
                    reason = "stopped"
                continue
            if task is None:
                break
            chunk_id, chunk = task
            for index in chunk:
                if stopping():
                    reason = "stopped"
                    break
                conn.send(("outcome", chunk_id, process_one(job, index)))
            else:
                conn.send(("chunk_done", chunk_id))
    finally:
        with contextlib.suppress(Exception):
            job.teardown()
        if not orphaned():
            with contextlib.suppress(Exception):
                conn.send(("exit", "stopped" if own_stop.is_set() else reason))


@dataclass
class _Worker:
    wid: int
    proc: Any
    inq: Any
    conn: Any  # the driver's end of the result pipe
    outstanding: dict[int, list[str]] = field(default_factory=dict)  # chunk id -> frames not yet reported
    ready: bool = False
    exited: bool = False
    sent_sentinel: bool = False


def _run_local(
    job_bytes: bytes, indices: Sequence[str], workers: int, flag: _StopFlag, on_outcome: OnOutcome
) -> None:
    import multiprocessing as mp
    from multiprocessing.connection import wait

    ctx = mp.get_context("spawn")
    stop = ctx.Event()
    pending: deque[tuple[int, list[str]]] = deque(_chunks(indices, workers, cap=32))
    next_chunk = len(pending)
    pool: dict[int, _Worker] = {}
    restarts_left = 2 * workers

    def start_worker() -> None:
        wid = len(pool)
        inq = ctx.Queue()
        mine, theirs = ctx.Pipe(duplex=False)
        proc = ctx.Process(target=_worker_main, args=(wid, job_bytes, inq, theirs, stop), name=f"chocaff-worker-{wid}", daemon=True)
        proc.start()
        theirs.close()
        pool[wid] = _Worker(wid, proc, inq, mine)

    def top_up(w: _Worker) -> None:
        if not w.ready or w.exited or w.sent_sentinel:
            return
        while not flag.is_set and pending and len(w.outstanding) < 2:
            chunk_id, chunk = pending.popleft()
            w.outstanding[chunk_id] = list(chunk)
            w.inq.put((chunk_id, chunk))
        if flag.is_set or (not pending and not w.outstanding):
            w.inq.put(None)
            w.sent_sentinel = True

    def died(w: _Worker) -> None:
        nonlocal next_chunk, restarts_left
        w.exited = True
        w.proc.join(timeout=5)
        lost = [i for c in w.outstanding.values() for i in c]
        w.outstanding.clear()
        if flag.is_set or (not lost and not pending):
            return
        # A worker died (a crash in GL or in the job): the frame it was on fails, the rest go back in the queue.
        code = w.proc.exitcode
        if lost:
            reason = f"worker process died (exit code {code}) while processing this frame"
            on_outcome(FrameOutcome(lost[0], None, Failure(lost[0], "", reason)))
            if lost[1:]:
                pending.appendleft((next_chunk, lost[1:]))
                next_chunk += 1
        if restarts_left <= 0:
            raise ChocaffError(f"worker processes keep dying (last exit code {code}); giving up")
        restarts_left -= 1
        start_worker()
        for other in pool.values():  # a worker that already got its sentinel cannot take the requeued frames
            top_up(other)

    def handle(w: _Worker, msg: tuple) -> None:
        kind = msg[0]
        if kind == "ready":
            w.ready = True
            top_up(w)
        elif kind == "outcome":
            _, chunk_id, outcome = msg
            left = w.outstanding.get(chunk_id)
            if left is not None and outcome.index in left:
                left.remove(outcome.index)
            on_outcome(outcome)
        elif kind == "chunk_done":
            w.outstanding.pop(msg[1], None)
            top_up(w)
        elif kind == "exit":
            w.exited = True
            w.proc.join(timeout=5)
            if msg[1] == "stopped" and not flag.is_set:
                flag.trigger(signal.SIGTERM)  # a worker was told to stop (SIGTERM to the group): so is the run
        elif kind == "setup_failed":
            _, problem, path, tb = msg
            w.exited = True
            flag.trigger()
            if path is None:
                print(f"chocaff: worker setup failed:\n{tb}", file=sys.stderr)
            raise ChocaffError(f"worker setup failed: {problem}", path)

    for _ in range(min(workers, len(pending))):
        start_worker()
    stopping = False
    try:
        while any(not w.exited for w in pool.values()):
            if flag.is_set and not stopping:
                stopping = True
                stop.set()
                for w in pool.values():
                    top_up(w)
            if flag.hard:
                for w in pool.values():
                    if not w.exited and w.proc.is_alive():
                        w.proc.terminate()
            live = {w.conn: w for w in pool.values() if not w.exited}
            for conn in wait(list(live), timeout=0.2):
                w = live[conn]
                try:
                    msg = conn.recv()
                except (EOFError, OSError):
                    died(w)  # the pipe closed without an "exit": the process is gone
                    continue
                handle(w, msg)
            for w in list(pool.values()):
                if not w.exited and not w.proc.is_alive() and not w.conn.poll():
                    died(w)
    finally:
        stop.set()
        for w in pool.values():
            with contextlib.suppress(Exception):
                if not w.sent_sentinel:
                    w.inq.put(None)
        deadline = time.monotonic() + 30
        for w in pool.values():
            w.proc.join(timeout=max(0.0, deadline - time.monotonic()))
            if w.proc.is_alive():
                w.proc.terminate()
                w.proc.join(timeout=5)
            w.inq.close()  # ends its feeder thread, so its semaphores are released before exit
            w.inq.cancel_join_thread()
            w.conn.close()


class _RayWorker:
    """The body of a Ray actor: one job (one renderer) per actor, chunks of frames per call."""

    def __init__(self, job_bytes: bytes) -> None:
        signal.signal(signal.SIGINT, signal.SIG_IGN) if threading.current_thread() is threading.main_thread() else None
        self.job: FrameJob = pickle.loads(job_bytes)
        self.job.setup()

    def ping(self) -> bool:
        return True

    def process_chunk(self, chunk: list[str]) -> list[FrameOutcome]:
        return [process_one(self.job, index) for index in chunk]

    def teardown(self) -> None:
        self.job.teardown()


def _driver_pythonpath() -> str:
    """This process's import path minus the interpreter's own folders (those Ray workers have already)."""
    prefixes = {os.path.realpath(p) for p in (sys.prefix, sys.base_prefix, sys.exec_prefix)}
    keep = []
    for p in [os.getcwd() if p == "" else p for p in sys.path]:
        real = os.path.realpath(p)
        if os.path.isdir(real) and not any(real == q or real.startswith(q + os.sep) for q in prefixes) and real not in keep:
            keep.append(real)
    extra = os.environ.get("PYTHONPATH")
    return os.pathsep.join(keep + ([extra] if extra else []))


def _ray_error_line(exc: BaseException) -> str:
    """The innermost one-line message of a Ray error (Ray wraps the worker's traceback)."""
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    for ln in reversed(lines):
        if re.match(r"^[A-Za-z_.]*(Error|Exception)\b", ln):
            return ln
    return lines[-1] if lines else type(exc).__name__


_SUSPECT = -1  # chunk tag: a frame to redo alone after its actor died


def _run_ray(
    job_bytes: bytes,
    indices: Sequence[str],
    workers: int | None,
    ray_address: str | None,
    flag: _StopFlag,
    on_outcome: OnOutcome,
) -> None:
    try:
        import ray
    except ImportError:
        raise ChocaffError("--executor ray needs the [ray] extra: pip install 'chocaff[ray]'") from None

    started_here = False
    if not ray.is_initialized():
        kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": True}
        if ray_address is None:
            # A local instance: its workers import what this process imports, as spawned workers do.
            kwargs["num_cpus"] = workers or default_workers()
            kwargs["runtime_env"] = {"env_vars": {"PYTHONPATH": _driver_pythonpath()}}
        try:
            ray.init(address=ray_address, **kwargs)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise ChocaffError(f"cannot connect to the Ray cluster at {ray_address or 'a new local instance'} ({exc})") from None
        started_here = True
    try:
        if workers is None:
            workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
        actor_cls = ray.remote(num_cpus=1)(_RayWorker)
        chunks = deque(_chunks(indices, workers, cap=4))
        n_actors = min(workers, len(chunks))
        actors = [actor_cls.remote(job_bytes) for _ in range(n_actors)]
        try:
            ray.get([a.ping.remote() for a in actors])
        except ray.exceptions.RayError as exc:
            raise ChocaffError(f"Ray worker setup failed: {_ray_error_line(exc)}") from None
        _reinstall_signals(flag)  # ray.init sets its own SIGTERM handler
        inflight: dict[Any, tuple[int, Any, list[str]]] = {}  # ref -> (slot, actor, chunk)
        restarts_left = 2 * n_actors + 8

        suspects: set[Any] = set()  # refs of frames redone alone after their actor died

        def fill(a: int) -> None:
            """Keep two calls queued per actor; a suspect frame runs alone, so a crash names it."""
            mine = [ref for ref, (slot, _, _) in inflight.items() if slot == a]
            while len(mine) < 2 and chunks and not flag.is_set and not suspects.intersection(mine):
                tag, chunk = chunks[0]
                if tag == _SUSPECT and mine:
                    break
                chunks.popleft()
                ref = actors[a].process_chunk.remote(chunk)
                inflight[ref] = (a, actors[a], chunk)
                mine.append(ref)
                if tag == _SUSPECT:
                    suspects.add(ref)

        for a in range(n_actors):
            fill(a)
        cancelled = False
        while inflight:
            if flag.is_set and not cancelled:
                # Calls still queued behind an actor's current one are dropped; running ones finish.
                cancelled = True
                for ref in list(inflight):
                    with contextlib.suppress(Exception):
                        ray.cancel(ref, force=False)
            if flag.hard:
                for actor in actors:
                    with contextlib.suppress(Exception):
                        ray.kill(actor)
                break
            ready, _ = ray.wait(list(inflight), num_returns=1, timeout=0.2)
            for ref in ready:
                a, actor, chunk = inflight.pop(ref)
                suspect = ref in suspects
                suspects.discard(ref)
                try:
                    outcomes = ray.get(ref)
                except ray.exceptions.TaskCancelledError:
                    continue  # stopping: these frames stay pending
                except ray.exceptions.RayActorError as exc:
                    # The actor died and took its results with it. Redo its frames one per call, each alone
                    # on its actor: a frame that kills its actor on its own is the culprit and fails.
                    if suspect:
                        reason = f"Ray worker died while processing this frame ({_ray_error_line(exc)})"
                        on_outcome(FrameOutcome(chunk[0], None, Failure(chunk[0], "", reason)))
                    else:
                        chunks.extendleft((_SUSPECT, [i]) for i in reversed(chunk))
                    if actors[a] is actor:
                        if restarts_left <= 0:
                            raise ChocaffError(f"Ray workers keep dying; giving up ({_ray_error_line(exc)})") from None
                        restarts_left -= 1
                        actors[a] = actor_cls.remote(job_bytes)
                    fill(a)
                    continue
                for outcome in outcomes:
                    on_outcome(outcome)
                fill(a)
        for actor in actors:
            with contextlib.suppress(Exception):
                ray.get(actor.teardown.remote(), timeout=30)
            with contextlib.suppress(Exception):
                ray.kill(actor)
    finally:
        if started_here:
            ray.shutdown()


# --------------------------------------------------------------------------- the entry point


def run_frames(
    job: FrameJob,
    indices: Sequence[str],
    out: "str | Path",
    *,
    workers: int | None = None,
    executor: str = "local",
    ray_address: str | None = None,
    resume: bool = True,
    strict: bool = False,
    progress: bool = True,
    description: str = "rendering",
    on_frame: Callable[[FrameOutcome], None] | None = None,
    extra_files: "dict[str, str] | None" = None,
) -> RunResult:
    """Process every frame index with `job`; write OUT/failures.jsonl; return the records in index order.

    workers: processes (local) or Ray actors; None = every core (or the cluster's CPUs).
    workers=1 runs in this process. resume: skip frames the journal says are done
    and whose files still verify. strict: stop at the first failure.
    on_frame: called in this process with each outcome as it arrives (benchmarks, custom UIs).
    extra_files: files the caller wrote beside the frames (path relative to OUT -> sha256); with every
    frame's `FrameOutcome.extra_files` they are listed in OUT/files.sha256, which `chocaff check` verifies.
    """
    t0 = time.monotonic()
    if executor not in EXECUTORS:
        raise ChocaffError(f"unknown executor {executor!r} (expected {' or '.join(EXECUTORS)})")
    if workers is not None and workers < 1:
        raise ChocaffError(f"--workers must be at least 1, got {workers}")
    out = make_output_dir(out, "--out")
    refuse_linked_folders(out)
    wanted = sorted({str(i) for i in indices}, key=_index_key)
    fingerprint = job.fingerprint() if callable(getattr(job, "fingerprint", None)) else None  # type: ignore[attr-defined]
    space = _DiskUse(out)
    journal = None
    try:
        journal = Journal(out, fingerprint, resume=resume)
        write_run_state(out, {"state": "running", "expected": len(wanted)})
    except OSError as exc:
        if journal is not None:
            journal.close()
        if is_disk_full(exc):
            raise ChocaffError("disk full before the first frame: free some space and run the same command again",
                               out) from None
        raise
    disk_full: list[str] = []  # the file a worker (or the journal) could not write: the run stops
    try:
        remove_stray_temp_files(out)
        done: dict[str, FrameRecord | None] = {}
        hashes: dict[str, str] = {}  # frame -> its lines of files.sha256 (text: small in memory)
        skipped = 0
        candidates = [i for i in wanted if i in journal.entries]
        if candidates:
            threads = max(1, workers or default_workers())
            with ThreadPoolExecutor(threads) as pool:  # hashing releases the GIL
                checks = list(pool.map(lambda i: _verified(out, journal.entry(i)), candidates))
            for index, ok in zip(candidates, checks):
                if ok:
                    entry = journal.entry(index)
                    done[index] = FrameRecord.from_json(entry["record"]) if entry["kind"] == "record" else None
                    skipped += 1
                    hashes[index] = _sha_lines(entry.get("extra_files"))
        todo = [i for i in wanted if i not in done]

        failures: list[Failure] = []
        flag = _StopFlag()
        bar = _Progress(progress, description, total=len(wanted), done=skipped)
        if skipped:
            bar.note(f"{skipped} skipped (done before)")

        def on_outcome(outcome: FrameOutcome) -> None:
            if outcome.disk_full is not None:
                disk_full.append(outcome.disk_full)
                flag.trigger()
                return
            try:
                journal.append(outcome)
            except OSError as exc:
                if not is_disk_full(exc):
                    raise
                disk_full.append(str(journal.path))  # the frame's files stay unjournalled: it is redone on resume
                flag.trigger()
                return
            if outcome.failure is not None:
                failures.append(outcome.failure)
                if strict:
                    flag.trigger()
            else:
                done[outcome.index] = outcome.record
                hashes[outcome.index] = _sha_lines(outcome.extra_files)
            bar.advance()
            if on_frame is not None:
                on_frame(outcome)

        try:
            with _signals(flag):
                if todo:
                    n = workers or (default_workers() if executor == "local" else None)
                    if executor == "local" and (n == 1 or len(todo) == 1):
                        _run_inprocess(job, todo, flag, on_outcome)
                    elif executor == "local":
                        _run_local(_pickle_job(job), todo, min(n, len(todo)), flag, on_outcome)
                    else:
                        _run_ray(_pickle_job(job), todo, n, ray_address, flag, on_outcome)
        finally:
            bar.close()
    finally:
        journal.close()

    failures.sort(key=lambda f: (_index_key(f.frame), f.file, f.reason))
    records = tuple(sorted((r for r in done.values() if r is not None), key=lambda r: _index_key(r.index)))
    failed = {f.frame for f in failures}
    pending = sum(1 for i in wanted if i not in done and i not in failed)
    interrupted = flag.signum is not None and pending > 0
    state = "disk full" if disk_full else ("interrupted" if interrupted else ("stopped" if pending else FINISHED))
    completion = {"state": state, "expected": len(wanted), "written": len(records),
                  "empty": sum(1 for r in done.values() if r is None), "failed": len(failures), "pending": pending,
                  "complete": pending == 0 and not failures, "failures": [f.to_json() for f in failures[:100]]}
    try:
        atomic.write_jsonl(out / FAILURES_FILE, [f.to_json() for f in failures])
        text = _sha_lines(extra_files) + "".join(hashes[i] for i in sorted(hashes, key=_index_key))
        if text:
            atomic.write_text(out / HASH_LIST, text)
        write_run_state(out, completion)
    except OSError as exc:
        if not is_disk_full(exc):
            raise
        disk_full.append(str(out / FAILURES_FILE))
    if disk_full:
        done_now = len(done) + len(failures) - skipped
        raise ChocaffError(f"disk full (while writing {disk_full[0]}): stopped after {len(wanted) - pending} of "
                           f"{len(wanted)} frames; {space.needed(done_now, pending)}; nothing is half-written: "
                           "free the space and run the same command again to finish", out)
    return RunResult(
        records=records,
        failures=tuple(failures),
        skipped=skipped,
        interrupted=interrupted,
        seconds=time.monotonic() - t0,
        signum=flag.signum if interrupted else None,
        empty=sum(1 for r in done.values() if r is None),
        pending=pending,
        warnings=journal.warnings,
    )


def _sha_lines(files: "dict[str, str] | None") -> str:
    """`sha256sum` lines ("<hex>  <path>"), so `cd OUT && sha256sum -c files.sha256` verifies them too."""
    return "".join(f"{files[p]}  {p}\n" for p in sorted(files or {}))


class _DiskUse:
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


def _pickle_job(job: FrameJob) -> bytes:
    try:
        return pickle.dumps(job)
    except Exception as exc:  # noqa: BLE001
        raise ChocaffError(f"the frame job cannot be sent to worker processes ({type(exc).__name__}: {exc})") from None


def iter_journal(out: "str | Path") -> Iterable[dict[str, Any]]:
    """The journal's rows (for tools and tests); torn lines skipped."""
    path = Path(out) / JOURNAL_DIR / JOURNAL_FILE
    if not path.is_file():
        return []
    rows = []
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        with contextlib.suppress(json.JSONDecodeError):
            rows.append(json.loads(line))
    return rows
