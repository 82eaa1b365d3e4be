"""`run_frames`: a per-frame job over many frames, resumable and deterministic, on any executor.

Why it is built this way:
- Outputs depend only on the job and the frame index (`chocaff.runner.seeds`),
  never on which worker drew a frame or when, so any worker count gives the same
  bytes; records come back sorted by index.
- The driver (this process) is the only writer of the journal, OUT/failures.jsonl,
  OUT/files.sha256 and the run state; workers write only their frames' files.
- Where the frames are drawn is the executor's business: this process
  (`workers=1`), local worker processes (`chocaff.runner.local`) or Ray actors
  (`chocaff.runner.ray_pool`); all of them report each frame's outcome here.
"""

from __future__ import annotations

import pickle
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Callable, Sequence

from chocaff.core import atomic
from chocaff.core.errors import ChocaffError
from chocaff.core.paths import make_output_dir
from chocaff.dataset.manifest import FINISHED, HASH_LIST, FrameRecord, write_run_state
from chocaff.runner.disk import DiskUse, is_disk_full
from chocaff.runner.journal import Journal, remove_stray_temp_files, verified
from chocaff.runner.local import run_inprocess, run_local
from chocaff.runner.progress import Progress
from chocaff.runner.ray_pool import run_ray
from chocaff.runner.records import Failure, FrameJob, FrameOutcome, RunResult
from chocaff.runner.shards import default_workers, index_key
from chocaff.runner.signals import StopFlag, handle_signals

FAILURES_FILE = "failures.jsonl"
EXECUTORS = ("local", "ray")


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
    out = make_output_dir(out, "--out")  # refuses links planted inside OUT
    wanted = sorted({str(i) for i in indices}, key=index_key)
    fingerprint_of = getattr(job, "fingerprint", None)  # optional: FrameJob does not require it
    fingerprint = fingerprint_of() if callable(fingerprint_of) else None
    space = DiskUse(out)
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
                checks = list(pool.map(lambda i: verified(out, journal.entry(i)), candidates))
            for index, ok in zip(candidates, checks):
                if ok:
                    entry = journal.entry(index)
                    done[index] = FrameRecord.from_json(entry["record"]) if entry["kind"] == "record" else None
                    skipped += 1
                    hashes[index] = _sha_lines(entry.get("extra_files"))
        todo = [i for i in wanted if i not in done]

        failures: list[Failure] = []
        flag = StopFlag()
        bar = Progress(progress, description, total=len(wanted), done=skipped)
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
            with handle_signals(flag):
                if todo:
                    n = workers or default_workers()
                    if executor == "local" and (n == 1 or len(todo) == 1):
                        run_inprocess(job, todo, flag, on_outcome)
                    elif executor == "local":
                        run_local(_pickle_job(job), todo, min(n, len(todo)), flag, on_outcome)
                    else:  # Ray: one actor per CPU of the cluster unless --workers says
                        run_ray(_pickle_job(job), todo, workers, ray_address, flag, on_outcome)
        finally:
            bar.close()
    finally:
        journal.close()

    failures.sort(key=lambda f: (index_key(f.frame), f.file, f.reason))
    records = tuple(sorted((r for r in done.values() if r is not None), key=lambda r: index_key(r.index)))
    failed = {f.frame for f in failures}
    pending = sum(1 for i in wanted if i not in done and i not in failed)
    interrupted = flag.signum is not None and pending > 0
    state = "disk full" if disk_full else ("interrupted" if interrupted else ("stopped" if pending else FINISHED))
    completion = {"state": state, "expected": len(wanted), "written": len(records),
                  "empty": sum(1 for r in done.values() if r is None), "failed": len(failures), "pending": pending,
                  "complete": pending == 0 and not failures, "failures": [f.to_json() for f in failures[:100]]}
    try:
        atomic.write_jsonl(out / FAILURES_FILE, [f.to_json() for f in failures])
        text = _sha_lines(extra_files) + "".join(hashes[i] for i in sorted(hashes, key=index_key))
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
    return "".join(f"{sha}  {p}\n" for p, sha in sorted((files or {}).items()))


def _pickle_job(job: FrameJob) -> bytes:
    try:
        return pickle.dumps(job)
    except Exception as exc:  # noqa: BLE001 - pickle raises many types for what it cannot send
        raise ChocaffError(f"the frame job cannot be sent to worker processes ({type(exc).__name__}: {exc})") from None

