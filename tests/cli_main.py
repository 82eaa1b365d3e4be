"""Run `chocaff.cli.main` in this process, as the `chocaff` command runs it, for tests of what a user sees.

Unlike typer's CliRunner this goes through `main`: a user error is one line on stderr and exit 1, and the
command line is recorded (chocaff.core.invocation). Any other exception propagates, so a traceback the
user would have seen fails the test with that traceback.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

from chocaff.core.errors import USER_ERRORS, ChocaffError


def run_main(args: list[str], capsys) -> tuple[int, str]:
    """(exit status, stderr) of `chocaff ARGS`; a refusal must be exactly one line."""
    from chocaff.cli import main

    capsys.readouterr()
    with pytest.raises(SystemExit) as info:
        main([str(a) for a in args])
    err = capsys.readouterr().err
    code = info.value.code if isinstance(info.value.code, int) else 1
    if code:
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    return code, err


def read_only_folder(path: Path) -> "tuple[Path, callable]":
    """A folder nothing can be written in (a read-only tmpfs for root, mode 0500 otherwise), filled first by
    the caller through `fill(path)`; returns (path, release). Skips where neither is possible."""
    path.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0:
        return path, lambda: path.chmod(0o700)
    if shutil.which("mount") is None or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=8m", "tmpfs", str(path)],
                                                       capture_output=True).returncode:
        pytest.skip("cannot mount a tmpfs here (needs root and mount)")
    return path, lambda: subprocess.run(["umount", "-l", str(path)], capture_output=True)


def make_read_only(path: Path) -> None:
    if os.geteuid() != 0:
        path.chmod(0o500)
        return
    if subprocess.run(["mount", "-o", "remount,ro", str(path)], capture_output=True).returncode:
        pytest.skip("cannot remount a tmpfs read-only here")


def tree_state(root: Path) -> dict[str, tuple[str, int]]:
    """rel path -> (sha256, mtime_ns) of every file under root (links listed by their target's bytes)."""
    import hashlib

    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file():
            out[p.relative_to(root).as_posix()] = (hashlib.sha256(p.read_bytes()).hexdigest(), p.stat().st_mtime_ns)
    return out


class CliResult:
    def __init__(self, exit_code: int, output: str) -> None:
        self.exit_code, self.output = exit_code, output


def cli(args: list[str]) -> CliResult:
    """Run the CLI through typer's CliRunner as `chocaff.cli.main` would report it: a user error is one line and
    exit 1; anything else fails the test."""
    from typer.testing import CliRunner

    from chocaff.cli import app

    res = CliRunner().invoke(app, args)
    exc = res.exception
    if exc is None or isinstance(exc, SystemExit):
        return CliResult(res.exit_code, res.output)
    if isinstance(exc, USER_ERRORS):
        return CliResult(1, res.output + f"error: {exc}\n")
    raise exc  # a traceback: the test fails with it


def one_line(exc: ChocaffError) -> str:
    text = str(exc)
    assert "\n" not in text and "Traceback" not in text
    return text


def mount_tmpfs(path: Path, size: str) -> bool:
    """Mount a tmpfs of `size` at `path` (root only); False where that is not possible."""
    path.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    return subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
                          capture_output=True).returncode == 0
