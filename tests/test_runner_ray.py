"""The Ray executor against a local Ray instance: same bytes as local workers, failures and
crashes reported to the driver, resume across executors, and `chocaff render --executor ray`."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

ray = pytest.importorskip("ray", reason="needs the [ray] extra")

from chocaff.core.errors import ChocaffError
from chocaff.dataset.manifest import write_manifest
from chocaff.runner.driver import run_frames
from runner_jobs import NoiseJob, names, tree_hashes

pytestmark = pytest.mark.ray

FRAMES = names(1, 24)
FAIL = ("000005",)


def _render(out: Path, executor: str, **kw):
    job_kw = {k: kw.pop(k) for k in ("crash", "fail_setup") if k in kw}
    res = run_frames(NoiseJob(str(out), fail=FAIL, **job_kw), FRAMES, out, workers=2, executor=executor,
                     progress=False, **kw)
    write_manifest(out / "training" / "manifest.jsonl", list(res.records))
    return res


def test_ray_executor_matches_local_workers(tmp_path: Path) -> None:
    local = _render(tmp_path / "local", "local")
    assert not ray.is_initialized()
    # The runner starts (and stops) its own local instance when none is running.
    res = _render(tmp_path / "ray", "ray")
    assert not ray.is_initialized()
    assert tree_hashes(tmp_path / "ray") == tree_hashes(tmp_path / "local")
    assert res.records == local.records and res.failures == local.failures
    assert [f.frame for f in res.failures] == list(FAIL)


def test_ray_on_a_running_instance_crash_setup_failure_and_resume(tmp_path: Path) -> None:
    tests = str(Path(__file__).resolve().parent)
    ray.init(num_cpus=2, include_dashboard=False, runtime_env={"env_vars": {"PYTHONPATH": tests}})
    try:
        reference = _render(tmp_path / "ref", "local")
        crashed = _render(tmp_path / "out", "ray", crash=("000011",))
        assert ray.is_initialized()  # a running instance is the caller's: left as it was
        assert [f.frame for f in crashed.failures] == ["000005", "000011"]
        assert "Ray worker died" in crashed.failures[1].reason
        assert len(crashed.records) == len(FRAMES) - 2

        resumed = _render(tmp_path / "out", "ray")  # the crash is gone: only the two failed frames are redone
        assert resumed.skipped == len(FRAMES) - 2
        assert resumed.records == reference.records
        assert tree_hashes(tmp_path / "out") == tree_hashes(tmp_path / "ref")

        with pytest.raises(ChocaffError, match="no GL context for this test"):
            _render(tmp_path / "bad", "ray", fail_setup=True)
    finally:
        ray.shutdown()


def test_render_with_executor_ray_from_the_command_line(tmp_path, monkeypatch):
    """`chocaff render --executor ray` (a local Ray instance the runner starts and stops) writes the same bytes
    as local workers."""
    from typer.testing import CliRunner

    from chocaff.cli import app

    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    camera = tmp_path / "camera.json"
    camera.write_text(json.dumps({"fx": 151.35221875, "fy": 151.12725825, "cx": 80.0, "cy": 60.0,
                                  "width": 160, "height": 120}))
    trees = {}
    out = tmp_path / "out"  # one path for both: the card records it
    for executor in ("local", "ray"):
        res = CliRunner().invoke(app, ["render", "--out", str(out), "--limit", "4", "--frames-per-pair", "1",
                                       "--workers", "2", "--camera", str(camera), "--seed", "2", "--no-progress",
                                       "--executor", executor])
        assert res.exit_code == 0, res.output
        trees[executor] = tree_hashes(out)
        os.rename(out, tmp_path / executor)
    assert not ray.is_initialized()
    assert len([k for k in trees["ray"] if k.endswith(".png")]) >= 4 * 6
    assert trees["ray"] == trees["local"]
