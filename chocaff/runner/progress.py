"""The run's progress bar: frames done, frames per second, time left; on a terminal only.

Why its own module: rich is imported only when a bar is shown, and the driver
only calls `advance`, `note` and `close`, whatever draws them.
"""

from __future__ import annotations


class Progress:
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
            Task,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )
        from rich.text import Text

        class _Rate(ProgressColumn):
            def render(self, task: Task) -> Text:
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


