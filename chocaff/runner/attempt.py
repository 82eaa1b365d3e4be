"""One frame, guarded: whatever `job.process` raises becomes that frame's Failure, never the run's end.

Why: bad input must never stop a long run, and a bug in one frame is reported
with that frame's index. Runs in every executor (in-process, local workers, Ray
actors).
"""

from __future__ import annotations

import sys
import traceback

from chocaff.core.errors import USER_ERRORS
from chocaff.runner.disk import is_disk_full
from chocaff.runner.records import Failure, FrameJob, FrameOutcome


def failure_from_exception(index: str, exc: BaseException) -> Failure:
    """A user error names its file and problem; anything else is an internal error, on one line."""
    if isinstance(exc, USER_ERRORS):
        return Failure(index, "" if exc.path is None else str(exc.path), exc.problem)
    reason = " ".join(f"{type(exc).__name__}: {exc}".split())
    return Failure(index, "", f"internal error: {reason}")


_TRACEBACK_SHOWN = False


def _show_first_traceback(index: str) -> None:
    """The first unexpected error of this process goes to stderr in full, for the bug report."""
    global _TRACEBACK_SHOWN
    if not _TRACEBACK_SHOWN:
        _TRACEBACK_SHOWN = True
        print(f"chocaff: unexpected error on frame {index}:", file=sys.stderr)
        traceback.print_exc(file=sys.stderr)


def process_one(job: FrameJob, index: str) -> FrameOutcome:
    """job.process(index), with any exception turned into the frame's Failure.

    Bad input must never stop a long run; an unexpected exception (a bug) is a
    failure too, and its first traceback per process goes to stderr for the bug report.
    """
    try:
        outcome = job.process(index)
    except USER_ERRORS as exc:
        return FrameOutcome(index, None, failure_from_exception(index, exc))
    except OSError as exc:
        if is_disk_full(exc):  # not the frame's fault: the run stops, the frame stays to do (see run_frames)
            return FrameOutcome(index, None, None, disk_full=exc.filename or "")
        _show_first_traceback(index)
        return FrameOutcome(index, None, failure_from_exception(index, exc))
    except Exception as exc:  # noqa: BLE001 - see docstring
        _show_first_traceback(index)
        return FrameOutcome(index, None, failure_from_exception(index, exc))
    if not isinstance(outcome, FrameOutcome) or outcome.index != index:
        got = getattr(outcome, "index", type(outcome).__name__)
        return FrameOutcome(index, None, Failure(index, "", f"internal error: job returned {got!r} for frame {index}"))
    return outcome

