"""An unfinished run is never taken for a dataset: killed, interrupted, disk-full or all-failed runs are called
incomplete by `check` and the loaders, and a resumed run finishes them byte-identical; `check` also verifies
the generated CHOC root (mixed-reality/) against its hash list."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
import pytest
from chocaff.core.errors import ChocaffError
from chocaff.dataset.manifest import (
    HASH_LIST,
    RUN_STATE,
    read_dataset_card,
    write_dataset_card,
    write_split_manifests,
)
from chocaff.runner.driver import run_frames
from chocaff.runner.journal import JOURNAL_DIR, iter_journal
from chocaff.runner.records import FrameOutcome
from runner_jobs import NoiseJob, names, tree_hashes
from cli_main import cli, mount_tmpfs, one_line

TESTS = Path(__file__).resolve().parent


# --------------------------------------------------------------------------- unfinished runs are reported


RUN_SCRIPT = """
import sys
sys.path.insert(0, {tests!r})
from runner_jobs import NoiseJob, names
from chocaff.dataset.manifest import write_dataset_card, write_split_manifests
from chocaff.runner.driver import run_frames

if __name__ == "__main__":
    out = sys.argv[1]
    res = run_frames(NoiseJob(out, sleep=float(sys.argv[2])), names(1, 40), out, workers=2, progress=False)
    write_split_manifests(out, res.records, splits=["training"])
    write_dataset_card(out, protocol=None, records=res.records, config={{}}, seed=7, splits=["training"])
    sys.exit(res.exit_code)
"""


def _incomplete_errors(root: Path) -> list[str]:
    from chocaff.dataset.check import check_dataset

    return [e.problem for e in check_dataset(root).errors if "incomplete" in e.problem or "failed" in e.problem]


def test_sigterm_mid_run_leaves_a_dataset_that_check_and_the_loader_call_incomplete(tmp_path: Path) -> None:
    from chocaff.dataset.reader import open_dataset

    out = tmp_path / "out"
    script = tmp_path / "run.py"
    script.write_text(RUN_SCRIPT.format(tests=str(TESTS)))
    proc = subprocess.Popen([sys.executable, str(script), str(out), "0.05"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while sum(1 for r in iter_journal(out) if r.get("kind") == "record") < 8:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the run did not start"
            time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 143, stderr
    card = read_dataset_card(out)
    done = card["completion"]
    assert done["state"] == "interrupted" and done["expected"] == 40 and 8 <= done["written"] < 40
    assert done["pending"] == 40 - done["written"] and not done["complete"]
    problems = _incomplete_errors(out)
    assert len(problems) == 1 and f"40 frames expected, {done['written']} present" in problems[0]
    assert "run the same command again" in problems[0]
    with pytest.raises(ChocaffError, match="incomplete"):
        open_dataset(out)

    # the same command again finishes it; then nothing is reported
    subprocess.run([sys.executable, str(script), str(out), "0"], check=True, timeout=120)
    assert read_dataset_card(out)["completion"]["state"] == "finished"
    assert _incomplete_errors(out) == []
    open_dataset(out)


def test_killed_run_is_incomplete_even_with_an_old_card(tmp_path: Path) -> None:
    """kill -9 after a finished run was resumed with more frames: the old card still looks complete."""
    from chocaff.dataset.manifest import write_run_state

    out = tmp_path / "out"
    res = run_frames(NoiseJob(str(out)), names(1, 6), out, workers=1, progress=False)
    write_split_manifests(out, res.records, splits=["training"])
    write_dataset_card(out, protocol=None, records=res.records, config={}, seed=7, splits=["training"])
    assert _incomplete_errors(out) == []
    write_run_state(out, {"state": "running", "expected": 12})  # what a second run leaves when killed
    problems = _incomplete_errors(out)
    assert len(problems) == 1 and "still running or was killed" in problems[0] and "12 frames expected" in problems[0]


def test_a_run_whose_every_frame_failed_does_not_pass_check(tmp_path: Path) -> None:
    out = tmp_path / "out"
    frames = names(1, 4)
    res = run_frames(NoiseJob(str(out), fail=tuple(frames)), frames, out, workers=1, progress=False)
    write_split_manifests(out, res.records, splits=["training"])
    card = write_dataset_card(out, protocol=None, records=res.records, config={}, seed=7, splits=["training"])
    assert card["completion"]["failed"] == 4 and len(card["completion"]["failures"]) == 4
    assert card["completion"]["failures"][0]["reason"] == "malformed annotation (test)"
    res = cli(["check", str(out), "--no-progress"])
    assert res.exit_code == 1 and "4 of 4 frames failed" in res.output

# --------------------------------------------------------------------------- disk full


class FullDiskJob(NoiseJob):
    """NoiseJob on a disk that is full while `full_flag` exists: frames from `full_from` on cannot be written."""

    def __init__(self, out: str, full_flag: str, full_from: int) -> None:
        super().__init__(out)
        self.full_flag, self.full_from = full_flag, full_from

    def process(self, index: str) -> FrameOutcome:
        if int(index) >= self.full_from and os.path.exists(self.full_flag):
            raise OSError(errno.ENOSPC, "No space left on device", str(Path(self.out) / "training" / "rgb" / f"{index}.png"))
        return super().process(index)


def _reference(tmp_path: Path, frames) -> dict[str, str]:
    ref = tmp_path / "reference"
    run_frames(NoiseJob(str(ref)), frames, ref, workers=1, progress=False)
    return tree_hashes(ref)


def test_disk_full_stops_at_once_with_one_line_and_resume_finishes(tmp_path: Path) -> None:
    frames = names(1, 20)
    out, flag = tmp_path / "out", tmp_path / "disk-is-full"
    flag.touch()
    job = FullDiskJob(str(out), str(flag), full_from=9)
    with pytest.raises(ChocaffError, match="disk full") as info:
        run_frames(job, frames, out, workers=1, progress=False)
    line = one_line(info.value)
    assert "stopped after 8 of 20 frames" in line and "12 frames left" in line and "run the same command again" in line
    assert json.loads((out / RUN_STATE).read_text())["state"] == "disk full"
    assert [r["frame"] for r in iter_journal(out) if r.get("kind") == "record"] == frames[:8]  # stopped at the first
    flag.unlink()  # space freed
    res = run_frames(job, frames, out, workers=1, progress=False)
    assert res.skipped == 8 and not res.failures and not res.pending
    assert tree_hashes(out) == {k: v for k, v in _reference(tmp_path, frames).items()}


def test_disk_full_on_a_real_small_file_system(tmp_path: Path) -> None:
    """A 256 KiB tmpfs fills up mid-run (real ENOSPC in worker processes); after growing it, resume finishes."""
    mnt = tmp_path / "small"
    if not mount_tmpfs(mnt, "256k"):
        pytest.skip("cannot mount a small tmpfs here (needs root); test_disk_full_stops_at_once... simulates it")
    try:
        frames = names(1, 60)  # about 14 KB per frame: ~0.8 MB in all
        out = mnt / "out"
        with pytest.raises(ChocaffError, match="disk full") as info:
            run_frames(NoiseJob(str(out)), frames, out, workers=2, progress=False)
        line = one_line(info.value)
        assert "MB more needed" in line and "run the same command again" in line
        assert not [p for p in out.rglob("*.tmp*") if JOURNAL_DIR not in p.parts]  # nothing half-written
        subprocess.run(["mount", "-o", "remount,size=8m", str(mnt)], check=True)
        res = run_frames(NoiseJob(str(out)), frames, out, workers=2, progress=False)
        assert res.skipped > 0 and not res.failures and not res.pending
        assert tree_hashes(out) == _reference(tmp_path, frames)
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)

# --------------------------------------------------------------------------- check covers mixed-reality/


def test_check_verifies_the_choc_root_and_reports_extra_files(tmp_path: Path) -> None:
    from chocaff.dataset.check import check_dataset
    from chocaff.render.config import RenderConfig, RunOptions
    from chocaff.render.new import run_new_full
    from test_render_new import build_assets

    lib, gdir = build_assets(tmp_path / "assets")
    out = tmp_path / "out"
    cfg = RenderConfig(seed=5, frames_per_pair=1, objects=lib, grasps=gdir, limit=2,
                       backgrounds=TESTS / "data" / "backgrounds", background_names=("000000.png", "000001.png"))
    opts = RunOptions(out=out, workers=1, progress=False, contact_sheet=False)
    run_new_full(cfg, opts)
    listed = (out / HASH_LIST).read_text().splitlines()
    assert any("/annotations/" in ln for ln in listed) and any("extra/grasps/" in ln for ln in listed)
    assert check_dataset(out).ok, check_dataset(out).errors
    mr = out / "mixed-reality"
    ann = sorted(mr.rglob("annotations/*/*.json"))
    depth = sorted(mr.rglob("depth/*/*.png"))
    ann[0].unlink()
    ann[1].write_text(ann[1].read_text().replace("background_id", "background_id "))
    depth[0].write_bytes(depth[0].read_bytes()[:100])
    stray = mr / "rgb" / "stray.png"
    stray.write_bytes(b"x")
    errors = {(e.path, e.problem.split(" (")[0]) for e in check_dataset(out).errors}
    assert (str(ann[0]), "file missing") in errors
    assert (str(ann[1]), "sha256 differs from files.sha256") in errors
    assert (str(depth[0]), "sha256 differs from files.sha256") in errors
    assert (str(stray), "extra file: no manifest row or hash list names it") in errors
    # and a resumed render of the same command puts the root back
    run_new_full(cfg, opts)
    stray.unlink()
    assert check_dataset(out).ok
