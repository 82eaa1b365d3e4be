"""`chocaff check` catches each kind of damage, naming the file; passes clean datasets."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

from _dataset_factory import DEFAULT_FRAMES, build_dataset
from chocaff.dataset.check import check_dataset
from chocaff.cli import app
from chocaff.core.images import write_label_png, write_png


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    root = tmp_path_factory.mktemp("clean") / "ds"
    build_dataset(root)
    return root


@pytest.fixture
def ds(clean, tmp_path):
    root = tmp_path / "ds"
    shutil.copytree(clean, root)
    return root


def errors(root) -> list[str]:
    return [str(i) for i in check_dataset(root).errors]


def test_clean_dataset_passes_and_prints_table(clean):
    rep = check_dataset(clean)
    assert rep.ok, rep.errors
    assert rep.frames == {"training": 2, "validation": 2, "test_background": 1, "test_instances": 1}
    assert rep.class_pixels["training"]["arm"] == 2 * 120
    res = CliRunner().invoke(app, ["check", str(clean), "--no-progress"])
    assert res.exit_code == 0, res.output
    assert "class distribution" in res.output and "test_instances" in res.output and "no errors" in res.output


def test_truncated_png(ds):
    f = ds / "training" / "rgb" / "000001.png"
    f.write_bytes(f.read_bytes()[: len(f.read_bytes()) // 2])
    errs = errors(ds)
    assert any(e.startswith(str(f)) and ("truncated" in e or "cannot decode" in e) for e in errs), errs
    assert any(e.startswith(str(f)) and "sha256 differs" in e for e in errs)
    res = CliRunner().invoke(app, ["check", str(ds), "--no-progress"])
    assert res.exit_code == 1 and "000001.png" in res.output


def test_deleted_file(ds):
    f = ds / "validation" / "label" / "000003.png"
    f.unlink()
    errs = errors(ds)
    assert errs == [f"{f}: label file missing (frame validation/000003)"]


def test_swapped_masks(ds):
    a = ds / "training" / "mask" / "000001.png"    # object 29, nonstem (100)
    b = ds / "validation" / "mask" / "000004.png"  # object 33, stem (150)
    da, db = a.read_bytes(), b.read_bytes()
    a.write_bytes(db)
    b.write_bytes(da)
    errs = errors(ds)
    assert any(e.startswith(str(a)) and "sha256 differs" in e for e in errs)
    assert any(e.startswith(str(a)) and "do not match category nonstem" in e for e in errs)
    assert any(e.startswith(str(b)) and "do not match category stem" in e for e in errs)


def test_swapped_masks_same_category_caught_by_content(ds):
    # a mask from another frame of the same category, and its sha256 updated in the row: the label disagrees
    root = ds
    rows = [json.loads(l) for l in (root / "training" / "manifest.jsonl").read_text().splitlines()]
    mask = np.zeros((48, 64), np.uint8)
    mask[0:10, 0:10] = 100
    data = write_png(root / "training" / "mask" / "000001.png", mask)
    from chocaff.core.images import sha256_bytes

    rows[0]["sha256"]["mask"] = sha256_bytes(data)
    (root / "training" / "manifest.jsonl").write_text("".join(json.dumps(r, sort_keys=True) + "\n" for r in rows))
    errs = errors(root)
    assert any("training/mask/000001.png: mask hand pixels (200) and label arm pixels (3) disagree at 120 pixels" in e for e in errs)
    assert any("training/manifest.jsonl: sha256 differs from the dataset card" in e for e in errs)


def test_object_in_two_splits(tmp_path):
    root = tmp_path / "ds"
    build_dataset(root, DEFAULT_FRAMES + [("000007", "training", 10, "000016.png")])
    errs = errors(root)
    assert any(e.startswith(str(root / "dataset.json")) and "test_instances objects 10" in e and "training" in e for e in errs), errs
    assert any(e.startswith(str(root / "training" / "manifest.jsonl"))
               and "training/000007 (object 10, 000016.png) belongs in test_instances" in e for e in errs)


def test_held_out_background_in_training_and_frame_in_two_splits(tmp_path):
    root = tmp_path / "ds"
    build_dataset(root, DEFAULT_FRAMES + [("000007", "training", 0, "000027.png"), ("000006", "training", 29, "000016.png")])
    errs = errors(root)
    assert any("test_background backgrounds 000027.png" in e for e in errs), errs
    assert any("frame 000006 is in several splits: training, test_instances" in e for e in errs)


def test_value_range_and_size(ds):
    aff = ds / "validation" / "affordance" / "000003.png"
    bad = np.zeros((48, 64), np.uint8)
    bad[0, 0] = 3
    write_label_png(aff, bad)
    depth = ds / "training" / "depth" / "000002.png"
    write_png(depth, np.zeros((10, 10), np.uint16))
    errs = errors(ds)
    assert any(e.startswith(str(aff)) and "affordance values [3] outside [0, 1, 2]" in e for e in errs), errs
    assert any(e.startswith(str(depth)) and "depth is 10x10, rgb is 64x48" in e for e in errs)


def test_flags_no_object_no_graspable_outside(tmp_path):
    root = tmp_path / "ds"
    cam = {"intrinsics": {"fx": 60.0, "fy": 60.0, "cx": 32.0, "cy": 24.0, "width": 64, "height": 48}}
    frames = DEFAULT_FRAMES + [
        ("000007", "training", 0, "000016.png", {"box": (20, 10, 16, 20), "arm": (20, 10, 16, 20)}),
        ("000008", "training", 0, "000016.png", {"fill": 2, "arm": None, "category": "stem"}),
        ("000009", "training", 0, "000016.png", {"location": (1.0, 1.0, 0.0)}),
    ]
    build_dataset(root, frames, config=cam)
    rep = check_dataset(root)
    assert rep.ok, rep.errors
    flags = {i.frame: i.problem for i in rep.flagged}
    assert flags == {
        "training/000007": "no visible object",
        "training/000008": "no graspable pixel",
        "training/000009": "frame 000009: object mostly outside the image (origin projects to (92, 24))",
    }
    res = CliRunner().invoke(app, ["check", str(root), "--no-progress", "--json", str(tmp_path / "r.json")])
    assert res.exit_code == 0 and "3 frames flagged" in res.output
    assert len(json.loads((tmp_path / "r.json").read_text())["flagged"]) == 3


def test_missing_card(tmp_path):
    errs = errors(tmp_path)
    assert errs == [f"{tmp_path / 'dataset.json'}: dataset card not found (not a chocaff dataset?)"]


def test_amodal_must_match_affordance(ds):
    f = ds / "training" / "amodal" / "000002.png"
    write_png(f, np.zeros((48, 64), np.uint8))
    errs = errors(ds)
    assert any(e.startswith(str(f)) and "amodal object and affordance object disagree at 320 pixels" in e for e in errs), errs


def test_real_choc_frame(tmp_path):
    """The CHOC sample frame (640x480, 3-channel uint16 depth) as a one-frame dataset: check and crop it."""
    from pathlib import Path

    from chocaff.dataset.crop import crop_dataset
    from chocaff.dataset.reader import open_dataset
    from chocaff.core.images import read_image, sha256_bytes
    from chocaff.dataset.manifest import FrameRecord, class_pixel_counts, visible_bbox, write_dataset_card, write_split_manifests
    from chocaff.dataset.protocol import read_protocol

    sample = Path(__file__).parent / "data" / "choc-sample" / "mixed-reality"
    ann = json.loads((sample / "annotations" / "b_000001_001000" / "000251.json").read_text())
    root = tmp_path / "ds"
    files, sha = {}, {}
    for kind in ("rgb", "mask", "depth"):
        data = (sample / kind / "b_000001_001000" / "000251.png").read_bytes()
        (root / "training" / kind).mkdir(parents=True)
        (root / "training" / kind / "000251.png").write_bytes(data)
        files[kind], sha[kind] = f"training/{kind}/000251.png", sha256_bytes(data)
    mask = read_image(root / files["mask"], mode="grey")
    aff = np.isin(mask, [50, 100, 150]).astype(np.uint8)  # stand-in affordance: the visible object, all graspable
    label = np.where(mask == 200, 3, aff).astype(np.uint8)
    for kind, arr in (("affordance", aff), ("label", label)):
        files[kind], sha[kind] = f"training/{kind}/000251.png", sha256_bytes(write_label_png(root / f"training/{kind}/000251.png", arr))
    rec = FrameRecord(index="000251", split="training", files=files, sha256=sha, object_id=29, category="nonstem",
                      grasp_id=0, hand_side="right", grasp_type="bottom", background=ann["background_id"],
                      pose={k: ann[k] for k in ("location_xyz", "pose_quaternion_wxyz", "flip_box")},
                      class_pixels=class_pixel_counts(label), bbox_xywh=visible_bbox(label),
                      occlusion_ratio=ann["occlusion_ratio"])
    proto = read_protocol("choc_aff")
    write_split_manifests(root, [rec], splits=proto.splits)
    write_dataset_card(root, protocol=proto, records=[rec], config={}, seed=None)
    rep = check_dataset(root)
    assert rep.ok, rep.errors
    assert rep.flagged == []
    assert set(np.unique(mask)) == {0, 100, 200}
    card = crop_dataset(root, tmp_path / "crops", 480, progress=False)
    crops = open_dataset(tmp_path / "crops")
    r = crops.records("training")[0]
    x, y, w, h = visible_bbox(aff)
    assert r.extra["crop"]["window_xywh"] == [min(max(x + (w - 480) // 2, 0), 160), 0, 480, 480]
    assert crops.read(r, "rgb").shape == (480, 480, 3) and crops.read(r, "depth").dtype == np.uint16
    assert check_dataset(tmp_path / "crops").ok and card["counts"]["total"] == 1


def test_parallel_check_finds_the_same_errors(tmp_path):
    root = tmp_path / "ds"
    frames = [(f"{i:06d}", "training", 0, "000016.png") for i in range(1, 71)]
    build_dataset(root, frames)
    (root / "training" / "label" / "000042.png").unlink()
    serial = [str(e) for e in check_dataset(root).errors]
    parallel = [str(e) for e in check_dataset(root, workers=2).errors]
    assert serial == parallel and len(serial) == 1 and "000042.png: label file missing" in serial[0]
