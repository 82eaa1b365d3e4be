"""Frames in this process, or over local worker processes (multiprocessing "spawn", never fork).

Why spawn: a forked OpenGL context is undefined behaviour. Each worker calls
`job.setup()` once, so it owns its renderer and reuses it for every frame it
draws. A worker that dies (a crash in GL or in the job) fails the frame it was
on; the rest of its frames go back in the queue and a new worker takes over.
"""

from __future__ import annotations

import contextlib
import pickle
import queue
import signal
import sys
import threading
import time
import traceback
from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Sequence, cast

from chocaff.core.errors import ChocaffError
from chocaff.runner.attempt import process_one
from chocaff.runner.records import Failure, FrameJob, FrameOutcome, OnOutcome
from chocaff.runner.shards import chunks
from chocaff.runner.signals import StopFlag

if TYPE_CHECKING:
    from multiprocessing.connection import Connection
    from multiprocessing.process import BaseProcess
    from multiprocessing.queues import Queue
    from multiprocessing.synchronize import Event


def run_inprocess(job: FrameJob, indices: Sequence[str], flag: StopFlag, on_outcome: OnOutcome) -> None:
    """Every frame in this process, in order (one worker, or one frame: no process to start)."""
    job.setup()
    try:
        for index in indices:
            if flag.is_set:
                break
            on_outcome(process_one(job, index))
    finally:
        job.teardown()


def _worker_main(wid: int, job_bytes: bytes, inq: Queue, conn: Connection, stop: Event) -> None:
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
    proc: BaseProcess
    inq: Queue
    conn: Connection  # the driver's end of the result pipe
    outstanding: dict[int, list[str]] = field(default_factory=dict)  # chunk id -> frames not yet reported
    ready: bool = False
    exited: bool = False
    sent_sentinel: bool = False


def run_local(
    job_bytes: bytes, indices: Sequence[str], workers: int, flag: StopFlag, on_outcome: OnOutcome
) -> None:
    """The frames over `workers` spawned processes, two chunks queued per worker; returns when all are done
    or the flag stopped the run."""
    import multiprocessing as mp
    from multiprocessing.connection import wait

    ctx = mp.get_context("spawn")
    stop = ctx.Event()
    pending: deque[tuple[int, list[str]]] = deque(chunks(indices, workers, cap=32))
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
            for conn in cast("list[Connection]", wait(list(live), timeout=0.2)):  # the ready ones of `live`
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
