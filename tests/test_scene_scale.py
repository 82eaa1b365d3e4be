"""Scenes at the right scale: background placement geometry, the table and tablecloth on the support plane, the
describe-background command, and apparent object size against the pinhole projection of the placed pose
(oracle: the label renderer's rasterised mask vs the projection formula, and ray-plane intersection)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import trimesh
from PIL import Image

from chocaff.core.assets import backgrounds_dir
from chocaff.core.camera import CHOC_INTRINSICS as K
from chocaff.core.errors import ChocaffError
from chocaff.scene import tablecloth, tables
from chocaff.scene.backgrounds import horizon_row, read_backgrounds, pitch_from_horizon
from chocaff.scene.sampler import ObjectGeometry, SamplerConfig, plane_normal, sample_table_pose

BUNDLED = backgrounds_dir()


def test_room_views_carry_their_geometry_and_licence():
    every = read_backgrounds(BUNDLED)
    assert len(every) >= 24  # the default set: at least 24, at least 8 indoor rooms or tables
    bgs = [b for b in every if b.file.suffix == ".jpg"]  # the HDRI views: 28 of rooms, 11 looking down at the table
    assert len(bgs) == 39
    assert sum(b.scene == "indoor" for b in bgs) >= 8
    for b in bgs:
        data = json.loads(b.file.with_suffix(".json").read_text())
        assert data["licence"] == "CC0-1.0" and "polyhaven.com" in data["source"]
        assert b.surface == "virtual" and b.plane_from_json
        assert 0.3 <= b.camera_height_m <= 0.65  # table-to-chest height above the table top
        assert data["horizon_row"] == pytest.approx(horizon_row(b.camera_pitch_deg, K.fy, K.cy), abs=0.01)
        assert data["view"]["pitch_deg"] == b.camera_pitch_deg  # rendered with the pitch it declares


def test_horizon_and_pitch_are_inverse():
    for pitch in (-5.0, 0.0, 12.5, 40.0):
        assert pitch_from_horizon(horizon_row(pitch, K.fy, K.cy), K.fy, K.cy) == pytest.approx(pitch, abs=1e-9)
    assert horizon_row(0.0, K.fy, K.cy) == K.cy


def test_tablecloth_lies_on_the_plane_and_is_reproducible():
    photo = np.full((K.height, K.width, 3), 90, np.uint8)
    draw = tablecloth.draw_tablecloth(np.random.default_rng(5))
    assert draw == tablecloth.draw_tablecloth(np.random.default_rng(5))
    h, pitch = 0.45, 20.0
    out = tablecloth.paint_tablecloth(photo, draw, K, h, pitch)
    assert np.array_equal(out, tablecloth.paint_tablecloth(photo, draw, K, h, pitch))
    changed = np.any(out != photo, axis=2)
    # nothing at or above the horizon; the far edge straight ahead where the ray-plane geometry puts it
    assert not changed[: int(horizon_row(pitch, K.fy, K.cy)) + 1].any()
    col = changed[:, K.width // 2]
    edge = tablecloth.far_edge_row(draw, K, h, pitch) * K.height
    assert abs(np.argmax(col) - edge) <= 1.5
    assert col[int(edge) + 2:].all()


def test_table_top_object_has_the_apparent_size_of_its_distance():
    from chocaff.choc.poses import camera_from_object, project_points
    from renderers.label_renderer import LabelRenderer, RenderItem

    box = trimesh.creation.box(extents=(0.08, 0.06, 0.15))
    box.apply_translation((0, 0, 0.075))  # origin at the bottom centre, like the library
    geom = ObjectGeometry.from_mesh(7, box)
    h, pitch = 0.45, 18.0
    n = plane_normal(pitch)
    with LabelRenderer(K) as lr:
        for seed in range(3):
            plan = sample_table_pose(np.random.default_rng(seed), geom, background="x.png", camera_height_m=h,
                                     camera_pitch_deg=pitch, intrinsics=K, config=SamplerConfig(), rows=(0.5, 1.0))
            a = plan.annotation
            base = np.asarray(a.location_xyz)
            # the base stands on the plane at the distance its pixel ray meets it
            ray = base / np.linalg.norm(base)
            assert np.linalg.norm(base) == pytest.approx(-h / float(ray @ n), rel=1e-9)
            cam = camera_from_object(a, convention="opengl")
            mask = lr.render([RenderItem("box", box, cam, 1, 1)]).instance == 1
            ys, xs = np.nonzero(mask)
            corners = trimesh.bounds.corners(box.bounds)
            uv = project_points(corners @ cam[:3, :3].T + cam[:3, 3], K.matrix(), "opengl")
            assert xs.min() == pytest.approx(uv[:, 0].min(), abs=1.5) and xs.max() + 1 == pytest.approx(uv[:, 0].max(), abs=1.5)
            assert ys.min() == pytest.approx(uv[:, 1].min(), abs=1.5) and ys.max() + 1 == pytest.approx(uv[:, 1].max(), abs=1.5)
            # and that size follows 1/distance: height in pixels ~ f * 0.15 m / depth of the box centre
            depth = -(cam[:3, :3] @ np.array([0, 0, 0.075]) + cam[:3, 3])[2]
            assert (ys.max() - ys.min() + 1) == pytest.approx(K.fy * 0.15 / depth, rel=0.25)


def test_describe_background_writes_a_loadable_plane_and_a_preview(tmp_path):
    from typer.testing import CliRunner

    from chocaff.cli import app

    photo = tmp_path / "kitchen.jpg"
    Image.new("RGB", (800, 600), (120, 110, 100)).save(photo)
    (tmp_path / "kitchen.json").write_text(json.dumps({"licence": "mine", "source": "my phone"}))
    res = CliRunner().invoke(app, ["describe-background", str(photo), "--camera-height", "0.4", "--horizon", "100",
                                   "--rows", "0.4,1.0", "--preview", str(tmp_path / "out" / "p.png")])
    assert res.exit_code == 0, res.output
    (bg,) = read_backgrounds(tmp_path)
    assert bg.licence == "mine" and bg.camera_height_m == 0.4 and bg.support_rows == (0.4, 1.0)
    assert horizon_row(bg.camera_pitch_deg, K.fy, K.cy) == pytest.approx(100.0, abs=0.01)
    prev = np.asarray(Image.open(tmp_path / "out" / "p.png"))
    assert prev.shape == (480, 640, 3)
    band = prev[99:102].astype(int)
    yellow = (band[..., 0] - band[..., 2] > 60) & (band[..., 1] - band[..., 2] > 40)
    assert yellow.any(axis=0).sum() > 600  # the horizon line across the image, where it was given
    red = (prev[..., 0] > 200) & (prev[..., 1] < 90)
    assert red.any() and np.nonzero(red)[0].min() > 100  # the cube stands below the horizon
    bad = CliRunner().invoke(app, ["describe-background", str(photo), "--camera-height", "9", "--pitch", "10"])
    assert bad.exit_code != 0 and "camera_height_m" in str(bad.exception or bad.output)


def test_describe_refuses_a_cube_above_the_horizon():
    from chocaff.scene.describe import cube_on_plane

    with pytest.raises(ChocaffError):
        cube_on_plane(K, 0.5, 10.0, (320.0, 10.0), 0.1)
    corners = cube_on_plane(K, 0.5, 10.0, (320.0, 400.0), 0.1)
    heights = corners @ plane_normal(10.0) + 0.5
    assert heights.min() == pytest.approx(0.0, abs=1e-12) and heights.max() == pytest.approx(0.1)
    assert math.isclose(np.ptp(corners @ np.array([1.0, 0, 0])), 0.1)


def test_room_frames_get_a_recorded_table_that_stays_background(tmp_path):
    from chocaff.render.config import RenderConfig, RunOptions
    from chocaff.render.new import run_new_full

    bg = sorted(p.name for p in BUNDLED.glob("*.jpg"))[0]
    cfg = RenderConfig(backgrounds=BUNDLED, background_names=(bg,), object_ids=(0,),
                       frames_per_pair=2, table_top_fraction=0.5, protocol="choc_aff")
    run = run_new_full(cfg, RunOptions(out=tmp_path / "d", workers=1, progress=False, contact_sheet=False))
    rows = [json.loads(line) for p in (tmp_path / "d").glob("*/manifest.jsonl") for line in p.read_text().splitlines()]
    assert len(rows) == 2 and not run.result.failures
    for r in rows:
        table = r["extra"]["table"]
        assert table["kind"] in tables.TABLE_KINDS and table["tile_m"] > 0  # no strong pattern by default
        label = np.asarray(Image.open(tmp_path / "d" / r["files"]["label"]))
        amodal = np.asarray(Image.open(tmp_path / "d" / r["files"]["amodal"]))
        # the table is painted into the photo only: every non-object, non-arm pixel stays background
        assert set(np.unique(label[(amodal == 0) & (label != 3)])) <= {0}
