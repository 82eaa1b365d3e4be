"""BOP export of a real rendered dataset, checked against oracles that are not the writer: the PLY read back
with trimesh, vertices projected with the written cam_K and pose (pinhole formula), brute-force diameters,
the dataset's own label/amodal/depth images. The BOP toolkit's own readers and scripts run in
`.ci/compat_bop` (they need numpy < 2, so they live in their own venv, outside the unit tests)."""

from __future__ import annotations

from pathlib import Path

import json

import numpy as np
import pytest
import trimesh
from scipy.spatial.distance import cdist
from typer.testing import CliRunner

from chocaff.cli import app
from chocaff.core.camera import CHOC_INTRINSICS
from chocaff.core.errors import ChocaffError
from chocaff.core.images import read_image
from chocaff.dataset.bop import bop_bbox, export_bop, gt_info
from chocaff.dataset.reader import open_dataset
from chocaff.render.config import RenderConfig, RunOptions
from chocaff.render.new import run_new_full

PHOTOS = Path(__file__).parent / "data" / "backgrounds"  # test photos with their own tables (not the default set)

OBJECT_IDS = (0, 1, 2, 29)  # box, nonstem, stem and the clear cup: several splits of the default protocol


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("bop")
    cfg = RenderConfig(seed=3, frames_per_pair=1, table_top_fraction=0.25, object_ids=OBJECT_IDS,
                       backgrounds=PHOTOS, background_names=("000000.png", "000005.png"), randomise=False,
                       intrinsics=CHOC_INTRINSICS.with_size(320, 240))
    ds = root / "ds"
    run_new_full(cfg, RunOptions(out=ds, workers=1, progress=False, contact_sheet=False))
    out = root / "bop" / "chocaff"
    res = CliRunner().invoke(app, ["export", str(ds), "--format", "bop", "-o", str(out), "--no-progress"])
    assert res.exit_code == 0, res.output
    return ds, out


def _scene_files(out):
    for folder in sorted(p for p in out.iterdir() if p.is_dir() and p.name != "models"):
        for scene in sorted(folder.iterdir()):
            yield folder.name, scene


def test_layout_and_cross_file_facts(exported):
    src, out = exported
    ds = open_dataset(src)
    cam = json.loads((out / "camera.json").read_text())
    assert (cam["width"], cam["height"], cam["depth_scale"]) == (320, 240, 1.0)
    info = json.loads((out / "models" / "models_info.json").read_text())
    assert sorted(int(k) for k in info) == sorted({r.object_id + 1 for r in ds.all_records()})
    folders = {"training": "train", "validation": "val", "test_background": "test_background", "test_instances": "test_instances"}
    n = 0
    for r in ds.all_records():
        scene = out / folders[r.split] / f"{(int(r.index) - 1) // 1000:06d}"
        im = int(r.index)
        gt = json.loads((scene / "scene_gt.json").read_text())[str(im)]
        assert len(gt) == 1 and gt[0]["obj_id"] == r.object_id + 1
        camera = json.loads((scene / "scene_camera.json").read_text())[str(im)]
        assert camera["cam_K"] == [cam["fx"], 0.0, cam["cx"], 0.0, cam["fy"], cam["cy"], 0.0, 0.0, 1.0]
        # the images are the dataset's own, re-encoded for BOP (single-channel depth, 0/255 masks)
        depth = read_image(scene / "depth" / f"{im:06d}.png", mode="unchanged")
        assert depth.ndim == 2 and depth.dtype == np.uint16
        np.testing.assert_array_equal(depth, ds.read(r, "depth"))
        mask = read_image(scene / "mask" / f"{im:06d}_000000.png", mode="unchanged")
        visib = read_image(scene / "mask_visib" / f"{im:06d}_000000.png", mode="unchanged")
        np.testing.assert_array_equal(mask > 0, ds.read(r, "amodal") > 0)
        np.testing.assert_array_equal(visib > 0, np.isin(ds.read(r, "label"), (1, 2)))
        assert set(np.unique(mask)) <= {0, 255}
        assert (scene / "rgb" / f"{im:06d}.png").read_bytes() == ds.path(r, "rgb").read_bytes()
        gi = json.loads((scene / "scene_gt_info.json").read_text())[str(im)][0]
        assert gi["px_count_all"] == int((mask > 0).sum()) and gi["px_count_visib"] == int((visib > 0).sum())
        n += 1
    assert n == len(ds.all_records()) > 0
    targets = json.loads((out / "test_targets_bop19.json").read_text())
    tests = [r for r in ds.all_records() if r.split.startswith("test")]
    assert sorted((t["scene_id"], t["im_id"], t["obj_id"]) for t in targets) == sorted(
        ((int(r.index) - 1) // 1000, int(r.index), r.object_id + 1) for r in tests)


def test_models_are_mm_bbox_centred_and_models_info_is_exact(exported):
    _, out = exported
    info = json.loads((out / "models" / "models_info.json").read_text())
    for key, row in info.items():
        m = trimesh.load(out / "models" / f"obj_{int(key):06d}.ply", process=False)
        v = np.asarray(m.vertices)
        assert len(m.vertex_normals) == len(v)
        lo, hi = v.min(axis=0), v.max(axis=0)
        np.testing.assert_allclose((lo + hi) / 2, 0, atol=1e-4)  # origin at the bbox centre
        assert 100 < np.linalg.norm(hi - lo) < 400  # millimetres: the library's containers are 14-27 cm
        np.testing.assert_allclose([row["min_x"], row["min_y"], row["min_z"]], lo, atol=1e-4)
        np.testing.assert_allclose([row["size_x"], row["size_y"], row["size_z"]], hi - lo, atol=1e-4)
        brute = max(cdist(v[i : i + 500], v).max() for i in range(0, len(v), 500))
        assert row["diameter"] == pytest.approx(brute, abs=1e-4)


def test_poses_project_the_model_onto_its_mask_and_depth(exported):
    """Pinhole projection of the written model with the written pose lands on the exported silhouette."""
    _, out = exported
    cam = json.loads((out / "camera.json").read_text())
    k = np.array([[cam["fx"], 0, cam["cx"]], [0, cam["fy"], cam["cy"]], [0, 0, 1.0]])
    checked = 0
    for _, scene in _scene_files(out):
        gts = json.loads((scene / "scene_gt.json").read_text())
        infos = json.loads((scene / "scene_gt_info.json").read_text())
        for im, (gt,) in gts.items():
            v = np.asarray(trimesh.load(out / "models" / f"obj_{gt['obj_id']:06d}.ply", process=False).vertices)
            r = np.asarray(gt["cam_R_m2c"]).reshape(3, 3)
            assert np.allclose(r @ r.T, np.eye(3), atol=1e-9) and np.linalg.det(r) > 0
            pc = v @ r.T + np.asarray(gt["cam_t_m2c"])
            uv = pc @ k.T
            uv = uv[:, :2] / uv[:, 2:]
            mask = read_image(scene / "mask" / f"{int(im):06d}_000000.png", mode="unchanged") > 0
            ys, xs = np.nonzero(mask)
            # the silhouette's pixel box is the projected vertices' box (pixel (i, j) spans [i, i+1) x [j, j+1))
            assert abs(xs.min() - uv[:, 0].min()) < 1.5 and abs(xs.max() + 1 - uv[:, 0].max()) < 1.5
            assert abs(ys.min() - uv[:, 1].min()) < 1.5 and abs(ys.max() + 1 - uv[:, 1].max()) < 1.5
            bbox = infos[im][0]["bbox_obj"]
            assert bbox == [int(xs.min()), int(ys.min()), int(xs.max() - xs.min()), int(ys.max() - ys.min())]
            # depth (mm) on the visible object lies within the posed model's z range
            depth = read_image(scene / "depth" / f"{int(im):06d}.png", mode="unchanged").astype(float)
            visib = read_image(scene / "mask_visib" / f"{int(im):06d}_000000.png", mode="unchanged") > 0
            d = depth[visib]
            assert d.min() >= pc[:, 2].min() - 1.0 and d.max() <= pc[:, 2].max() + 1.0
            checked += 1
    assert checked >= 4


def test_same_bytes_for_any_worker_count(exported, tmp_path):
    src, out = exported
    again = tmp_path / "again"
    export_bop(src, again, workers=2)
    files = sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(again) for p in again.rglob("*") if p.is_file())
    for rel in files:
        assert (out / rel).read_bytes() == (again / rel).read_bytes(), rel


def test_gt_info_definitions_hand_made():
    mask = np.zeros((6, 8), bool)
    mask[1:4, 2:7] = True
    visib = mask.copy()
    visib[1:4, 5:7] = False
    depth = np.where(mask, 700, 0).astype(np.uint16)
    depth[1, 2] = 0
    assert bop_bbox(mask) == [2, 1, 4, 2]  # BOP's box: w = x_max - x_min
    assert gt_info(mask, visib, depth) == {"bbox_obj": [2, 1, 4, 2], "bbox_visib": [2, 1, 2, 2], "px_count_all": 15,
                                           "px_count_valid": 14, "px_count_visib": 9, "visib_fract": 0.6}
    empty = np.zeros_like(mask)
    assert gt_info(mask, empty, depth)["bbox_obj"] == [-1, -1, -1, -1]  # as calc_gt_info: no box when unseen


def test_frames_without_depth_are_refused(tmp_path):
    from _dataset_factory import build_dataset

    from chocaff.dataset.manifest import FrameRecord, read_manifest, write_manifest

    root = tmp_path / "ds"
    build_dataset(root)  # as `render --choc` writes: no depth, no amodal
    path = root / "validation" / "manifest.jsonl"
    rows = [r.to_json() for r in read_manifest(path)]
    for row in rows:
        row["files"].pop("depth")
    write_manifest(path, [FrameRecord.from_json(row) for row in rows])
    with pytest.raises(ChocaffError, match="has no depth file: BOP export needs"):
        export_bop(root, tmp_path / "bop")
    assert not (tmp_path / "bop").exists()  # refused before writing anything
