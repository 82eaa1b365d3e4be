"""`chocaff render --choc`: the real CHOC sample on both GL platforms, a few hundred synthetic
CHOC-format frames across every split, and every kind of bad input.

The synthetic frames are made the way CHOC made its own: an object and a hand
mesh are placed with the annotation's pose and rendered, the visible result is
written as the CHOC mask (0/50/100/150/200). The job must then reproduce the
object's labels exactly, put arm where the mask says hand, and reach IoU 1.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from chocaff.choc import poses
from chocaff.core.camera import Intrinsics
from chocaff.choc.layout import batch_folder, frame_path, index_name, list_indices
from chocaff.core.classes import MASK_HAND, MASK_VALUE_BY_CATEGORY, Category
from chocaff.core.errors import ChocaffError
from chocaff.core.images import read_image, write_png
from chocaff.mesh.labelled import LabelledMesh
from chocaff.dataset.manifest import read_manifest
from chocaff.mesh.usd_io import write_labelled_usd

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "tests" / "data" / "choc-sample"
SMALL = Intrinsics(fx=151.352, fy=151.127, cx=80.0, cy=60.0, width=160, height=120)


# --------------------------------------------------------------------------- stand-in meshes


def cup(object_id: int, category: Category = Category.NONSTEM, height=0.1185, radius=0.033, wall=0.003, base=0.006):
    """An open cylinder with a cavity: outside, rim and base graspable, inner wall and floor contain."""
    profile = np.array([[0, 0], [radius, 0], [radius, height], [radius - wall, height], [radius - wall, base], [0, base]])
    mesh = trimesh.creation.revolve(profile, sections=48)
    c = mesh.triangles_center
    contain = (np.hypot(c[:, 0], c[:, 1]) < radius - wall / 2) & (c[:, 2] > base / 2)
    return LabelledMesh(mesh, np.where(contain, 2, 1).astype(np.uint8), category, object_id=object_id, name=f"cup{object_id}")


def box(object_id: int, size=(0.07, 0.05, 0.1)):
    """A closed box (origin bottom centre) with graspable faces only."""
    mesh = trimesh.creation.box(size)
    mesh.apply_translation([0, 0, size[2] / 2])
    return LabelledMesh(mesh, np.ones(len(mesh.faces), np.uint8), Category.BOX, object_id=object_id, name=f"box{object_id}")


def write_library(folder: Path, meshes) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for lm in meshes:
        write_labelled_usd(folder / f"{lm.name}.usdc", lm, source_name="test stand-in", source_sha256="0" * 64,
                           method={"kind": "test"})
    return folder


# --------------------------------------------------------------------------- layout and library


def test_layout_paths(tmp_path):
    assert index_name(251) == "000251" and index_name("7") == "000007"
    assert batch_folder(251) == "b_000001_001000" and batch_folder(1000) == "b_000001_001000"
    assert batch_folder(1001) == "b_001001_002000" and batch_folder(138240) == "b_138001_139000"
    assert frame_path(SAMPLE, "annotations", 251).is_file()
    assert frame_path(SAMPLE / "mixed-reality", "mask", "000251") == frame_path(SAMPLE, "mask", 251)
    assert frame_path(SAMPLE, "rgb", 251).name == "000251.png"
    assert list_indices(SAMPLE) == [251]
    for bad in (0, -3, "abc", 10**6):
        with pytest.raises(ValueError):
            index_name(bad)
    with pytest.raises(ValueError):
        frame_path(SAMPLE, "normals", 1)


def test_label_library(tmp_path):
    from chocaff.mesh.label_library import read_label_library

    lib = write_library(tmp_path / "lib", [cup(29), box(4)])
    found = read_label_library(lib)
    assert sorted(found.paths) == [4, 29] and found.path_for(29).name == "cup29.usdc"
    with pytest.raises(ChocaffError, match="no labelled mesh for CHOC object id 7"):
        found.path_for(7)
    with pytest.raises(ChocaffError, match=r"object id\(s\) 3, 7"):
        found.require([3, 4, 7, 29])
    # a duplicate id names both files
    write_labelled_usd(lib / "another.usda", cup(29), source_name="x", source_sha256="0" * 64, method={})
    with pytest.raises(ChocaffError, match="recorded by two files"):
        read_label_library(lib)
    # a mapping file, relative paths, TOML or JSON
    (tmp_path / "map.json").write_text(json.dumps({"29": "lib/another.usda", "4": "lib/box4.usdc"}))
    assert read_label_library(tmp_path / "map.json").path_for(29) == (lib / "another.usda").resolve()
    (tmp_path / "map.toml").write_text('[objects]\n29 = "lib/cup29.usdc"\n')
    assert sorted(read_label_library(tmp_path / "map.toml").paths) == [29]
    (tmp_path / "bad.json").write_text(json.dumps({"29": "lib/nothing.usdc"}))
    with pytest.raises(ChocaffError, match="not found"):
        read_label_library(tmp_path / "bad.json")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ChocaffError, match="no labelled USD"):
        read_label_library(empty)


# --------------------------------------------------------------------------- the real sample, EGL and OSMesa


@pytest.fixture(scope="module")
def sample_labels(tmp_path_factory) -> Path:
    return write_library(tmp_path_factory.mktemp("labels"), [cup(29)])


@pytest.mark.parametrize("platform", ["egl", "osmesa"])
def test_real_sample(platform, sample_labels, tmp_path):
    """Frame 000251 (object 29 held by a hand): the pose conventions are right end to end."""
    out = tmp_path / "out"
    env = {**os.environ, "PYOPENGL_PLATFORM": ""}
    env.pop("PYOPENGL_PLATFORM")
    proc = subprocess.run(
        [sys.executable, "-m", "chocaff", "render", "--choc", str(SAMPLE), "--labels", str(sample_labels),
         "--out", str(out), "--gl", platform, "--indices", "251", "--copy", "--no-progress"],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    mask = read_image(frame_path(SAMPLE, "mask", 251), mode="grey")
    aff = read_image(out / "training" / "affordance" / "000251.png", mode="label")
    label = read_image(out / "training" / "label" / "000251.png", mode="label")
    assert set(np.unique(aff)) == {0, 1, 2} and set(np.unique(label)) == {0, 1, 2, 3}
    visible = (label == 1) | (label == 2)
    iou = (visible & (mask == 100)).sum() / (visible | (mask == 100)).sum()
    assert iou >= 0.9, iou
    np.testing.assert_array_equal(label == 3, mask == MASK_HAND)
    np.testing.assert_array_equal(label[label != 3], aff[label != 3])
    (row,) = read_manifest(out / "training" / "manifest.jsonl")
    assert row.qc_iou == pytest.approx(iou, abs=1e-6) and row.object_id == 29 and row.grasp_id == 0
    assert row.category == "nonstem" and row.background == "000016.png"
    assert row.pose["alignment_angle"] == pytest.approx(0.45646175742149353)
    assert row.class_pixels["arm"] == int((mask == MASK_HAND).sum())
    assert (out / "training" / "rgb" / "000251.png").read_bytes() == frame_path(SAMPLE, "rgb", 251).read_bytes()
    assert (out / "training" / "mask" / "000251.png").read_bytes() == frame_path(SAMPLE, "mask", 251).read_bytes()
    report = json.loads((out / "report.json").read_text())
    assert report["frames"]["training"] == 1 and report["failures"]["count"] == 0 and report["qc"]["flagged"] == 0
    assert "QC: mean IoU" in proc.stdout


def test_wrong_convention_is_flagged(sample_labels, tmp_path):
    """A wrong pose convention (an object turned on its side) shows up as a QC flag, not as a good label."""
    from chocaff.render.choc import build_config, run_choc

    lying = write_library(tmp_path / "lying", [_lying_cup()])
    cfg = build_config(SAMPLE, lying, tmp_path / "out", protocol="choc_aff", platform="auto", files="none")
    run = run_choc(cfg, [251], workers=1, progress=False)
    assert run.summary["qc"]["flagged"] == 1 and run.summary["qc"]["flagged_frames"][0]["frame"] == "000251"
    assert run.result.records[0].extra["qc_flagged"] is True


def _lying_cup() -> LabelledMesh:
    lm = cup(29)
    m = lm.mesh.copy()
    m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    return LabelledMesh(m, lm.labels, lm.category, object_id=29, name="lying")


# --------------------------------------------------------------------------- synthetic CHOC root


# (object id, background) -> split under choc_aff: every split is exercised
COMBOS = [(29, "000016.png"), (4, "000003.png"), (29, "000001.png"), (10, "000020.png"), (33, "000027.png"),
          (31, "000009.png"), (1, "000000.png"), (31, "000012.png")]
N_GOOD = 240
BAD = {  # frame index -> (case, expected file kind, reason fragment)
    241: ("missing annotation", "annotations", "annotation JSON not found"),
    242: ("malformed annotation", "annotations", "malformed annotation JSON"),
    243: ("missing field", "annotations", "'object_id': missing"),
    244: ("unknown object", "annotations", "unknown object id 47"),
    245: ("unknown grasp", "annotations", "unknown grasp id 5000"),
    246: ("grasp of another object", "annotations", "belongs to object"),
    247: ("missing mask", "mask", "file not found"),
    248: ("corrupt mask", "mask", "cannot decode image"),
    249: ("mask values", "mask", "unexpected values 77"),
    250: ("mask size", "mask", "wrong image size 80x60"),
    251: ("missing rgb", "rgb", "file not found"),
    252: ("corrupt rgb", "rgb", "not a PNG"),
    253: ("truncated rgb", "rgb", "truncated PNG"),
}


def _meshes() -> dict[int, LabelledMesh]:
    return {29: cup(29), 4: box(4), 10: box(10, (0.05, 0.05, 0.12)), 33: cup(33, Category.STEM, 0.15, 0.04),
            31: box(31, (0.08, 0.04, 0.09)), 1: cup(1, Category.NONSTEM, 0.09, 0.045)}


def _random_annotation(rng, object_id: int, background: str, category: Category) -> poses.Annotation:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = rng.uniform(0, np.radians(40))
    quat = [np.cos(angle / 2), *(np.sin(angle / 2) * axis)]
    hand = rng.random() < 0.7
    grasp = int(object_id * 6 + rng.integers(0, 6)) if hand else None
    return poses.Annotation(
        background_id=background,
        flip_box=bool(hand and category is Category.BOX and rng.random() < 0.5),
        grasp_id=grasp,
        location_xyz=(float(rng.uniform(-0.05, 0.05)), float(rng.uniform(0.45, 0.7)), float(rng.uniform(-0.06, 0.0))),
        pose_quaternion_wxyz=tuple(float(q) for q in quat),
        object_id=object_id,
        initial_rotation=float(rng.uniform(-3, 3)) if (hand and rng.random() < 0.2) else None,
    )


ARM = trimesh.creation.box((0.04, 0.03, 0.2))
ARM.apply_translation([0.035, 0.0, 0.0])  # beside the object's x side, in the hand frame


def _render_frame(renderer, lm: LabelledMesh, a: poses.Annotation):
    """(mask, affordance alone, occlusion %) the way CHOC rendered its frames."""
    from renderers.label_renderer import RenderItem

    obj = RenderItem(f"object:{lm.object_id}", lm, poses.camera_from_object(a), instance=1)
    items = [obj]
    if a.grasp_id is not None:
        items.append(RenderItem("arm", ARM, poses.camera_from_hand(a), class_id=3, instance=2))
    both = renderer.render(items, outputs=("instance",))
    alone = renderer.render([obj], outputs=("labels",)).labels
    mask = np.zeros(alone.shape, np.uint8)
    mask[both.instance == 1] = MASK_VALUE_BY_CATEGORY[lm.category]
    mask[both.instance == 2] = MASK_HAND
    amodal = alone > 0
    occ = 100.0 * (amodal & (mask == MASK_HAND)).sum() / max(1, amodal.sum())
    return mask, alone, float(occ)


def _write_frame(root: Path, i: int, a: poses.Annotation | None, mask: np.ndarray | None, rgb: np.ndarray | None):
    if a is not None:
        poses.write_annotation(frame_path(root, "annotations", i), a)
    if mask is not None:
        write_png(frame_path(root, "mask", i), mask)
    if rgb is not None:
        write_png(frame_path(root, "rgb", i), rgb)


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    from renderers.label_renderer import LabelRenderer

    base = tmp_path_factory.mktemp("synthetic")
    root = base / "choc"
    meshes = _meshes()
    labels = write_library(base / "labels", meshes.values())
    grasps = {"grasps": [{"id": g, "object_id": g // 6, "hand_side": g % 2, "grasp_type": (g // 2) % 3}
                         for g in range(288)]}
    table = root / "mixed-reality" / "extra" / "grasps" / "grasp_datastructure.json"
    table.parent.mkdir(parents=True)
    table.write_text(json.dumps(grasps))
    (base / "camera.json").write_text(json.dumps(SMALL.to_json()))

    expected: dict[str, dict] = {}
    renderer = LabelRenderer(SMALL, platform="auto")
    try:
        for i in range(1, N_GOOD + len(BAD) + 1):
            rng = np.random.default_rng([7, i])
            object_id, background = COMBOS[i % len(COMBOS)]
            lm = meshes[object_id]
            a = _random_annotation(rng, object_id, background, lm.category)
            mask, alone, occ = _render_frame(renderer, lm, a)
            a = poses.Annotation(**{**a.__dict__, "occlusion_ratio": occ})
            rgb = rng.integers(0, 256, (SMALL.height, SMALL.width, 3), dtype=np.uint8)
            _write_frame(root, i, a, mask, rgb)
            expected[index_name(i)] = {"annotation": a, "affordance": alone, "mask": mask}
    finally:
        renderer.close()

    # the bad frames
    ann = lambda i: frame_path(root, "annotations", i)
    ann(241).unlink()
    ann(242).write_text('{"background_id": "000016.png", "flip_box": fal')
    data = json.loads(ann(243).read_text())
    del data["object_id"]
    ann(243).write_text(json.dumps(data))
    for i, change in ((244, {"object_id": 47}), (245, {"grasp_id": 5000}), (246, {"grasp_id": 0})):
        data = json.loads(ann(i).read_text())
        data.update(change)
        if i == 244:
            data["grasp_id"] = None
        data.pop("initial_rotation", None)
        ann(i).write_text(json.dumps(data))
    frame_path(root, "mask", 247).unlink()
    m = frame_path(root, "mask", 248)
    m.write_bytes(m.read_bytes()[:40])
    write_png(frame_path(root, "mask", 249), np.full((SMALL.height, SMALL.width), 77, np.uint8))
    write_png(frame_path(root, "mask", 250), np.zeros((60, 80), np.uint8))
    frame_path(root, "rgb", 251).unlink()
    frame_path(root, "rgb", 252).write_bytes(b"definitely not a png" * 10)
    r = frame_path(root, "rgb", 253)
    r.write_bytes(r.read_bytes()[:-20])
    return {"root": root, "labels": labels, "camera": base / "camera.json", "expected": expected}


def _config(synthetic, out: Path, **kw):
    from chocaff.render.choc import build_config

    return build_config(synthetic["root"], synthetic["labels"], out, protocol="choc_aff", intrinsics=SMALL,
                        platform="auto", **kw)


def test_synthetic_run_writes_every_split(synthetic, tmp_path):
    from chocaff.dataset.protocol import read_protocol
    from chocaff.render.choc import run_choc

    out = tmp_path / "out"
    indices = list(range(1, N_GOOD + len(BAD) + 1))
    run = run_choc(_config(synthetic, out), indices, workers=1, progress=False)
    result = run.result
    proto = read_protocol("choc_aff")

    # every bad frame is exactly one failure naming its file; the run went on
    by_frame = {f.frame: f for f in result.failures}
    assert sorted(by_frame) == [index_name(i) for i in BAD]
    assert len(result.failures) == len(BAD)
    for i, (case, kind, fragment) in BAD.items():
        f = by_frame[index_name(i)]
        assert fragment in f.reason, (case, f)
        assert Path(f.file).name.startswith(index_name(i)) and f"/{kind}/" in f.file, (case, f)
    lines = [json.loads(s) for s in (out / "failures.jsonl").read_text().splitlines()]
    assert [ln["frame"] for ln in lines] == [index_name(i) for i in BAD]
    assert set(lines[0]) == {"frame", "file", "reason"}
    assert result.exit_code == 1

    # every good frame: right split, exact labels, arm where the mask is hand, IoU 1
    assert len(result.records) == N_GOOD
    seen_splits = set()
    for rec in result.records:
        exp = synthetic["expected"][rec.index]
        a = exp["annotation"]
        split = proto.assign(a.object_id, a.background_id)
        assert rec.split == split
        seen_splits.add(split)
        aff = read_image(out / rec.files["affordance"], mode="label")
        label = read_image(out / rec.files["label"], mode="label")
        np.testing.assert_array_equal(aff, exp["affordance"])
        want = exp["affordance"].copy()
        want[exp["mask"] == MASK_HAND] = 3
        np.testing.assert_array_equal(label, want)
        assert rec.files["rgb"] == f"{split}/rgb/{rec.index}.png"
        assert (out / rec.files["mask"]).read_bytes() == frame_path(synthetic["root"], "mask", rec.index).read_bytes()
        if (exp["affordance"] > 0).any() or (exp["mask"] > 0).any():
            assert rec.qc_iou == 1.0
        assert rec.occlusion_ratio == pytest.approx(rec.extra["occlusion_ratio_rendered"], abs=1e-3)
        if a.grasp_id is not None:
            assert rec.hand_side == ("right", "left")[a.grasp_id % 2]
            assert rec.grasp_type == ("bottom", "natural", "top")[(a.grasp_id // 2) % 3]
        else:
            assert rec.hand_side is None and rec.class_pixels["arm"] == 0
    assert seen_splits == set(proto.splits)

    # manifests, report and card agree with the records
    report = json.loads((out / "report.json").read_text())
    for split in proto.splits:
        rows = read_manifest(out / split / "manifest.jsonl")
        assert [r.index for r in rows] == sorted(r.index for r in result.records if r.split == split)
        assert report["frames"][split] == len(rows) > 0
    assert report["frames"]["total"] == N_GOOD and report["failures"]["count"] == len(BAD)
    assert report["qc"]["flagged"] == 0
    shares = report["class_shares"]["all"]
    assert shares["graspable"] > 0 and shares["contain"] > 0 and shares["arm"] > 0
    assert abs(sum(shares.values()) - 1.0) < 1e-4
    card = json.loads((out / "dataset.json").read_text())
    assert card["counts"]["total"] == N_GOOD and card["config"]["protocol"] == "choc_aff"
    # no temporary file left anywhere
    assert not [p for p in out.rglob("*") if ".tmp" in p.name]


def test_strict_stops_at_first_failure(synthetic, tmp_path):
    from chocaff.render.choc import run_choc

    run = run_choc(_config(synthetic, tmp_path / "out", files="none"), list(range(239, 254)), workers=1,
                   strict=True, progress=False)
    assert [f.frame for f in run.result.failures] == ["000241"]
    assert run.result.pending > 0 and run.result.exit_code == 1
    assert not (tmp_path / "out" / "training" / "rgb").exists()  # files="none"


def test_two_workers_same_bytes(synthetic, tmp_path):
    """The job pickles into worker processes, each with its own renderer, and gives the same bytes."""
    from chocaff.render.choc import run_choc

    indices = list(range(1, 25))
    one = run_choc(_config(synthetic, tmp_path / "one"), indices, workers=1, progress=False)
    two = run_choc(_config(synthetic, tmp_path / "two"), indices, workers=2, progress=False)
    assert [r.to_json() for r in one.result.records] == [r.to_json() for r in two.result.records]
    for split in ("training", "validation", "test_background", "test_instances"):
        assert (tmp_path / "one" / split / "manifest.jsonl").read_bytes() == \
            (tmp_path / "two" / split / "manifest.jsonl").read_bytes()


def test_cli_exit_status_and_resume(synthetic, tmp_path):
    from typer.testing import CliRunner

    from chocaff.cli import app

    out = tmp_path / "out"
    args = ["render", "--choc", str(synthetic["root"]), "--labels", str(synthetic["labels"]), "--out", str(out),
            "--camera", str(synthetic["camera"]), "--indices", "1-8,247", "--workers", "1", "--no-progress"]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 1, res.output
    assert "1 frame(s) failed" in res.output and "frames" in res.output
    report = json.loads((out / "report.json").read_text())
    assert report["frames"]["total"] == 8 and report["failures"]["count"] == 1
    # the same command again skips what is done and redoes only the failed frame
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 1 and "8 frame(s) skipped" in res.output
    ok = CliRunner().invoke(app, [*args[:-5], "--indices", "1-8", "--workers", "1", "--no-progress"])
    assert ok.exit_code == 0, ok.output
    bad = CliRunner().invoke(app, ["render", "--choc", str(tmp_path), "--labels", str(synthetic["labels"]),
                                   "--out", str(out)])
    assert bad.exit_code != 0


def test_pure_helpers():
    from chocaff.render.choc import (
        check_mask,
        check_png_file,
        qc_iou,
        rendered_occlusion,
    )

    from chocaff.render.labels import subtraction_label

    mask = np.array([[0, 100, 200], [100, 100, 0]], np.uint8)
    aff = np.array([[0, 1, 1], [2, 0, 0]], np.uint8)
    np.testing.assert_array_equal(subtraction_label(aff, mask), [[0, 1, 3], [2, 0, 0]])
    assert qc_iou(aff, mask) == pytest.approx(2 / 3)
    assert qc_iou(np.zeros_like(aff), np.zeros_like(mask)) is None
    assert rendered_occlusion(aff, mask) == pytest.approx(100 / 3)
    assert check_mask(mask, Path("m.png"))[100] == 3
    with pytest.raises(ChocaffError, match="unexpected values 7"):
        check_mask(np.array([[7, 0]], np.uint8), Path("m.png"))
    with pytest.raises(ChocaffError, match="not a PNG"):
        check_png_file(b"x" * 40, Path("r.png"), (2, 2))


def test_fast_frame_stats_equal_the_plain_definitions():
    from chocaff.dataset.manifest import class_pixel_counts, visible_bbox
    from chocaff.render.choc import frame_stats, qc_iou, rendered_occlusion
    from chocaff.render.labels import subtraction_label as make_label

    rng = np.random.default_rng(3)
    for n in range(6):
        mask = rng.choice(np.array([0, 50, 100, 150, 200], np.uint8), size=(48, 64), p=[0.5, 0.1, 0.2, 0.05, 0.15])
        aff = np.zeros((48, 64), np.uint8)
        if n:  # frame 0: nothing rendered at all
            aff[rng.integers(0, 20):rng.integers(25, 48), rng.integers(0, 30):rng.integers(35, 64)] = 1
            aff[rng.random((48, 64)) < 0.1 * (aff > 0)] = 2
        if n == 5:
            mask[:] = 0
        stats = frame_stats(aff, mask)
        label = make_label(aff, mask)
        np.testing.assert_array_equal(stats.label, label)
        assert stats.class_pixels == class_pixel_counts(label)
        assert stats.bbox_xywh == visible_bbox(label)
        iou = qc_iou(aff, mask)
        assert (stats.qc_iou is None and iou is None) or stats.qc_iou == pytest.approx(iou)
        assert stats.occlusion == pytest.approx(rendered_occlusion(aff, mask))


def test_resolution_comes_from_the_input_images(synthetic):
    from chocaff.core.camera import CHOC_INTRINSICS
    from chocaff.render.choc import probe_intrinsics

    assert probe_intrinsics(SAMPLE, [251]) == CHOC_INTRINSICS
    cam = probe_intrinsics(synthetic["root"], [247, 3])  # 247 has no mask: the next frame decides
    assert (cam.width, cam.height, cam.cx, cam.cy) == (160, 120, 80.0, 60.0)
    assert cam.fx == pytest.approx(CHOC_INTRINSICS.fx / 4)
