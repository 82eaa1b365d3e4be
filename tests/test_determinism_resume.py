"""Kill a run midway (SIGTERM to the driver, Ctrl-C to the process group), resume it, and
check the result equals an uninterrupted run byte for byte."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from chocaff.dataset.manifest import write_manifest
from chocaff.runner.driver import run_frames
from chocaff.runner.journal import JOURNAL_DIR, iter_journal
from runner_jobs import NoiseJob, names, tree_hashes

TESTS = Path(__file__).resolve().parent
FRAMES = names(1, 60)

SCRIPT = """
import sys
sys.path.insert(0, {tests!r})
from runner_jobs import NoiseJob, names
from chocaff.dataset.manifest import write_manifest
from chocaff.runner.driver import run_frames

if __name__ == "__main__":
    out = sys.argv[1]
    res = run_frames(NoiseJob(out, sleep=0.05, fail=("000030",)), names(1, 60), out, workers=2, progress=False)
    write_manifest(out + "/training/manifest.jsonl", list(res.records))
    print("done", len(res.records), res.interrupted, flush=True)
    sys.exit(res.exit_code)
"""


def _complete(out: Path, frames, **job_kw) -> None:
    res = run_frames(NoiseJob(str(out), fail=("000030",), **job_kw), frames, out, workers=2, progress=False)
    write_manifest(out / "training" / "manifest.jsonl", list(res.records))
    return res


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> dict[str, str]:
    out = tmp_path_factory.mktemp("reference")
    _complete(out, FRAMES)
    return tree_hashes(out)


def _journalled(out: Path) -> int:
    return sum(1 for r in iter_journal(out) if r.get("kind") in ("record", "failure"))


@pytest.mark.parametrize("how", ["sigterm-driver", "sigint-group"])
def test_killed_run_resumes_to_identical_bytes(tmp_path: Path, reference: dict[str, str], how: str) -> None:
    out = tmp_path / "out"
    script = tmp_path / "run.py"
    script.write_text(SCRIPT.format(tests=str(TESTS)))
    proc = subprocess.Popen([sys.executable, str(script), str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while _journalled(out) < 10:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the run did not start"
            time.sleep(0.05)
        if how == "sigterm-driver":
            proc.send_signal(signal.SIGTERM)
        else:
            os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal does
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == (143 if how == "sigterm-driver" else 130), stderr
    assert "done" in stdout and "True" in stdout, stdout + stderr
    done = _journalled(out)
    assert 10 <= done < len(FRAMES)
    # The interrupted run left a valid manifest of what it finished, and no temporary files.
    manifest = (out / "training" / "manifest.jsonl").read_text().splitlines()
    assert 0 < len(manifest) < len(FRAMES) - 1
    assert not [p for p in out.rglob("*.tmp*") if JOURNAL_DIR not in p.parts]
    listed = sorted(json.loads(row)["index"] + ".png" for row in manifest)
    assert sorted(p.name for p in (out / "training/label").iterdir()) == listed
    completed = sum(1 for r in iter_journal(out) if r.get("kind") == "record")
    assert completed == len(manifest)

    res = _complete(out, FRAMES)
    assert res.skipped == completed
    assert res.skipped > 0 and not res.interrupted
    assert tree_hashes(out) == reference
