"""`chocaff split` interrupted at any point: the next run leaves exactly what one uninterrupted re-split leaves."""

from __future__ import annotations

import os

import pytest

from _dataset_factory import TWO_SPLITS
from runner_jobs import tree_hashes



class _Killed(BaseException):
    """Stands for SIGKILL / power loss: not an Exception, so no handler tidies up."""


def test_an_interrupted_resplit_finishes_on_the_next_run(tmp_path, monkeypatch):
    """Kill the re-split at every rename it makes (staging files, the swap of split folders, the card); the
    next `chocaff split` leaves the same bytes as one uninterrupted re-split."""
    from _dataset_factory import build_dataset
    from chocaff.dataset.protocol import read_protocol
    from chocaff.dataset.reader import resplit_dataset

    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1700000000")
    proto_path = tmp_path / "two.toml"
    proto_path.write_text(TWO_SPLITS)
    proto = read_protocol(proto_path)

    reference = tmp_path / "reference"
    build_dataset(reference)
    before = tree_hashes(reference)
    renames = []
    real_replace = os.replace
    monkeypatch.setattr(os, "replace", lambda s, d: (renames.append(d), real_replace(s, d))[1])
    resplit_dataset(reference, proto)
    monkeypatch.setattr(os, "replace", real_replace)
    expected = tree_hashes(reference)
    assert expected != before and len(renames) >= 6

    for kill_at in range(len(renames)):
        root = tmp_path / f"killed{kill_at}"
        build_dataset(root)
        count = [0]

        def dying(src, dst, count=count, kill_at=kill_at):
            if count[0] == kill_at:
                raise _Killed(f"killed before rename {kill_at}")
            count[0] += 1
            return real_replace(src, dst)

        monkeypatch.setattr(os, "replace", dying)
        with pytest.raises(_Killed):
            resplit_dataset(root, proto)
        monkeypatch.setattr(os, "replace", real_replace)
        from typer.testing import CliRunner

        from chocaff.cli import app

        res = CliRunner().invoke(app, ["split", str(root), "--protocol", str(proto_path)])
        assert res.exit_code == 0, (kill_at, res.output)
        assert tree_hashes(root) == expected, f"killed before rename {kill_at} ({renames[kill_at]})"
