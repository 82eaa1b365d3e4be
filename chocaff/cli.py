"""The `chocaff` command line.

Each subcommand lives in its own module under `chocaff.commands` and registers
itself on the app; this file only assembles them and turns ChocaffError into a
one-line message and a non-zero exit.
"""

from __future__ import annotations

import errno
import importlib
import sys

import typer

from chocaff import __version__
from chocaff.core.errors import USER_ERRORS

app = typer.Typer(
    name="chocaff",
    help="Generate CHOC-AFF style affordance-segmentation data for hand-held containers, and train ACANet on it.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)

#: Subcommand modules, in the order `--help` lists them (data flow order).
COMMAND_MODULES: tuple[str, ...] = (
    "label_mesh",
    "library",
    "grasps",
    "describe_background",
    "render",
    "setup_cycles",
    "split",
    "crop",
    "export",
    "check",
    "upgrade",
    "preview",
    "train",
    "evaluate",
    "predict",
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"chocaff {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version and exit."),
) -> None:
    """Generate CHOC-AFF style affordance-segmentation data for hand-held containers, and train ACANet on it."""


for _name in COMMAND_MODULES:
    importlib.import_module(f"chocaff.commands.{_name}").register(app)


#: OSErrors that are the machine's state, not a bug: one line, never a traceback.
_FULL = (errno.ENOSPC, errno.EDQUOT)
_DENIED = (errno.EACCES, errno.EPERM, errno.EROFS)


def main(argv: "list[str] | None" = None) -> None:
    from chocaff.core import invocation

    invocation.record(sys.argv[1:] if argv is None else argv)
    try:
        app(args=argv, prog_name="chocaff", standalone_mode=True)
    except USER_ERRORS as exc:
        typer.echo(f"error: {exc}", err=True)
        sys.exit(1)
    except OSError as exc:
        if exc.errno in _FULL:
            # Every write is atomic (temporary file, then rename), so nothing is half-written.
            typer.echo(f"error: {exc.filename or 'output'}: disk full ({exc.strerror}); nothing is half-written: "
                       "free some space and run the same command again", err=True)
        elif exc.errno in _DENIED:  # commands check their outputs up front; this catches what changed since
            typer.echo(f"error: {exc.filename or 'output'}: cannot write ({exc.strerror}); nothing is half-written",
                       err=True)
        else:
            raise
        sys.exit(1)
