"""Frames over Ray actors: one job (one renderer) per actor, chunks of frames per call.

Why Ray: to spread a run over several machines (`--executor ray`). A local
instance started here gets this process's import path, as spawned workers do. An
actor that dies takes its results with it: its frames are redone one per call,
each alone on its actor, so a frame that kills its actor on its own is the one
that fails.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import re
import signal
import sys
import threading
from collections import deque
from typing import Any, Sequence

from chocaff.core.errors import ChocaffError
from chocaff.runner.attempt import process_one
from chocaff.runner.records import Failure, FrameJob, FrameOutcome, OnOutcome
from chocaff.runner.shards import chunks, default_workers
from chocaff.runner.signals import StopFlag, reinstall_signals


class RayWorker:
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


def run_ray(
    job_bytes: bytes,
    indices: Sequence[str],
    workers: int | None,
    ray_address: str | None,
    flag: StopFlag,
    on_outcome: OnOutcome,
) -> None:
    """The frames over Ray actors (on the cluster at `ray_address`, or a local instance started and stopped
    here); returns when all are done or the flag stopped the run."""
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
        actor_cls = ray.remote(num_cpus=1)(RayWorker)
        waiting = deque(chunks(indices, workers, cap=4))
        n_actors = min(workers, len(waiting))
        actors = [actor_cls.remote(job_bytes) for _ in range(n_actors)]
        try:
            ray.get([a.ping.remote() for a in actors])
        except ray.exceptions.RayError as exc:
            raise ChocaffError(f"Ray worker setup failed: {_ray_error_line(exc)}") from None
        reinstall_signals(flag)  # ray.init sets its own SIGTERM handler
        inflight: dict[Any, tuple[int, Any, list[str]]] = {}  # ref -> (slot, actor, chunk)
        restarts_left = 2 * n_actors + 8

        suspects: set[Any] = set()  # refs of frames redone alone after their actor died

        def fill(a: int) -> None:
            """Keep two calls queued per actor; a suspect frame runs alone, so a crash names it."""
            mine = [ref for ref, (slot, _, _) in inflight.items() if slot == a]
            while len(mine) < 2 and waiting and not flag.is_set and not suspects.intersection(mine):
                tag, chunk = waiting[0]
                if tag == _SUSPECT and mine:
                    break
                waiting.popleft()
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
                        waiting.extendleft((_SUSPECT, [i]) for i in reversed(chunk))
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
