"""The records that cross the runner's boundary: a frame job, what a frame produced, what a run did.

Frozen dataclasses, pickled between the driver and its worker processes (or Ray
actors), so they live in a module every side imports and that imports no
executor.
"""

from __future__ import annotations

import signal
from dataclasses import asdict, dataclass, field
from typing import Callable, Protocol, runtime_checkable

from chocaff.dataset.manifest import FrameRecord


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
    """What `run_frames` did: the records in index order, the failures, and how the run ended."""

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


#: Called in the driver with each frame's outcome as it arrives.
OnOutcome = Callable[[FrameOutcome], None]
