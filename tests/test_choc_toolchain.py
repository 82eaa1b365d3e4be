"""A generated root as CHOC's and CHOC-AFF's tools read it: class images every reader decodes to the same ids,
NOCS maps in CHOC's encoding and frame (checked against depth with the toolkit's own formula, and against the
real CHOC frame 000251), a complete `extra/`, and `mixed-reality/affordance/` laid out as the CHOC-AFF release.

Oracles: third-party readers (OpenCV, Pillow, imageio), the CHOC toolkit's inspect formula re-implemented from
its source (scipy quaternion, +height/2, Rx(-90), back-projection) on the rendered depth, and CHOC's real NOCS."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import imageio.v3 as iio
import numpy as np
import pytest
import trimesh
from PIL import Image
from scipy.spatial.transform import Rotation

from chocaff.choc.layout import batch_folder, frame_path, list_indices
from chocaff.core.assets import cad_labels_dir
from chocaff.core.camera import CHOC_INTRINSICS
from chocaff.dataset.reader import open_dataset
from chocaff.render.config import RenderConfig, RunOptions
from chocaff.render.frame_files import nocs_u8
from chocaff.render.new import run_new_full

PHOTOS = Path(__file__).parent / "data" / "backgrounds"  # test photos with their own tables (not the default set)

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "tests" / "data" / "choc-sample"
#: box (training), mug with an off-centre handle (validation), the clear cup of CHOC's size (training)
OBJECT_IDS = (0, 1, 29)


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    out = tmp_path_factory.mktemp("toolchain") / "out"
    cfg = RenderConfig(seed=3, frames_per_pair=2, table_top_fraction=0.5, object_ids=OBJECT_IDS,
                       backgrounds=PHOTOS, background_names=("000000.png",), randomise=False)
    run = run_new_full(cfg, RunOptions(out=out, workers=1, progress=False, contact_sheet=False))
    assert not run.result.failures
    return out, run


def _readers(path: Path) -> dict[str, np.ndarray]:
    return {
        "cv2 -1": cv2.imread(str(path), -1),
        "cv2 grayscale": cv2.imread(str(path), cv2.IMREAD_GRAYSCALE),
        "PIL array": np.array(Image.open(path)),
        "PIL convert L": np.array(Image.open(path).convert("L")),
        "imageio": iio.imread(path),
    }


def test_every_class_image_reads_as_the_same_ids_in_every_reader(root):
    out, run = root
    ds = open_dataset(out)
    paths = []
    for r in run.result.records:
        for kind, allowed in (("affordance", {0, 1, 2}), ("label", {0, 1, 2, 3})):
            paths.append((out / r.files[kind], allowed, ds.read(r, kind)))
        paths.append((frame_path(out, "affordance", r.index), {0, 1, 2}, ds.read(r, "affordance")))
    assert len(paths) == 3 * len(run.result.records)
    for path, allowed, ours in paths:
        got = _readers(path)
        for name, arr in got.items():
            assert arr.ndim == 2 and arr.dtype == np.uint8, (path, name, arr.shape)
            np.testing.assert_array_equal(arr, ours, err_msg=f"{path} {name}")
        assert set(np.unique(ours).tolist()) <= allowed
    # the label image's arm pixels are the mask's hand pixels: the ids are really ids
    for r in run.result.records:
        label = cv2.imread(str(out / r.files["label"]), -1)
        mask = cv2.imread(str(frame_path(out, "mask", r.index)), -1)
        np.testing.assert_array_equal(label == 3, mask == 200)
        assert r.class_pixels["graspable"] == int((label == 1).sum())


def _toolkit_points(out: Path, index: str):
    """The CHOC toolkit's inspect, re-implemented from its source: (annotated NOCS points, depth points), mm."""
    folder = batch_folder(index)
    mr = out / "mixed-reality"
    ann = json.loads((mr / "annotations" / folder / f"{index}.json").read_text())
    table = json.loads((mr / "extra" / "object_models" / "object_datastructure.json").read_text())
    obj = table["objects"][ann["object_id"]]
    depth = cv2.imread(str(mr / "depth" / folder / f"{index}.png"), cv2.IMREAD_UNCHANGED)[:, :, 2]
    nocs = cv2.imread(str(mr / "nocs" / folder / f"{index}.png"))[:, :, ::-1]
    mask = cv2.imread(str(mr / "mask" / folder / f"{index}.png"))[:, :, 2]
    visible = (mask > 0) & (mask < 200) & (nocs.sum(2) > 0) & (depth > 0)
    w, x, y, z = ann["pose_quaternion_wxyz"]
    rt = np.eye(4)
    rt[:3, :3] = Rotation.from_quat([x, y, z, w]).as_matrix()
    rt[:3, 3] = np.asarray(ann["location_xyz"]) * 1000
    rt = rt @ np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, obj["height"] * 1000 / 2], [0, 0, 0, 1]])
    rx = np.eye(4)
    rx[1:3, 1:3] = [[0, 1], [-1, 0]]  # Rx(-90 deg)
    rt = rx @ rt
    diag = 1000 * math.sqrt(obj["width"] ** 2 + obj["height"] ** 2 + obj["depth"] ** 2)
    rows, cols = np.nonzero(visible)
    metric = (nocs[rows, cols].astype(np.float64) / 255.0 - 0.5) * diag
    annotated = metric @ rt[:3, :3].T + rt[:3, 3]
    k = CHOC_INTRINSICS
    zz = depth[rows, cols].astype(np.float64)
    pts = np.stack([(cols - k.cx) / k.fx * zz, -(rows - k.cy) / k.fy * zz, -zz], axis=1)  # toolkit: pixel corner grid
    return annotated, pts, visible


def test_nocs_for_every_frame_in_chocs_encoding_and_frame(root):
    out, run = root
    assert list_indices(out, "nocs") == [int(r.index) for r in run.result.records]
    for r in run.result.records:
        nocs = cv2.imread(str(frame_path(out, "nocs", r.index)), cv2.IMREAD_UNCHANGED)
        assert nocs.shape == (480, 640, 3) and nocs.dtype == np.uint8
        amodal = cv2.imread(str(frame_path(out, "amodal", r.index)), -1) > 0
        assert not nocs[~amodal].any()  # background 0 (and no NOCS on the arm)
        assert (nocs[amodal].sum(1) > 0).all()  # the object alone, behind the hand too (amodal, like CHOC)
        annotated, depth_pts, _ = _toolkit_points(out, r.index)
        dist = np.linalg.norm(annotated - depth_pts, axis=1)
        # depth is rounded to 1 mm and NOCS to diagonal/255; the toolkit's back-projection uses pixel corners
        assert np.median(dist) < 2.0, (r.index, np.median(dist))


def test_nocs_of_a_stand_in_cup_match_chocs_on_the_real_frame():
    """CHOC's NOCS for frame 000251 (object 29, grasp 0) against ours for the bundled cup of CHOC's size at the
    same pose: per channel within a few steps where both cover the pixel; without the grasp alignment angle
    (the wrong frame) x and y are far off, so the comparison can tell the frames apart."""
    from chocaff.choc.poses import camera_from_object, nocs_matrix, read_annotation
    from chocaff.mesh.usd_io import read_labelled_usd
    from chocaff.render.choc_root import object_dims
    from renderers.label_renderer import LabelRenderer, RenderItem

    folder = SAMPLE / "mixed-reality"
    a = read_annotation(folder / "annotations" / "b_000001_001000" / "000251.json")
    real = cv2.imread(str(folder / "nocs" / "b_000001_001000" / "000251.png"))[:, :, ::-1].astype(np.int16)
    mask = cv2.imread(str(folder / "mask" / "b_000001_001000" / "000251.png"), -1)
    lm = read_labelled_usd(cad_labels_dir() / "0029_cup_3.usdc")
    dims = object_dims(lm.mesh)
    cam = camera_from_object(a, convention="opengl")
    with LabelRenderer(CHOC_INTRINSICS, platform="auto") as r:
        res = r.render([RenderItem("cup", lm, cam, nocs_from_mesh=nocs_matrix(a, dims))], outputs=("labels", "nocs"))
        wrong = r.render([RenderItem("cup", lm, cam, nocs_from_mesh=nocs_matrix(a, dims, alignment="none"))],
                         outputs=("labels", "nocs"))
    ours = nocs_u8(res.nocs, res.labels > 0).astype(np.int16)
    both = (mask == 100) & (res.labels > 0)
    assert both.sum() > 0.9 * (mask == 100).sum()
    err = np.abs(ours[both] - real[both])
    med, p90 = np.median(err, axis=0), np.percentile(err, 90, axis=0)
    assert (med <= 1).all() and (p90 <= 5).all(), (med, p90)  # measured: median 0/1/1, p90 1/4/2 (of 255)
    err_wrong = np.abs(nocs_u8(wrong.nocs, wrong.labels > 0).astype(np.int16)[both] - real[both])
    assert np.median(err_wrong[:, :2], axis=0).max() > 10


def test_extra_is_complete_as_choc_ships_it(root):
    out, run = root
    extra = out / "mixed-reality" / "extra"
    table = json.loads((extra / "object_models" / "object_datastructure.json").read_text())
    assert [c["name"] for c in table["categories"]] == ["box", "nonstem", "stem"]
    for oid in OBJECT_IDS:
        row = table["objects"][oid]
        assert row["id"] == oid
        for key in ("category", "name", "shapenet_name", "width", "height", "depth", "texture_space_variable",
                    "scales"):
            assert key in row, key
        mesh = trimesh.load(extra / "object_models" / row["file"], force="mesh", process=False)
        assert row["file"] == f"meshes/{row['shapenet_name']}.glb"
        ext = mesh.bounds[1] - mesh.bounds[0]
        assert (row["width"], row["depth"], row["height"]) == pytest.approx(tuple(ext), abs=1e-6)
        assert mesh.bounds[0][2] == pytest.approx(0.0, abs=1e-6)  # origin at the bottom, z up
    # average training scale factor: mean space diagonal (mm) of the category's training objects (0 and 29 here)
    for cat, oid in ((0, 0), (1, 29)):
        r = table["objects"][oid]
        want = 1000 * math.sqrt(r["width"] ** 2 + r["height"] ** 2 + r["depth"] ** 2)
        assert table["categories"][cat]["average_train_scale_factor"] == pytest.approx(want, abs=1e-3)
    assert table["categories"][2]["average_train_scale_factor"] is None  # no stem in this run
    grasps = json.loads((extra / "grasps" / "grasp_datastructure.json").read_text())["grasps"]
    g2o = json.loads((extra / "grasps" / "graspId_2_objectId.json").read_text())
    assert grasps and {r["object_id"] for r in grasps} == set(OBJECT_IDS)
    assert g2o == {str(r["id"]): r["object_id"] for r in grasps}
    for r in grasps:
        assert (extra / "grasps" / r["file"]).is_file()
    used = {r.grasp_id for r in run.result.records if r.grasp_id is not None}
    assert used and used <= {r["id"] for r in grasps}


def test_affordance_folder_as_the_choc_aff_release(root):
    out, run = root
    for r in run.result.records:
        p = out / "mixed-reality" / "affordance" / batch_folder(r.index) / f"{r.index}.png"
        assert p.read_bytes() == (out / r.files["affordance"]).read_bytes()
