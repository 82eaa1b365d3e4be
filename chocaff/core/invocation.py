"""The command line this process runs (`chocaff render --out X ...`), for "run it again" hints.

Why: an interrupted, killed or disk-full render is finished by running the same command again, and
`check` (perhaps days later, perhaps by someone else) should say which command that is. The CLI records
its argv here (`chocaff.cli.main`); the runner copies it into `OUT/.chocaff-journal/run.json`. Library
callers (a Python script driving `run_new_full`) record nothing and get the generic hint.
"""

from __future__ import annotations

import shlex
from typing import Sequence

_command: "str | None" = None


def record(argv: Sequence[str]) -> None:
    """Remember this process's command line, with the folder it ran in (its paths may be relative)."""
    global _command
    import os

    try:
        here = os.getcwd()
    except OSError:  # the working folder was removed
        here = None
    command = shlex.join(["chocaff", *map(str, argv)])
    _command = command if here is None else f"cd {shlex.quote(here)} && {command}"


def command_line() -> "str | None":
    return _command


def again_hint(command: object) -> str:
    """How to finish a run: the exact command when it is known."""
    if isinstance(command, str) and command.strip():
        return f"run the same command again to finish it: {' '.join(command.split())}"
    return "run the same command again to finish it"
