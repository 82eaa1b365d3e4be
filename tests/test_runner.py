"""The frame runner: seeds, sharding over worker processes, failures, resume and its journal."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from chocaff.core.errors import ChocaffError
from chocaff.dataset.manifest import write_manifest
from chocaff.runner.driver import FAILURES_FILE, run_frames
from chocaff.runner.journal import JOURNAL_DIR, iter_journal
from chocaff.runner.records import Failure, FrameOutcome, RunResult
from chocaff.runner.seeds import frame_rng
from chocaff.runner.shards import parse_indices
from runner_jobs import NoiseJob, names, tree_hashes


def test_parse_indices() -> None:
    assert parse_indices("1-5,7001") == [1, 2, 3, 4, 5, 7001]
    assert parse_indices(" 3 , 1-2, 2 ") == [1, 2, 3]
    assert len(parse_indices("1-5000,7001")) == 5001
    for bad in ("", "1-", "a", "5-1", "1,,2", "-3"):
        with pytest.raises(ChocaffError):
            parse_indices(bad)


def test_frame_rng_depends_only_on_seed_and_index() -> None:
    a = frame_rng(5, "000251").integers(0, 1 << 30, 8)
    b = frame_rng(5, 251).integers(0, 1 << 30, 8)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, frame_rng(5, 252).integers(0, 1 << 30, 8))
    assert not np.array_equal(a, frame_rng(6, 251).integers(0, 1 << 30, 8))
    # Same as the documented recipe, so other tools can reproduce a frame's draws.
    ref = np.random.default_rng(np.random.SeedSequence([5, 251])).integers(0, 1 << 30, 8)
    assert np.array_equal(a, ref)
    with pytest.raises(ValueError):
        frame_rng(-1, 3)


def _run(out: Path, frames: list[str], **kw) -> RunResult:
    job_kw = {k: kw.pop(k) for k in ("fail", "crash", "sleep", "setup_dir", "variant", "fail_setup") if k in kw}
    return run_frames(NoiseJob(str(out), **job_kw), frames, out, progress=False, **kw)


def test_one_and_two_workers_give_identical_bytes(tmp_path: Path) -> None:
    frames = names(1, 30)
    results = {}
    for w in (1, 2):
        out = tmp_path / f"w{w}"
        res = _run(out, frames, workers=w, fail=("000007", "000019"), setup_dir=str(tmp_path / f"setups{w}"))
        write_manifest(out / "training" / "manifest.jsonl", list(res.records))
        results[w] = res
        # setup() ran once per worker process, never once per frame
        assert len(list((tmp_path / f"setups{w}").iterdir())) == w
    assert tree_hashes(tmp_path / "w1") == tree_hashes(tmp_path / "w2")
    for res in results.values():
        assert [r.index for r in res.records] == [f for f in frames if f not in ("000007", "000019")]
        assert [f.frame for f in res.failures] == ["000007", "000019"]
        assert res.skipped == 0 and not res.interrupted and res.exit_code == 1
    lines = (tmp_path / "w2" / FAILURES_FILE).read_text().splitlines()
    assert [json.loads(x) for x in lines] == [
        {"file": "annotations/000007.json", "frame": "000007", "reason": "malformed annotation (test)"},
        {"file": "annotations/000019.json", "frame": "000019", "reason": "malformed annotation (test)"},
    ]


def test_resume_skips_verified_frames_and_redoes_damaged_ones(tmp_path: Path) -> None:
    out, frames = tmp_path / "out", names(1, 12)
    first = _run(out, frames, workers=2)
    assert first.exit_code == 0 and len(first.records) == 12
    before = tree_hashes(out)

    again = _run(out, frames, workers=2, setup_dir=str(tmp_path / "s"))
    assert again.skipped == 12 and again.records == first.records
    assert not (tmp_path / "s").exists()  # nothing to do: no worker was even set up

    # A corrupted file, a truncated one, a missing one and a stray temp file from a killed run.
    label3 = out / "training/label/000003.png"
    label3.write_bytes(b"\x89PNG garbage")
    rgb5 = out / "training/rgb/000005.png"
    rgb5.write_bytes(rgb5.read_bytes()[:100])
    (out / "training/rgb/000009.png").unlink()
    stray = out / "training/rgb/.000011.abcd_123.tmp.png"
    stray.write_bytes(b"half")
    third = _run(out, frames, workers=2)
    assert third.skipped == 9
    assert not stray.exists()
    assert tree_hashes(out) == before
    assert [r.index for r in third.records] == frames


def test_resume_can_be_disabled_and_a_changed_job_redoes_everything(tmp_path: Path) -> None:
    out, frames = tmp_path / "out", names(1, 6)
    _run(out, frames, workers=1)
    assert _run(out, frames, workers=1, resume=False).skipped == 0
    assert _run(out, frames, workers=1).skipped == 6
    assert _run(out, frames, workers=1, variant="b").skipped == 0  # another fingerprint
    assert _run(out, frames, workers=1, variant="b").skipped == 6


def test_failed_frames_are_retried_on_resume_and_a_subset_run_reuses_the_journal(tmp_path: Path) -> None:
    out = tmp_path / "out"
    res = _run(out, names(1, 8), workers=2, fail=("000004",))
    assert [f.frame for f in res.failures] == ["000004"]
    fixed = _run(out, names(1, 8), workers=2)  # the input was fixed: the frame is redone, the rest skipped
    assert fixed.skipped == 7 and not fixed.failures and len(fixed.records) == 8
    assert (out / FAILURES_FILE).read_text() == ""
    sub = _run(out, names(3, 10), workers=1)
    assert sub.skipped == 6 and [r.index for r in sub.records] == names(3, 10)


def test_strict_stops_at_the_first_failure(tmp_path: Path) -> None:
    res = _run(tmp_path / "out", names(1, 40), workers=1, strict=True, fail=("000003",))
    assert [f.frame for f in res.failures] == ["000003"]
    assert [r.index for r in res.records] == names(1, 2)
    assert res.pending == 37 and not res.interrupted and res.exit_code == 1


def test_a_dying_worker_fails_its_frame_and_the_run_goes_on(tmp_path: Path) -> None:
    res = _run(tmp_path / "out", names(1, 20), workers=2, crash=("000006",))
    assert [f.frame for f in res.failures] == ["000006"]
    assert "worker process died" in res.failures[0].reason
    assert [r.index for r in res.records] == [f for f in names(1, 20) if f != "000006"]


def test_setup_failure_is_a_one_line_error(tmp_path: Path) -> None:
    for workers in (1, 2):
        with pytest.raises(ChocaffError, match="no GL context for this test"):
            _run(tmp_path / f"out{workers}", names(1, 4), workers=workers, fail_setup=True)


def test_journal_is_append_only_jsonl_and_survives_a_torn_line(tmp_path: Path) -> None:
    out, frames = tmp_path / "out", names(1, 5)
    _run(out, frames, workers=1, fail=("000002",))
    rows = list(iter_journal(out))
    assert rows[0]["kind"] == "header"
    assert sorted(r["frame"] for r in rows[1:]) == frames
    assert {r["kind"] for r in rows[1:]} == {"record", "failure"}
    journal = out / JOURNAL_DIR / "journal.jsonl"
    with open(journal, "a") as fh:
        fh.write('{"kind": "record", "frame": "0000')  # the driver was killed mid-line
    res = _run(out, frames, workers=1)
    assert res.skipped == 4 and len(res.records) == 5
    assert all(json.loads(line) for line in journal.read_text().splitlines())


def test_a_job_returning_the_wrong_frame_is_a_failure_not_a_crash(tmp_path: Path) -> None:
    class Wrong(NoiseJob):
        def process(self, index: str) -> FrameOutcome:
            return FrameOutcome("999999", None, None)

    res = run_frames(Wrong(str(tmp_path)), ["000001"], tmp_path, workers=1, progress=False)
    assert res.failures == (Failure("000001", "", "internal error: job returned '999999' for frame 000001"),)


def test_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(ChocaffError, match="executor"):
        _run(tmp_path, names(1, 2), executor="dask")
    with pytest.raises(ChocaffError, match="workers"):
        _run(tmp_path, names(1, 2), workers=0)


def test_benchmark_script_runs_both_paths(tmp_path: Path) -> None:
    """benchmarks/bench_render.py end to end on a few frames (a smoke test: no timing is checked)."""
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[1]
    out_json = tmp_path / "bench.json"
    proc = subprocess.run(
        [sys.executable, str(root / "benchmarks" / "bench_render.py"), "--work", str(tmp_path / "work"),
         "--frames", "8", "--new-frames", "3", "--workers", "1", "--json", str(out_json)],
        capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rows = json.loads(out_json.read_text())["rows"]
    assert {r["path"] for r in rows} == {"label", "label floor", "new (full RGB)", "new floor"}
    for r in rows:
        assert r["failures"] == 0 and r["frames"] == (8 if r["path"].startswith("label") else 3), r
        assert r["fps"] > 0 and r["peak_rss_mib"] > 0
    assert "| label | 1 | 8 |" in proc.stdout
