"""User-facing errors.

A ChocaffError is an expected failure caused by input (a broken mesh, a missing
field, a wrong image size). Its message is one line that names the file and the
problem; the CLI prints it without a traceback and exits non-zero.
"""

from __future__ import annotations

from pathlib import Path

from renderers.errors import RendererError


class ChocaffError(Exception):
    """An input problem, reported as `<file>: <problem>` on one line."""

    def __init__(self, problem: str, path: "str | Path | None" = None) -> None:
        self.path = None if path is None else Path(path)
        self.problem = " ".join(str(problem).split())
        super().__init__(f"{self.path}: {self.problem}" if self.path is not None else self.problem)


#: Errors that are the user's input, not a bug: the CLI prints them on one line and
#: the runner records them as a frame's failure. `RendererError` comes from the
#: renderers layer, which cannot import ChocaffError.
USER_ERRORS: tuple[type[ChocaffError], type[RendererError]] = (ChocaffError, RendererError)
