"""The output-folder lock: a second run into a folder another run is writing to is refused, with the folder
named, while the first goes on; once the first has finished the folder is free again."""

from __future__ import annotations

import errno
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from chocaff.core.errors import ChocaffError
from runner_jobs import NoiseJob, names

TESTS = Path(__file__).resolve().parent

_HOLDER = """
import sys
from runner_jobs import NoiseJob, names
from chocaff.runner.driver import run_frames
out = sys.argv[1]
run_frames(NoiseJob(out, sleep=0.1), names(1, 30), out, workers=1, progress=False)
"""


def test_a_second_run_into_the_same_folder_is_refused_while_the_first_runs(tmp_path):
    from chocaff.core.errors import ChocaffError
    from chocaff.runner.driver import run_frames
    from chocaff.runner.journal import JOURNAL_DIR

    out = tmp_path / "out"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}
    first = subprocess.Popen([sys.executable, "-c", _HOLDER, str(out)], env=env, stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True)
    try:
        journal = out / JOURNAL_DIR / "journal.jsonl"
        deadline = time.monotonic() + 120
        while not (journal.is_file() and '"record"' in journal.read_text()):
            assert first.poll() is None and time.monotonic() < deadline, first.communicate()[0]
            time.sleep(0.05)
        with pytest.raises(ChocaffError, match="another chocaff run") as exc:
            run_frames(NoiseJob(str(out)), names(1, 30), out, workers=1, progress=False)
        assert str(out) in str(exc.value)
        assert first.poll() is None  # refused while the first run was still writing
    finally:
        output = first.communicate(timeout=120)[0]
    assert first.returncode == 0, output
    again = run_frames(NoiseJob(str(out), sleep=0.1), names(1, 30), out, workers=1, progress=False)
    assert again.skipped == 30  # the lock went with the first run; its frames are all there


def test_runner_says_when_it_runs_without_the_lock(tmp_path, monkeypatch):
    import fcntl

    from chocaff.render import report
    from chocaff.runner.driver import run_frames
    from runner_jobs import NoiseJob, names

    def no_lock(fd, op):
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(fcntl, "flock", no_lock)
    res = run_frames(NoiseJob(str(tmp_path)), names(1, 3), tmp_path, workers=1, progress=False)
    assert len(res.records) == 3
    assert len(res.warnings) == 1 and "running unlocked" in res.warnings[0]
    summary = report.summarise(res.records, res.failures, run=res)
    assert summary["run"]["warnings"] == list(res.warnings)


def test_runner_lock_refuses_a_second_run(tmp_path):
    from chocaff.runner.journal import Journal

    first = Journal(tmp_path, "f", resume=True)
    try:
        with pytest.raises(ChocaffError, match="another chocaff run is writing to this output folder"):
            Journal(tmp_path, "f", resume=True)
    finally:
        first.close()
    Journal(tmp_path, "f", resume=True).close()  # free again once the first run ends
