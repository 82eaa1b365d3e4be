"""The arm's per-frame look (chocaff.scene.skin): skin tones light to dark, texture, sleeves and cuffs.

Oracles: a cylinder whose distance from the wrist is its x coordinate (analytic), known cloth and skin
albedos rendered under white light (the pixels' hue), and the same frames rendered with sleeves on and off
and with the old flat tone (labels, mask, depth, amodal and NOCS bytes; where the RGB changes).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from chocaff.core.camera import Intrinsics
from chocaff.core.images import read_image
from chocaff.render.config import RenderConfig, RunOptions
from chocaff.render.new import run_new_full
from chocaff.scene import skin as S
from chocaff.scene.look import Look

SMALL = Intrinsics(fx=302.7, fy=302.25, cx=160.0, cy=120.0, width=320, height=240)


def _luma(rgb: np.ndarray) -> np.ndarray:
    return rgb.astype(np.float64) @ np.array([0.2126, 0.7152, 0.0722])


def test_draws_are_reproducible_vary_per_frame_and_span_light_to_dark():
    a = [S.draw_skin(S.skin_rng(7, i)) for i in range(40)]
    assert a == [S.draw_skin(S.skin_rng(7, i)) for i in range(40)]
    lum = np.array([np.array(d.tone_srgb) @ [0.2126, 0.7152, 0.0722] for d in a])
    assert lum.min() < 0.3 and lum.max() > 0.65  # dark and light skin both occur
    assert len({d.seed for d in a}) == 40
    worn = [d for d in a if d.sleeve is not None]
    assert 8 <= len(worn) <= 32 and any(d.sleeve.cuff_m > 0 for d in worn) and any(d.sleeve.cuff_m == 0 for d in worn)
    off = [S.draw_skin(S.skin_rng(7, i), sleeves=False) for i in range(40)]
    for d, o in zip(a, off):  # sleeves off drops the sleeve and changes no other draw
        assert o.sleeve is None and dataclasses.replace(d, sleeve=None, sleeve_note=o.sleeve_note) == o
        assert (o.sleeve_note == "sleeves off") == (d.sleeve is not None)
    assert json.loads(json.dumps(worn[0].to_json()))["sleeve"]["cut_m"] == worn[0].sleeve.cut_m


def _arm_cylinder() -> trimesh.Trimesh:
    """A 0.4 m arm along x from -0.1 (the hand side) to 0.3, radius 3 cm."""
    m = trimesh.creation.cylinder(radius=0.03, height=0.4, sections=48)
    m = m.subdivide().subdivide()
    m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    m.apply_translation([0.1, 0.0, 0.0])
    return m


def test_wrist_distance_and_sleeve_faces_follow_the_forearm():
    m = _arm_cylinder()
    d = S.wrist_distance(m.vertices, (2.0, 0.0, 0.0), 0.3)  # forearm +x; the far end 0.3 m from the wrist
    assert np.allclose(d, m.vertices[:, 0], atol=1e-9)
    draw = dataclasses.replace(S.draw_skin(S.skin_rng(1, 1)),
                               sleeve=S.SleeveDraw(0.05, "stripes", ((0.2, 0.5, 0.3),), 0.08, 0.02, (0.9, 0.9, 0.9), 3))
    look = S.arm_look(S.arm_geometry(m.vertices, m.faces, d), draw)
    centre = m.vertices[m.faces].mean(axis=1)[:, 0]
    assert (look.face_group[centre < 0.05] == S.GROUP_SKIN).all()
    assert (look.face_group[(centre >= 0.05) & (centre < 0.07)] == S.GROUP_CUFF).all()
    assert (look.face_group[centre >= 0.07] == S.GROUP_SLEEVE).all()
    assert look.corner_colour.shape == (len(m.faces), 3, 3) and look.corner_uv.shape == (len(m.faces), 3, 2)
    assert len(look.textures) == len(look.roughness) == 3  # skin, sleeve, cuff
    no_axis = S.arm_look(S.arm_geometry(m.vertices, m.faces), draw)  # forearm unknown: skin only
    assert (no_axis.face_group == 0).all() and len(no_axis.textures) == 1
    # the skin's colour is continuous: each vertex gets one colour in every face it belongs to
    skin = look.face_group == 0
    per_vertex = {}
    for f, cols in zip(m.faces[skin], look.corner_colour[skin]):
        for v, c in zip(f, cols):
            assert np.allclose(per_vertex.setdefault(int(v), c), c)


def test_rendered_sleeve_takes_the_cloth_colour_and_skin_the_skin_tone():
    """Under white light, the sleeve half of a cylinder seen side-on has the cloth's hue, the other half the
    skin's (a blue cloth and a light skin tone: their red/blue balance is opposite)."""
    from chocaff.scene.materials import rgb_item
    from renderers.rgb_renderer import RgbRenderer
    from renderers.types import Lighting, LightSpec

    m = _arm_cylinder()
    d = S.wrist_distance(m.vertices, (1.0, 0.0, 0.0), 0.3)
    blue = (0.15, 0.3, 0.65)
    draw = dataclasses.replace(S.draw_skin(S.skin_rng(2, 2)), tone_t=0.1, tone_srgb=(0.85, 0.66, 0.55),
                               sleeve=S.SleeveDraw(0.1, "plain", (blue,), 0.08, 0.0, blue, 5))
    look = S.arm_look(S.arm_geometry(m.vertices, m.faces, d), draw)
    pose = np.eye(4)
    pose[:3, 3] = (-0.1, 0.0, -0.45)  # the arm's x = 0.1 (where the sleeve starts) on the optical axis
    white = LightSpec((0.0, 0.0, -1.0), (1.0, 1.0, 1.0), 2.5)
    lighting = Lighting(white, LightSpec((0.3, -0.5, -0.8), (1.0, 1.0, 1.0), 0.8), 0.4, 6500.0)
    with RgbRenderer(SMALL) as r:
        rgba = r.render([rgb_item("arm", m, pose, skin_tone=(0.5, 0.5, 0.5), appearance=look.arrays())], lighting)
    rgb = rgba[:, :, :3].astype(np.float64)
    cover = rgba[:, :, 3] == 255
    u = np.arange(SMALL.width)[None, :].repeat(SMALL.height, 0)
    x_at = (u - SMALL.cx) * 0.42 / SMALL.fx + 0.1  # the arm's x at each column (its front at 0.42 m)
    sleeve = cover & (x_at > 0.13)
    skin = cover & (x_at < 0.07) & (x_at > -0.08)
    assert sleeve.sum() > 300 and skin.sum() > 300
    s_mean, k_mean = rgb[sleeve].mean(axis=0), rgb[skin].mean(axis=0)
    assert s_mean[2] > 1.3 * s_mean[0]  # blue cloth
    assert k_mean[0] > 1.2 * k_mean[2]  # skin: more red than blue


def _config(**kw) -> RenderConfig:
    return RenderConfig(seed=5, frames_per_pair=2, table_top_fraction=0.0, object_ids=(1, 0, 3), intrinsics=SMALL,
                        limit=4, randomise=False, tablecloth=False, distractors=False, second_hand=False,
                        look=Look.from_options("environment", True, "none"), **kw)


def _options(out: Path) -> RunOptions:
    return RunOptions(out=out, workers=1, progress=False, contact_sheet=False, resume=False)


@pytest.fixture(scope="module")
def three_runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("skin")
    runs = {name: run_new_full(_config(**kw), _options(root / name))
            for name, kw in (("sleeves", {}), ("bare", {"sleeves": False}), ("flat", {"arm_look": False}))}
    return root, runs


def _rows(run) -> dict:
    return {r.index: r for r in run.result.records}


def test_labels_identical_with_and_without_sleeves_and_texture(three_runs):
    root, runs = three_runs
    rows = {k: _rows(v) for k, v in runs.items()}
    assert all(not v.result.failures for v in runs.values())
    assert sorted(rows["sleeves"]) == sorted(rows["bare"]) == sorted(rows["flat"]) and len(rows["sleeves"]) == 4
    for idx, r in rows["sleeves"].items():
        for other in ("bare", "flat"):
            o = rows[other][idx]
            for kind in ("label", "mask", "depth", "amodal", "affordance"):
                assert r.sha256[kind] == o.sha256[kind], (idx, kind, other)
            for kind in ("nocs", "annotations"):
                rel = r.extra["choc_files"][kind]
                assert (root / "sleeves" / rel).read_bytes() == (root / other / rel).read_bytes()
        assert r.extra["skin"]["tone_t"] == rows["bare"][idx].extra["skin"]["tone_t"]  # recorded, same draw
        assert "skin" not in rows["flat"][idx].extra
    worn = [i for i, r in rows["sleeves"].items() if r.extra["skin"]["sleeve"] is not None]
    assert worn and all(rows["bare"][i].extra["skin"]["sleeve_note"] == "sleeves off" for i in worn)
    # the run's config (dataset card) records the switch
    assert json.loads((root / "bare" / "dataset.json").read_text())["config"]["sleeves"] is False


def _rgb(root: Path, name: str, r) -> np.ndarray:
    return read_image(root / name / r.files["rgb"], mode="rgb")


def test_arm_pixels_are_textured_and_sleeves_change_only_the_sleeve(three_runs):
    import cv2

    root, runs = three_runs
    rows = {k: _rows(v) for k, v in runs.items()}
    detail = {"bare": [], "flat": []}  # the same frames with the skin texture (no sleeve) and with the flat tone
    shown = []
    for idx, r in rows["sleeves"].items():
        lab = read_image(root / "sleeves" / r.files["label"], mode="label")
        arm = cv2.erode((lab == 3).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
        measured = detail if arm.sum() >= 1000 else {}  # a fingertip at the border shows only its edges
        for name in measured:
            lum = _luma(_rgb(root, name, rows[name][idx]))
            fine = lum - cv2.GaussianBlur(lum, (0, 0), 2.0)  # detail finer than the shading
            detail[name].append(float(np.median(np.abs(fine[arm]))) / max(float(lum[arm].mean()), 1.0))
        a, b = _rgb(root, "sleeves", r), _rgb(root, "bare", rows["bare"][idx])
        diff = np.abs(a.astype(int) - b.astype(int)).max(axis=2) > 0
        if r.extra["skin"]["sleeve"] is None:
            assert not diff.any(), idx  # no sleeve drawn: the same RGB
        else:  # only the arm changes (and its anti-aliased rim); the sleeve may lie out of view
            near_arm = cv2.dilate((lab == 3).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
            assert not diff[~near_arm].any(), idx
            shown.append(diff[lab == 3].mean())
    assert shown and max(shown) > 0.1, shown  # some sleeve is in view
    bare, flat = np.array(detail["bare"]), np.array(detail["flat"])
    assert len(bare) >= 2
    # same frames, same light: a flat tone has ratio 1 (measured: 1.6 .. 7, pooled 2 .. 2.4)
    assert (bare > 1.3 * flat).all() and bare.sum() > 1.8 * flat.sum(), detail
