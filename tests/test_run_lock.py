"""A refused run touches nothing; a killed, disk-full or refused-into run is called unfinished, with the
command that finishes it.

The lock on an output folder is taken before the first write (chocaff.core.folder_lock): a second `render`
into a folder being rendered, even with other objects, is refused in one line and leaves every file of the
folder as it was; the first run then finishes and its dataset passes `check`. A run killed before its card
exists is "incomplete" (not "not a chocaff dataset"), and the message names the command to run again."""

from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from chocaff.core.errors import ChocaffError
from cli_main import run_main, tree_state

TESTS = Path(__file__).resolve().parent
REPO = TESTS.parent
CAMERA = {"fx": 151.352, "fy": 151.127, "cx": 80.0, "cy": 60.0, "width": 160, "height": 120}


def _env() -> dict:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO), str(TESTS), os.environ.get("PYTHONPATH", "")])}


def _wait_for_frames(proc: subprocess.Popen, out: Path, n: int, timeout: float = 90) -> None:
    journal = out / ".chocaff-journal" / "journal.jsonl"
    deadline = time.monotonic() + timeout
    while not (journal.is_file() and journal.read_text().count('"kind": "record"') >= n):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the first run did not start"
        time.sleep(0.05)


def _temp_files(root: Path) -> list[str]:
    from chocaff.runner.journal import _TMP_NAME

    return sorted(p.relative_to(root).as_posix() for p in root.rglob(".*") if _TMP_NAME.match(p.name))


def test_a_render_refused_while_another_runs_leaves_the_folder_as_it_was(tmp_path, capsys):
    from chocaff.core.assets import cad_labels_dir
    from chocaff.dataset.check import check_dataset

    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps(CAMERA))
    out = tmp_path / "out"
    other = tmp_path / "other-objects"  # the refused run's own objects: 0.2 wrote their tables over the first run's
    other.mkdir()
    shutil.copy(sorted(Path(cad_labels_dir()).glob("0000_*.usdc"))[0], other)
    first = subprocess.Popen([sys.executable, "-m", "chocaff", "render", "--out", str(out), "--camera", str(cam),
                              "--limit", "24", "-j", "1", "--no-progress"], env=_env(), stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True)
    try:
        _wait_for_frames(first, out, 2)
        extra = tree_state(out / "mixed-reality" / "extra")
        before = tree_state(out)
        code, err = run_main(["render", "--out", out, "--objects", other, "--camera", cam, "--limit", "2", "-j", "1",
                              "--no-progress"], capsys)
        assert first.poll() is None, "the first run ended before the second was refused: make it longer"
        after = tree_state(out)
        from chocaff.dataset.reader import open_dataset

        with pytest.raises(ChocaffError, match="incomplete: the run that writes this dataset is still running") as info:
            open_dataset(out)  # refused into, still running: unfinished, and the command that finishes it is named
        assert f"run the same command again to finish it: cd {os.getcwd()} && chocaff render --out {out}" in str(info.value)
    finally:
        log = first.communicate(timeout=300)[0]
    assert code == 1 and "another chocaff run is writing to this output folder" in err and str(out) in err
    assert tree_state(out / "mixed-reality" / "extra") == extra  # the running run's tables, byte for byte
    changed = sorted(k for k in before if k in after and after[k] != before[k])
    assert changed in ([], [".chocaff-journal/journal.jsonl"]), changed  # only the first run's own progress
    new = sorted(set(after) - set(before))
    assert all(not k.startswith("mixed-reality/extra/") for k in new) and not _temp_files(out)
    assert first.returncode == 0, log
    report = check_dataset(out)
    assert report.ok, [str(e) for e in report.errors][:5]


KILL_SCRIPT = """
import sys
sys.path.insert(0, {tests!r})
from runner_jobs import NoiseJob, names
from chocaff.dataset.manifest import write_dataset_card, write_split_manifests
from chocaff.runner.driver import run_frames

if __name__ == "__main__":
    out = sys.argv[1]
    from chocaff.core import invocation

    invocation.record(["render", "--out", out, "--limit", "30"])  # as chocaff.cli.main records it
    res = run_frames(NoiseJob(out, sleep=float(sys.argv[2])), names(1, 30), out, workers=1, progress=False)
    write_split_manifests(out, res.records, splits=["training"])
    write_dataset_card(out, protocol=None, records=res.records, config={{}}, seed=7, splits=["training"])
"""


def test_a_killed_first_run_is_incomplete_with_the_command_that_finishes_it(tmp_path):
    from chocaff.dataset.reader import open_dataset

    out = tmp_path / "out"
    script = tmp_path / "run.py"
    script.write_text(KILL_SCRIPT.format(tests=str(TESTS)))
    proc = subprocess.Popen([sys.executable, str(script), str(out), "0.05"], env=_env(), start_new_session=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        _wait_for_frames(proc, out, 3)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert not (out / "dataset.json").exists()  # killed before its first card
    from chocaff.dataset.check import check_dataset

    problems = [e.problem for e in check_dataset(out).errors]
    assert len(problems) == 1, problems
    assert "incomplete" in problems[0] and "still running or was killed" in problems[0]
    assert "not a chocaff dataset" not in problems[0]
    assert f"run the same command again to finish it: cd {os.getcwd()} && chocaff render --out {out} --limit 30" in problems[0]
    with pytest.raises(ChocaffError, match="incomplete"):
        open_dataset(out)
    # and the same command finishes it
    subprocess.run([sys.executable, str(script), str(out), "0"], env=_env(), check=True, timeout=120)
    assert not [e for e in check_dataset(out).errors if "incomplete" in e.problem]  # (noise frames: no real labels)
    open_dataset(out)


class _FullOnWrite:
    """A frame job whose every write meets a full disk inside the file (write(2) names no file)."""

    def __init__(self, out: str) -> None:
        self.out = out

    def setup(self) -> None: ...

    def teardown(self) -> None: ...

    def process(self, index: str):
        from chocaff.core import atomic

        with atomic.atomic_open(Path(self.out) / "training" / "rgb" / f"{index}.png") as fh:
            fh.write(b"half a frame")
            raise OSError(errno.ENOSPC, "No space left on device")


def test_a_disk_full_stop_names_the_file_and_check_calls_it_unfinished(tmp_path):
    from chocaff.dataset.check import check_dataset
    from chocaff.runner.driver import run_frames

    out = tmp_path / "out"
    with pytest.raises(ChocaffError, match="disk full") as info:
        run_frames(_FullOnWrite(str(out)), ["000001", "000002"], out, workers=1, progress=False)
    assert f"while writing {out / 'training' / 'rgb' / '000001.png'})" in str(info.value)
    assert not list((out / "training" / "rgb").iterdir())  # nothing half-written
    problems = [e.problem for e in check_dataset(out).errors]
    assert len(problems) == 1 and "incomplete" in problems[0] and "the disk was full" in problems[0], problems


def test_relinking_a_file_onto_its_own_hard_link_leaves_no_temporary_link(tmp_path):
    """rename(2) of one hard link onto another of the same file does nothing: 0.2 left the temporary link."""
    from chocaff.core.atomic import link_or_write

    src = tmp_path / "src.glb"
    src.write_bytes(b"mesh")
    dst = tmp_path / "out" / "0001.glb"
    link_or_write(src, b"mesh", dst)
    link_or_write(src, b"mesh", dst)  # a second run: dst is already src's inode
    assert sorted(p.name for p in dst.parent.iterdir()) == ["0001.glb"]
    assert os.path.samefile(src, dst)


_HOLD = """
import fcntl, os, sys, time
os.makedirs(os.path.join(sys.argv[1], ".chocaff-journal"), exist_ok=True)
fh = open(os.path.join(sys.argv[1], ".chocaff-journal", "lock"), "a+")
fcntl.flock(fh.fileno(), fcntl.LOCK_EX)  # what a running render holds
print("held", flush=True)
time.sleep(60)
"""


@pytest.mark.parametrize("command", ["upgrade", "split"])
def test_commands_writing_a_dataset_in_place_are_refused_while_it_is_locked(tmp_path, capsys, command):
    from _dataset_factory import build_dataset

    root = tmp_path / "ds"
    build_dataset(root)
    holder = subprocess.Popen([sys.executable, "-c", _HOLD, str(root)], env=_env(), stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        before = tree_state(root)
        args = ["upgrade", root] if command == "upgrade" else ["split", root, "--protocol", "default"]
        code, err = run_main(args, capsys)
        assert code == 1 and "another chocaff run is writing to this output folder" in err
        assert tree_state(root) == before
    finally:
        holder.kill()
        holder.wait()
