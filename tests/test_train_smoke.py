"""A few real training steps on a tiny synthetic dataset, then evaluate and predict through the CLI.

The dataset is written with the project's own writers (chocaff.core.images,
chocaff.dataset.manifest): 64x64 frames of a textured background, a container disc whose
upper part is "contain" and lower part "graspable", and an arm bar reaching in
from the image border and occluding part of the disc.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("torchvision")

from typer.testing import CliRunner

from chocaff.cli import app
from chocaff.core.classes import CLASS_NAMES
from chocaff.core.images import read_image, write_label_png, write_png
from chocaff.dataset.manifest import FrameRecord, write_dataset_card, write_split_manifests

SIDE = 64
SPLITS = {"training": 12, "validation": 2, "test_background": 2, "test_instances": 2}


def synthetic_frame(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    yy, xx = np.mgrid[0:SIDE, 0:SIDE]
    rgb = (rng.integers(90, 150, 3)[None, None, :] + rng.integers(-12, 12, (SIDE, SIDE, 3))).astype(np.int32)
    label = np.zeros((SIDE, SIDE), np.uint8)
    cx, cy, r = rng.integers(24, 40), rng.integers(24, 40), rng.integers(10, 15)
    disc = (xx - cx) ** 2 + (yy - cy) ** 2 <= r * r
    contain = disc & (yy < cy - r // 3)
    label[disc] = 1
    label[contain] = 2
    rgb[disc & ~contain] = (220, 120, 30)
    rgb[contain] = (30, 40, 160)
    # the arm: a horizontal bar from the left or right border to the disc centre
    top = cy + rng.integers(-3, 4)
    bar = (yy >= top) & (yy < top + 7) & ((xx <= cx) if rng.random() < 0.5 else (xx >= cx))
    label[bar] = 3
    rgb[bar] = (230, 190, 160)
    return np.clip(rgb, 0, 255).astype(np.uint8), label


def build_dataset(root: Path, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    records, index = [], 0
    for split, n in SPLITS.items():
        for _ in range(n):
            index += 1
            name = f"{index:06d}"
            rgb, label = synthetic_frame(rng)
            files = {"rgb": f"{split}/rgb/{name}.png", "label": f"{split}/label/{name}.png"}
            write_png(root / files["rgb"], rgb)
            write_label_png(root / files["label"], label)
            ys, xs = np.nonzero((label == 1) | (label == 2))
            bbox = [int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1), int(ys.max() - ys.min() + 1)]
            records.append(FrameRecord(
                index=name, split=split, files=files, sha256={}, object_id=index % 3, category="nonstem",
                grasp_id=None, hand_side="right", grasp_type="natural", background="000000.png", pose={},
                class_pixels={c: int((label == k).sum()) for k, c in enumerate(CLASS_NAMES)}, bbox_xywh=bbox,
                occlusion_ratio=0.0))
    write_split_manifests(root, records, splits=list(SPLITS))
    write_dataset_card(root, protocol=None, records=records, config={"synthetic": True}, seed=seed, splits=list(SPLITS))
    return root


def _invoke(args: list[str]) -> str:
    result = CliRunner().invoke(app, args, catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return result.output


TRAIN_ARGS = ["--size", "64", "--crop", "64", "--batch-size", "2", "--lr", "0.01", "--workers", "0",
              "--threads", "2", "--seed", "3", "--device", "cpu", "--no-progress"]


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    base = tmp_path_factory.mktemp("acanet")
    data = build_dataset(base / "data")
    run = base / "run"
    _invoke(["train", str(data), "--out", str(run), "--max-steps", "24", *TRAIN_ARGS])
    return data, run


def test_training_loss_falls_and_checkpoints_hold_the_config(trained: tuple[Path, Path]) -> None:
    data, run = trained
    log = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    steps = [v for row in log for v in row["train_loss_per_step"]]
    assert len(steps) == 24 and log[-1]["steps"] == 24
    assert np.mean(steps[-6:]) < 0.8 * np.mean(steps[:6])
    assert set(log[-1]["val_iou"]) == set(CLASS_NAMES) and "lr" in log[-1]
    for name in ("best.pt", "last.pt"):
        ck = torch.load(run / name, map_location="cpu", weights_only=False)
        assert ck["config"]["model"] == "acanet" and ck["config"]["size"] == 64 and ck["config"]["seed"] == 3
        assert ck["config"]["lr"] == 0.01 and ck["config"]["data"] == str(data)
    assert json.loads((run / "config.json").read_text())["parameters"] == 20834310


def test_resume_continues_and_runs_repeat(trained: tuple[Path, Path], tmp_path: Path) -> None:
    data, run = trained
    first = [v for row in (json.loads(s) for s in (run / "log.jsonl").read_text().splitlines())
             for v in row["train_loss_per_step"]]
    # the same seed from scratch gives the same losses (CPU), here with a loader worker process ...
    again = tmp_path / "again"
    _invoke(["train", str(data), "--out", str(again), "--max-steps", "6", *TRAIN_ARGS, "--workers", "1"])
    log = [json.loads(s) for s in (again / "log.jsonl").read_text().splitlines()]
    assert log[0]["train_loss_per_step"] == first[:6]
    assert "optimizer" not in torch.load(again / "best.pt", map_location="cpu", weights_only=False)
    # ... and resuming continues where last.pt left off, as the uninterrupted run did.
    _invoke(["train", str(data), "--out", str(again), "--max-steps", "12", "--resume", *TRAIN_ARGS])
    log = [json.loads(s) for s in (again / "log.jsonl").read_text().splitlines()]
    assert [row["epoch"] for row in log] == [1, 2] and log[-1]["steps"] == 12
    assert log[1]["train_loss_per_step"] == first[6:12]
    # a finished run folder is not overwritten by accident
    result = CliRunner().invoke(app, ["train", str(data), "--out", str(again), *TRAIN_ARGS])
    assert result.exit_code != 0 and "--resume" in str(result.exception)


def test_evaluate_writes_thesis_table_and_contact_sheets(trained: tuple[Path, Path], tmp_path: Path) -> None:
    data, run = trained
    out = tmp_path / "eval"
    _invoke(["evaluate", str(run), "--data", str(data), "--split", "test_background", "--split", "test_instances",
             "-o", str(out), "--device", "cpu", "--no-progress"])
    doc = json.loads((out / "metrics.json").read_text())
    for split in ("test_background", "test_instances"):
        res = doc["splits"][split]
        assert res["frames"] == 2 and res["pixels"] == 2 * SIDE * SIDE
        tp_fn = sum(res["classes"][c]["tp"] + res["classes"][c]["fn"] for c in CLASS_NAMES)
        assert tp_fn == res["pixels"]
        sheet = read_image(out / f"contact_sheet_{split}.png", mode="rgb")
        assert sheet.shape[0] > 100 and sheet.shape[1] > 300
    table = (out / "metrics.md").read_text()
    assert "| test set | graspable P/R/J | contain P/R/J | arm P/R/J |" in table
    assert "| test_background (thesis ACANet, CHOC) | 97.09 / 96.60 / 93.88" in table


def test_predict_writes_label_pngs_at_input_size(trained: tuple[Path, Path], tmp_path: Path) -> None:
    data, run = trained
    rgb = read_image(next((data / "test_instances" / "rgb").glob("*.png")), mode="rgb")
    photo = tmp_path / "photo.png"
    write_png(photo, np.ascontiguousarray(np.concatenate([rgb, rgb[:, :32]], axis=1)))  # 96x64, not square
    out = tmp_path / "pred"
    _invoke(["predict", str(run), str(photo), "-o", str(out), "--device", "cpu"])
    labels = read_image(out / "label" / "photo.png", mode="label")
    assert labels.shape == (64, 96) and labels.max() <= 3
    assert read_image(out / "overlay" / "photo.png", mode="rgb").shape == (64, 96, 3)


def test_commands_report_bad_runs_in_one_line(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["evaluate", str(tmp_path), "--data", str(tmp_path), "--split", "x"])
    assert result.exit_code != 0
    assert "no best.pt" in str(result.exception)


def test_threads_follow_the_flag_then_omp_num_threads_then_the_cores() -> None:
    """Two trainings on one machine, each started with OMP_NUM_THREADS=1, must not each take every core
    (torch's pools oversubscribed that way ran 10x slower here)."""
    import os

    from chocaff.acanet.trainer import thread_count

    cores = max(1, min(os.cpu_count() or 1, 8))
    assert thread_count(3, {"OMP_NUM_THREADS": "1"}) == 3
    assert thread_count(0, {"OMP_NUM_THREADS": "1"}) == 1
    assert thread_count(0, {"OMP_NUM_THREADS": "5"}) == 5
    assert thread_count(0, {}) == cores
    assert thread_count(0, {"OMP_NUM_THREADS": "lots"}) == cores
    assert thread_count(0, {"OMP_NUM_THREADS": "0"}) == cores


# ---- the EfficientNet-Lite0 encoder (ImageNet weights from its wheel) through the same commands --------------


def test_efficientnet_lite0_trains_records_its_weights_and_predicts(trained: tuple[Path, Path], tmp_path: Path) -> None:
    import hashlib

    from chocaff.acanet.encoders import lite0_weights_file, read_lite0_imagenet

    data, _ = trained
    run = tmp_path / "lite0"
    _invoke(["train", str(data), "--out", str(run), "--max-steps", "4", "--encoder", "efficientnet-lite0",
             "--freeze-encoder", "2", *TRAIN_ARGS])
    sha = hashlib.sha256(lite0_weights_file().read_bytes()).hexdigest()
    for cfg in (json.loads((run / "config.json").read_text()),
                torch.load(run / "best.pt", map_location="cpu", weights_only=True)["config"]):
        assert (cfg["encoder"], cfg["pretrained"], cfg["freeze_encoder"], cfg["encoder_sha256"]) == \
            ("efficientnet-lite0", True, 2, sha)
    # the frozen stem is still ImageNet's after training; a trained stage is not
    weights = torch.load(run / "last.pt", map_location="cpu", weights_only=True)["model"]
    imagenet = read_lite0_imagenet()
    assert torch.equal(weights["encoder.l0.0.weight"], imagenet["conv_stem.weight"])
    assert not torch.equal(weights["encoder.l4.1.0.conv_pwl.weight"], imagenet["blocks.6.0.conv_pwl.weight"])
    # resume keeps the encoder and the frozen stages; predict and evaluate read the model from the checkpoint
    _invoke(["train", str(data), "--out", str(run), "--max-steps", "6", "--resume", *TRAIN_ARGS])
    assert torch.equal(torch.load(run / "last.pt", map_location="cpu", weights_only=True)["model"]
                       ["encoder.l0.0.weight"], imagenet["conv_stem.weight"])
    photo = next((data / "test_instances" / "rgb").glob("*.png"))
    _invoke(["predict", str(run), str(photo), "-o", str(tmp_path / "pred"), "--device", "cpu"])
    assert read_image(tmp_path / "pred" / "label" / photo.name, mode="label").shape == (SIDE, SIDE)
    _invoke(["evaluate", str(run), "--data", str(data), "--split", "test_instances", "-o", str(tmp_path / "ev"),
             "--device", "cpu", "--no-progress"])
    doc = json.loads((tmp_path / "ev" / "metrics.json").read_text())
    assert doc["encoder"] == "efficientnet-lite0" and doc["encoder_sha256"] == sha


def test_encoder_options_and_checkpoints_are_checked(trained: tuple[Path, Path], tmp_path: Path, monkeypatch) -> None:
    from chocaff.acanet.predict import read_model
    from chocaff.acanet.trainer import write_checkpoint
    from chocaff.core.errors import ChocaffError

    data, run = trained

    def fails(args: list[str]) -> str:
        result = CliRunner().invoke(app, args)
        assert result.exit_code != 0 and isinstance(result.exception, ChocaffError), result.output
        return str(result.exception)

    assert "unknown encoder 'vgg'" in fails(["train", str(data), "--out", str(tmp_path / "a"), "--encoder", "vgg"])
    assert "needs --pretrained" in fails(["train", str(data), "--out", str(tmp_path / "b"), "--freeze-encoder", "2"])
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "empty-cache"))  # no ResNet-18 ImageNet weights there
    assert "would freeze random weights" in fails(["train", str(data), "--out", str(tmp_path / "c"), "--pretrained",
                                                   "--freeze-encoder", "2", *TRAIN_ARGS])
    # crafted checkpoints: weights of one encoder under another's name, unknown names, wrong field types
    ck = torch.load(run / "best.pt", map_location="cpu", weights_only=True)
    for change, words in (({"encoder": "efficientnet-lite0"}, "do not fit the model"),
                          ({"encoder": "../../x"}, "unknown encoder"),
                          ({"size": "160; rm -rf"}, "config field 'size': expected an integer")):
        bad = tmp_path / "bad" / "best.pt"
        write_checkpoint(bad, {**ck, "config": {**ck["config"], **change}})
        with pytest.raises(ChocaffError, match=words) as info:
            read_model(bad.parent, "best", "cpu")
        assert str(bad) in str(info.value) and "\n" not in str(info.value)
