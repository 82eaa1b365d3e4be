"""New mixed-reality frames end to end: CHOC root encodings, z-buffer labels versus CHOC-AFF's subtraction rule,
`render --choc` on the generated root, determinism, and the default `chocaff render` run (reduced count)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from chocaff.choc.layout import batch_folder, frame_path
from chocaff.core.classes import MASK_HAND, MASK_VALUE_BY_CATEGORY, Category
from chocaff.dataset.reader import open_dataset
from chocaff.core.images import read_image
from chocaff.mesh.labelled import LabelledMesh
from chocaff.mesh.library import generate
from chocaff.choc.poses import camera_from_hand, camera_from_object, read_annotation
from chocaff.render.labels import occlusion_ratio, subtraction_label
from chocaff.render.config import RenderConfig, RunOptions
from chocaff.render.frame_files import depth_mm
from chocaff.render.new import run_new_full

PHOTOS = Path(__file__).parent / "data" / "backgrounds"  # test photos with their own tables (not the default set)

OBJECT_IDS = (0, 1, 2, 4)  # box, nonstem, stem, box: training, validation, test_instances, validation


def _ring_hand(ext: tuple[float, float, float], k: int) -> trimesh.Trimesh:
    """A stand-in 'hand': a ring round the container (in front of it and behind it) plus a forearm toward -y."""
    r = max(ext[0], ext[1]) / 2 + 0.012
    ring = trimesh.creation.torus(major_radius=r, minor_radius=0.009, major_sections=32, minor_sections=8)
    ring.apply_translation([0, 0, ext[2] * (0.35 + 0.25 * k)])
    arm = trimesh.creation.capsule(height=0.3, radius=0.03, count=[12, 12])
    arm.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    arm.apply_translation([0, -r - 0.17, ext[2] * (0.35 + 0.25 * k)])
    return trimesh.util.concatenate([ring, arm])


def build_assets(root: Path) -> tuple[Path, Path]:
    from chocaff.mesh.usd_io import write_labelled_usd

    lib, gdir = root / "objects", root / "grasps"
    (gdir / "meshes").mkdir(parents=True)
    lib.mkdir(parents=True)
    rows = []
    for oid in OBJECT_IDS:
        g = generate(oid)
        lm = LabelledMesh(g.mesh, g.truth_labels, g.spec.category, oid, g.spec.name, {"material": g.material})
        write_labelled_usd(lib / f"{oid:04d}.usdc", lm, source_name="library", source_sha256="0" * 64,
                           method={"kind": "construction"})
        for k in range(2):
            gid = 2 * oid + k
            _ring_hand(g.extents(), k).export(gdir / "meshes" / f"{gid:04d}.glb")
            rows.append({"id": gid, "object_id": oid, "hand_side": k, "grasp_type": 1, "alignment_angle": 0.3 * k,
                         "skin_tone": [0.78, 0.6, 0.5]})
    (gdir / "grasp_datastructure.json").write_text(json.dumps({"grasps": rows}))
    return lib, gdir


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    root = tmp_path_factory.mktemp("newdata")
    lib, gdir = build_assets(root / "assets")
    cfg = RenderConfig(seed=5, frames_per_pair=2, table_top_fraction=0.25, objects=lib, grasps=gdir,
                       backgrounds=PHOTOS, background_names=("000000.png", "000001.png", "000002.png"),
                       distractors=False, second_hand=False)  # clutter: tests/test_clutter.py (a CHOC root
    # cannot carry it, so `render --choc` reproduces the labels only where no distractor hides the object)
    run = run_new_full(cfg, RunOptions(out=root / "out", workers=1, progress=False, contact_sheet=True))
    return cfg, run, lib, gdir, root / "out"



def test_choc_root_encodings_and_annotations(generated):
    cfg, run, _, _, out = generated
    assert not run.result.failures
    assert len(run.result.records) == len(OBJECT_IDS) * 3 * 2
    modes = {r.extra["mode"] for r in run.result.records}
    assert modes == {"hand", "table"}
    for r in run.result.records:
        i = r.index
        assert frame_path(out, "rgb", i) == out / "mixed-reality" / "rgb" / batch_folder(i) / f"{i}.png"
        a = read_annotation(frame_path(out, "annotations", i))
        cat = Category.parse(r.category)
        mask = read_image(frame_path(out, "mask", i), mode="unchanged")
        assert mask.ndim == 2 and mask.dtype == np.uint8 and mask.shape == (480, 640)
        assert set(np.unique(mask).tolist()) <= {0, MASK_VALUE_BY_CATEGORY[cat], MASK_HAND}
        depth = read_image(frame_path(out, "depth", i), mode="unchanged")
        assert depth.dtype == np.uint16 and depth.shape == (480, 640, 3)
        assert (depth[:, :, 0] == depth[:, :, 1]).all() and (depth[:, :, 0] == depth[:, :, 2]).all()
        assert ((depth[:, :, 0] > 0) == (mask > 0)).all()  # object+hand only, background 0
        obj_mm = depth[:, :, 0][mask == MASK_VALUE_BY_CATEGORY[cat]]
        assert 250 < obj_mm.min() and obj_mm.max() < 2000
        amodal = read_image(frame_path(out, "amodal", i), mode="unchanged")
        assert set(np.unique(amodal).tolist()) <= {0, MASK_VALUE_BY_CATEGORY[cat]}
        assert (amodal[mask == MASK_VALUE_BY_CATEGORY[cat]] > 0).all()  # amodal covers the visible object
        assert a.occlusion_ratio == pytest.approx(occlusion_ratio(amodal > 0, mask))
        assert r.occlusion_ratio == pytest.approx(a.occlusion_ratio, abs=1e-5)
        rgb = read_image(frame_path(out, "rgb", i), mode="rgb")
        assert rgb.shape == (480, 640, 3)
        if a.grasp_id is None:
            assert r.extra["mode"] == "table" and a.initial_rotation is None
            assert "second_hand" in r.extra or not (mask == MASK_HAND).any()  # only a resting second arm is hand
        else:
            assert a.initial_rotation == pytest.approx(0.3 * (a.grasp_id % 2))  # the grasp's alignment angle
            assert r.hand_side in ("right", "left")
        # the split copy is the same file
        assert (out / r.files["mask"]).read_bytes() == frame_path(out, "mask", i).read_bytes()
        lab = read_image(out / r.files["label"], mode="label")
        assert r.class_pixels["arm"] == int((lab == 3).sum()) == int((mask == MASK_HAND).sum())
        assert r.extra["lighting"]["source"] in ("hdri", "photo") and "brightness" in r.extra["randomisation"]
        assert r.class_pixels["arm"] <= 0.25 * 640 * 480
    ds = open_dataset(out)
    assert set(ds.splits) == {"training", "validation", "test_background", "test_instances"}
    assert ds.card["seed"] == 5 and ds.card["config"]["frames_per_pair"] == 2
    assert (out / "report.json").is_file() and (out / "contact_sheet.png").is_file()
    assert (out / "mixed-reality" / "extra" / "grasps" / "grasp_datastructure.json").is_file()


def test_subtraction_rule_agrees_with_zbuffer_except_where_the_arm_is_behind(generated):
    """With CHOC's mask the subtraction rule gives the z-buffer label everywhere; with the arm's full silhouette
    (what a renderer without a depth test would mark) it differs exactly where the arm is behind the object."""
    from chocaff.hands.grasps import read_grasp_mesh
    from chocaff.mesh.usd_io import read_labelled_usd
    from renderers.label_renderer import LabelRenderer, RenderItem

    cfg, run, lib, gdir, out = generated
    behind_total = 0
    with LabelRenderer(cfg.intrinsics) as lr:
        for r in run.result.records:
            label = read_image(out / r.files["label"], mode="label")
            affordance = read_image(out / r.files["affordance"], mode="label")
            mask = read_image(frame_path(out, "mask", r.index), mode="grey")
            assert set(np.unique(affordance).tolist()) <= {0, 1, 2}
            assert np.array_equal(subtraction_label(affordance, mask), label)
            if r.grasp_id is None:
                continue
            a = read_annotation(frame_path(out, "annotations", r.index))
            lm = read_labelled_usd(lib / f"{r.object_id:04d}.usdc")
            obj = lr.render([RenderItem(f"o{r.object_id}", lm, camera_from_object(a))])
            hand = lr.render([RenderItem(f"h{r.grasp_id}", read_grasp_mesh(r.grasp_id, gdir), camera_from_hand(a), 3)])
            silhouette = np.where(hand.labels == 3, np.uint8(MASK_HAND), np.uint8(0))
            naive = subtraction_label(obj.labels, silhouette)
            behind = (hand.labels == 3) & (obj.labels > 0) & (hand.depth > obj.depth)
            assert np.array_equal(naive != label, behind)
            assert (label[behind] == obj.labels[behind]).all() and (label[behind] > 0).all()
            behind_total += int(behind.sum())
    assert behind_total > 500  # the ring passes behind the containers: the case is really exercised


def test_render_choc_on_the_generated_root_reproduces_the_labels(generated, tmp_path):
    from chocaff.render.choc import build_config, run_choc

    cfg, run, lib, _, out = generated
    config = build_config(out, lib, tmp_path / "aff", protocol="default", files="none")
    again = run_choc(config, [r.index for r in run.result.records], workers=1, progress=False)
    assert not again.result.failures and len(again.result.records) == len(run.result.records)
    for mine, theirs in zip(run.result.records, again.result.records):
        assert (mine.index, mine.split) == (theirs.index, theirs.split)
        clutter = mine.extra.get("distractors") or mine.extra.get("distractor_containers")
        for kind in ("label", "affordance"):
            a = read_image(out / mine.files[kind], mode="label")
            b = read_image(tmp_path / "aff" / theirs.files[kind], mode="label")
            if not clutter:
                assert np.array_equal(a, b), (mine.index, kind)
            else:  # a CHOC root cannot carry clutter: where it hides the object, --choc labels the object
                diff = a != b
                assert (a[diff] == 0).all() and np.isin(b[diff], (1, 2)).all(), (mine.index, kind)
        assert clutter or theirs.qc_iou is None or theirs.qc_iou == 1.0


def test_same_seed_same_bytes(generated, tmp_path):
    cfg, run, _, _, out = generated
    from dataclasses import replace

    quiet = RunOptions(workers=1, progress=False, contact_sheet=False)
    again = run_new_full(replace(cfg, limit=3), replace(quiet, out=tmp_path / "again"))
    assert [r.index for r in again.result.records] == ["000001", "000002", "000003"]
    for r in again.result.records:
        for kind in ("rgb", "mask", "depth", "amodal", "annotations"):
            assert frame_path(tmp_path / "again", kind, r.index).read_bytes() == \
                frame_path(out, kind, r.index).read_bytes(), (r.index, kind)
    run_new_full(replace(cfg, limit=1, seed=6), replace(quiet, out=tmp_path / "other"))
    assert frame_path(tmp_path / "other", "annotations", "000001").read_bytes() != \
        frame_path(out, "annotations", "000001").read_bytes()


def test_pure_encodings():
    d = np.array([[0.0, 0.4567], [1.2, 70.0]], np.float32)
    mm = depth_mm(d)
    assert mm.dtype == np.uint16 and mm.shape == (2, 2, 3) and mm[:, :, 0].tolist() == [[0, 457], [1200, 65535]]
    amodal = np.array([[1, 1], [1, 0]], bool)
    mask = np.array([[200, 100], [0, 200]], np.uint8)
    assert occlusion_ratio(amodal, mask) == pytest.approx(100 / 3)


def test_default_run_from_the_cli_reduced(tmp_path, monkeypatch):
    """`chocaff render` with no --choc and no --out: bundled library, grasps and backgrounds into ./chocaff-data."""
    from typer.testing import CliRunner

    from chocaff.cli import app

    monkeypatch.chdir(tmp_path)
    res = CliRunner().invoke(app, ["render", "--frames-per-pair", "1", "--limit", "20", "--workers", "2",
                                   "--no-progress", "--seed", "3"])
    assert res.exit_code == 0, res.output
    assert "training" in res.output and "graspable" in res.output  # the summary table
    out = tmp_path / "chocaff-data"
    ds = open_dataset(out)
    counts = {s: len(ds.records(s)) for s in ds.splits}
    assert sum(counts.values()) == 20 and all(counts.values()), counts
    assert {r.extra["mode"] for r in ds.all_records()} == {"hand", "table"}
    sheet = read_image(out / "contact_sheet.png", mode="rgb")
    assert sheet.shape[0] > 300 and sheet.shape[1] > 600
    assert not (out / "failures.jsonl").read_text().strip()
    for r in ds.all_records():
        assert r.bbox_xywh is not None and r.class_pixels["graspable"] > 0
        if r.grasp_id is not None:
            assert r.hand_side in ("right", "left") and r.grasp_type in ("bottom", "natural", "top")
            assert r.class_pixels["arm"] > 0
    # `chocaff render --choc` on the generated CHOC root with the bundled cad_labels gives the same labels
    from chocaff.core.assets import cad_labels_dir

    res = CliRunner().invoke(app, ["render", "--choc", str(out), "--labels", str(cad_labels_dir()), "--out",
                                   str(tmp_path / "aff"), "--protocol", "default", "--no-images", "--workers", "1",
                                   "--no-progress"])
    assert res.exit_code == 0, res.output
    aff = open_dataset(tmp_path / "aff")
    theirs = {r.index: r for r in aff.all_records()}
    assert len(theirs) == 20
    exact = 0
    for r in ds.all_records():
        assert theirs[r.index].split == r.split
        ours, back = ds.read(r, "label"), aff.read(theirs[r.index], "label")
        diff = ours != back
        if not (r.extra.get("distractors") or r.extra.get("distractor_containers")):
            assert not diff.any(), r.index
        else:  # a CHOC root cannot carry distractors: where one hides the object, --choc labels the object
            assert (ours[diff] == 0).all() and np.isin(back[diff], (1, 2)).all(), r.index
        exact += not diff.any()
    assert exact > 0  # every default background lays a table with clutter: most of it hides nothing


def test_user_backgrounds_without_json(generated, tmp_path):
    """A user's folder of photos of another size and without JSON: cropped to 4:3, default support plane."""
    from dataclasses import replace

    from PIL import Image

    cfg = generated[0]
    photos = tmp_path / "photos"
    photos.mkdir()
    rng = np.random.default_rng(0)
    for name in ("000000.png", "000001.jpg"):
        Image.fromarray(rng.integers(0, 255, (600, 1000, 3), dtype=np.uint8)).save(photos / name)
    run = run_new_full(replace(cfg, backgrounds=photos, background_names=None, limit=4, table_top_fraction=0.5),
                       RunOptions(out=tmp_path / "out", workers=1, progress=False, contact_sheet=False))
    assert not run.result.failures and len(run.result.records) == 4
    assert {r.background for r in run.result.records} == {"000000.png", "000001.jpg"}
    card = json.loads((tmp_path / "out" / "dataset.json").read_text())
    assert card["background_info"]["000000.png"]["from_json"] is False
    # no support plane known: no shadow cast on the photo at all (neither the sun's nor the contact shadow)
    for r in run.result.records:
        assert r.extra.get("plane_shadow") is None and r.extra.get("contact_shadow") is None, r.index
    assert read_image(frame_path(tmp_path / "out", "rgb", "000001"), mode="rgb").shape == (480, 640, 3)
