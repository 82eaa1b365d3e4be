"""SIGINT/SIGTERM during a run: the first stops it cleanly, a second stops it now.

Why: a stopped run must still leave a valid dataset. On the first signal no new
frames start and workers finish the frame they are on, so the caller gets
`interrupted=True` with the records of what is done and can write a manifest.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from types import FrameType
from typing import Callable, Iterator


class StopFlag:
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


def _handler_for(flag: StopFlag) -> Callable[[int, FrameType | None], None]:
    def handler(signum: int, _frame: FrameType | None) -> None:
        if flag.signum is None:
            name = signal.Signals(signum).name
            print(f"\nchocaff: {name}: finishing the frames in progress, then stopping (again to stop now)", file=sys.stderr)
        flag.trigger(signum)

    return handler


def reinstall_signals(flag: StopFlag) -> None:
    """Put our handlers back after a library (Ray) replaced them."""
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, _handler_for(flag))


@contextlib.contextmanager
def handle_signals(flag: StopFlag) -> Iterator[None]:
    """Our SIGINT/SIGTERM handlers for the block (main thread only), the previous ones back after it."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    reinstall_signals(flag)
    try:
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h if h is not None else signal.SIG_DFL)

