"""Bundled background photos and the loader's rules for a user's folder."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from chocaff.core.assets import backgrounds_dir
from chocaff.scene.backgrounds import (DEFAULT_CAMERA_HEIGHT_M, DEFAULT_CAMERA_PITCH_DEG, bundled_backgrounds, fit_image,
                                 read_backgrounds)
from chocaff.core.errors import ChocaffError

PHOTOS = Path(__file__).parent / "data" / "backgrounds"


def test_bundled_backgrounds_are_table_scenes_free_640x480_with_plane_json():
    every = bundled_backgrounds()
    assert len(every) == 39  # 28 room views, then 11 views looking down at the table (tests/test_scene_scale.py)
    assert [b.name for b in every] == [f"{i:06d}.jpg" for i in range(9, 48)]
    attribution = (backgrounds_dir() / "ATTRIBUTION.md").read_text()
    for b in every:
        assert b.size == (640, 480), b.name
        assert b.licence == "CC0-1.0" and b.author and "Poly Haven" in b.source, b.name
        assert b.name in attribution
        # scenes where containers are handled: every frame lays a table on the plane, at table-to-chest height
        assert b.plane_from_json and b.surface == "virtual" and 0.35 <= b.camera_height_m <= 0.6, b.name
    # the table views look down at the table as CHOC's camera does
    assert all(b.camera_pitch_deg >= 28 for b in every[28:]) and all(b.camera_pitch_deg <= 25 for b in every[:28])


def test_the_scikit_image_test_photos_are_test_data_only():
    photos = read_backgrounds(PHOTOS)
    assert {b.name for b in photos} >= {f"{i:06d}.png" for i in range(9)}
    assert not any(b.source and "skimage" in b.source for b in bundled_backgrounds())
    for b in photos:
        if b.name.endswith(".png"):
            assert b.source and "skimage" in b.source and b.plane_from_json
            img = b.read()
            assert img.shape == (480, 640, 3) and img.std() > 10  # a real photo, not a flat fill
    # photos that show no table get a table on their plane; the rest show their own surface
    assert {b.name for b in photos if b.surface == "virtual" and b.name.endswith(".png")} == {
        "000001.png", "000002.png", "000003.png"}


def test_fit_crops_to_aspect_instead_of_stretching():
    # 800x400 (2:1): the 4:3 window is the central 533 columns; a circle must stay round.
    img = np.zeros((400, 800, 3), np.uint8)
    yy, xx = np.mgrid[:400, :800]
    img[(yy - 200) ** 2 + (xx - 400) ** 2 < 100 ** 2] = 255
    out = fit_image(img, (640, 480))
    assert out.shape == (480, 640, 3)
    ys, xs = np.nonzero(out[:, :, 0] > 127)
    h, w = ys.max() - ys.min(), xs.max() - xs.min()
    assert abs(h - w) <= 3 and abs(h - 240) <= 4  # scale 1.2, round


def test_user_folder_json_optional_and_wrong_size_rule(tmp_path):
    Image.new("RGB", (640, 480), (10, 120, 30)).save(tmp_path / "a.png")
    Image.new("RGB", (1024, 768), (200, 20, 30)).save(tmp_path / "b.jpg")
    (tmp_path / "a.json").write_text(json.dumps({"support_plane": {"camera_height_m": 0.8, "camera_pitch_deg": 30},
                                                 "licence": "CC0-1.0"}))
    (tmp_path / "notes.txt").write_text("ignored")
    a, b = read_backgrounds(tmp_path)
    assert (a.name, a.camera_height_m, a.camera_pitch_deg, a.plane_from_json) == ("a.png", 0.8, 30.0, True)
    assert (b.camera_height_m, b.camera_pitch_deg, b.plane_from_json) == (DEFAULT_CAMERA_HEIGHT_M,
                                                                         DEFAULT_CAMERA_PITCH_DEG, False)
    assert b.size == (1024, 768) and b.read().shape == (480, 640, 3)
    with pytest.raises(ChocaffError, match=r"b\.jpg: wrong background size 1024x768"):
        read_backgrounds(tmp_path, on_wrong_size="error")


def test_errors_name_the_file(tmp_path):
    with pytest.raises(ChocaffError, match="background folder not found"):
        read_backgrounds(tmp_path / "missing")
    with pytest.raises(ChocaffError, match="no background photos"):
        read_backgrounds(tmp_path)
    (tmp_path / "000000.png").write_bytes(b"\x89PNG\r\n\x1a\n not really")
    with pytest.raises(ChocaffError, match=r"000000\.png: cannot read background photo"):
        read_backgrounds(tmp_path)
    Image.new("RGB", (640, 480)).save(tmp_path / "000000.png")
    (tmp_path / "000000.json").write_text("{broken")
    with pytest.raises(ChocaffError, match=r"000000\.json: malformed background JSON"):
        read_backgrounds(tmp_path)
    (tmp_path / "000000.json").write_text(json.dumps({"camera_height_m": 50}))
    with pytest.raises(ChocaffError, match=r"000000\.json: camera_height_m 50"):
        read_backgrounds(tmp_path)
    (tmp_path / "000000.json").write_text(json.dumps({"support_plane": {"rows": [0.9, 0.2]}}))
    with pytest.raises(ChocaffError, match=r"000000\.json: support_plane rows"):
        read_backgrounds(tmp_path)
    (tmp_path / "000000.json").write_text(json.dumps({"support_plane": {"rows": [0.7, 1.0]}}))
    assert read_backgrounds(tmp_path)[0].support_rows == (0.7, 1.0)


def test_a_bad_environment_key_is_one_line_naming_the_json(tmp_path):
    Image.new("RGB", (640, 480), (10, 120, 30)).save(tmp_path / "a.png")
    (tmp_path / "a.json").write_text(json.dumps({"environment": {"hdri": "x"}}))
    with pytest.raises(ChocaffError, match="a.json.*environment must be"):
        read_backgrounds(tmp_path)
    (tmp_path / "a.json").write_text(json.dumps({"environment": {"hdri": "pmndrs-lab", "yaw_deg": 30}}))
    assert read_backgrounds(tmp_path)[0].environment == ("pmndrs-lab", 30.0)
