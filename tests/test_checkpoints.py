"""ACANet checkpoints are data, never code: a crafted checkpoint is refused and its payload never runs;
real ones round-trip (torch.load with weights_only, validated fields)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path
import numpy as np
import pytest
from chocaff.core.errors import ChocaffError
from cli_main import cli, one_line

TESTS = Path(__file__).resolve().parent


# --------------------------------------------------------------------------- checkpoints run no code


@pytest.mark.train
def test_crafted_checkpoint_is_refused_and_its_payload_never_runs(tmp_path: Path) -> None:
    torch = pytest.importorskip("torch")
    from chocaff.acanet.trainer import read_checkpoint, write_checkpoint

    marker = tmp_path / "PWNED"

    class Payload:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    evil = tmp_path / "best.pt"
    torch.save({"model": {}, "config": {"model": "acanet"}, "x": Payload()}, evil)
    with pytest.raises(ChocaffError, match="refused") as info:
        read_checkpoint(evil)
    assert str(evil) in one_line(info.value)
    assert not marker.exists()
    # the run-folder commands go through the same reader
    (tmp_path / "run").mkdir()
    shutil.copy(evil, tmp_path / "run" / "best.pt")
    photo = tmp_path / "p.png"
    from chocaff.core.images import write_png

    write_png(photo, np.zeros((32, 32, 3), np.uint8))
    res = cli(["predict", str(tmp_path / "run"), str(photo), "-o", str(tmp_path / "pred")])
    assert res.exit_code == 1 and not marker.exists()

    # what the trainer really writes loads with weights_only=True
    net = torch.nn.Linear(3, 2)
    opt = torch.optim.SGD(net.parameters(), lr=0.1, momentum=0.9)
    net(torch.ones(1, 3)).sum().backward()
    opt.step()
    real = {"version": 1, "config": {"model": "acanet", "lr": 0.01, "out": "runs/x"}, "model": net.state_dict(),
            "optimizer": opt.state_dict(), "classes": ["background", "graspable"], "val_miou": None,
            "state": {"epoch": 1, "step": 3, "best_miou": float("-inf"), "log": [{"epoch": 1, "val_iou": {"arm": None}}]}}
    write_checkpoint(tmp_path / "last.pt", real)
    back = read_checkpoint(tmp_path / "last.pt")
    assert back["state"]["log"] == real["state"]["log"] and torch.equal(back["model"]["weight"], net.weight)
