"""`chocaff render`'s command line: options of the other mode (new frames vs --choc) are refused before anything is
written, and the CLI and the Python API share one set of defaults (chocaff.render.defaults)."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from chocaff.cli import app


@pytest.mark.parametrize("args, flag", [
    (["--choc", "ROOT", "--labels", "L", "--out", "O", "--seed", "3"], "--seed"),
    (["--choc", "ROOT", "--labels", "L", "--out", "O", "--no-randomise", "--limit", "2"], "--limit, --randomise"),
    (["--out", "O", "--qc-threshold", "0.5"], "--qc-threshold"),
    (["--out", "O", "--convention", "none", "--indices", "1-3"], "--convention, --indices"),
])
def test_options_of_the_other_mode_are_refused(tmp_path, args, flag):
    args = [a.replace("ROOT", str(tmp_path / "root")).replace("O", str(tmp_path / "out")) if a in ("ROOT", "O") else a
            for a in args]
    res = CliRunner().invoke(app, ["render", *args])
    assert res.exit_code != 0
    assert f"{flag} only appl" in str(res.exception or res.output)
    assert not (tmp_path / "out").exists(), "nothing is written when the command line is refused"


def test_cli_and_api_share_the_render_defaults():
    from chocaff.render import defaults
    from chocaff.render.config import RenderConfig, RunOptions

    cfg, opts = RenderConfig(), RunOptions()
    assert (opts.workers, cfg.seed, cfg.frames_per_pair, cfg.table_top_fraction, cfg.max_clip) == (
        defaults.WORKERS, defaults.SEED, defaults.FRAMES_PER_PAIR, defaults.TABLE_TOP_FRACTION, defaults.MAX_CLIP)
    assert opts.workers is None, "the API, like the CLI, uses every core by default"
