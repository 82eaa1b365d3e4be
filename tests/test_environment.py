"""Bundled HDRIs (provenance, readability) and the per-frame environment draw."""

from __future__ import annotations

import hashlib
import json
import shutil

import numpy as np
import pytest

from chocaff.core.errors import ChocaffError
from renderers.ibl import irradiance
from chocaff.scene.environment import (EnvironmentCache, camera_from_env, draw_environment_lighting, hdri_dir, read_hdris,
                                       photo_environment, photo_statistics)
from renderers.ibl import dominant_light, project_sh


def test_bundled_hdris_are_cc0_with_provenance_and_readable():
    hdris = read_hdris()
    assert len(hdris) == 26
    attribution = (hdri_dir() / "ATTRIBUTION.md").read_text()
    for h in hdris:
        meta = json.loads(h.file.with_suffix(".json").read_text())
        assert meta["licence"] == "CC0-1.0" and h.scene in ("indoor", "outdoor")
        assert meta["sha256"] == hashlib.sha256(h.file.read_bytes()).hexdigest()
        assert f"| {h.file.name} |" in attribution
    for h in (hdris[0], hdris[-1]):  # two sources, two formats (float32 1024x512, half 512x256)
        env = h.read()
        assert env.dtype == np.float32 and env.shape[1] == 2 * env.shape[0] and env.shape[2] == 3
        assert np.isfinite(env).all() and env.min() >= 0 and env.mean() > 0.01
    assert sum(h.scene == "indoor" for h in hdris) >= 9


def test_bad_hdri_json_is_one_line_naming_the_file(tmp_path):
    src = read_hdris()[0]
    shutil.copy(src.file, tmp_path / "x.exr")
    (tmp_path / "x.json").write_text(json.dumps({"scene": "indoor", "source": "here"}))
    with pytest.raises(ChocaffError, match="x.json.*missing licence"):
        read_hdris(tmp_path)
    (tmp_path / "x.json").write_text(json.dumps({"scene": "garden", "source": "here", "licence": "CC0-1.0"}))
    with pytest.raises(ChocaffError, match="scene must be"):
        read_hdris(tmp_path)
    (tmp_path / "x.json").write_text(json.dumps({"scene": "indoor", "source": "here", "licence": "CC0-1.0"}))
    (tmp_path / "x.exr").write_bytes(b"not an exr")
    with pytest.raises(ChocaffError, match="x.exr"):
        read_hdris(tmp_path)[0].read()


def test_the_photo_wrapped_around_lights_from_where_it_is_bright():
    photo = np.full((48, 64, 3), 30, np.uint8)
    photo[:, :20] = 250  # a window on the left
    d, colour = dominant_light(project_sh(photo_environment(photo)))
    assert d[0] < -0.5 and colour.min() > 0  # light comes from the left (camera x < 0)
    photo = np.full((48, 64, 3), 30, np.uint8)
    photo[:12] = 250  # a bright ceiling
    d, _ = dominant_light(project_sh(photo_environment(photo)))
    assert d[1] > 0.8


def test_camera_from_env_puts_the_map_up_along_world_up():
    for pitch in (0.0, 25.0, 60.0):
        up = camera_from_env(pitch, 73.0) @ np.array([0.0, 1.0, 0.0])
        p = np.radians(pitch)
        np.testing.assert_allclose(up, [0.0, np.cos(p), np.sin(p)], atol=1e-12)


def test_draw_is_deterministic_recorded_and_follows_the_photo_exposure():
    rng_photo = np.random.default_rng(0)
    photo = (rng_photo.uniform(0.2, 0.5, (48, 64, 1)) * np.array([255, 200, 150])).astype(np.uint8)
    cache = EnvironmentCache()
    draws = [draw_environment_lighting(np.random.default_rng(7), background_name="p.png", photo=photo, pitch_deg=20.0,
                           scene="indoor", cache=cache) for _ in range(2)]
    assert draws[0].to_json() == draws[1].to_json()
    many = [draw_environment_lighting(np.random.default_rng(s), background_name="p.png", photo=photo, pitch_deg=20.0,
                          scene="indoor", cache=cache) for s in range(12)]
    target = photo_statistics(photo)
    for fl in many:
        sh, _ = cache.frame_data(fl, photo)
        mean = sh[0] * 0.282095 * np.asarray(fl.gain)  # the lit map's mean radiance
        # what a surface facing the camera receives (irradiance / pi: the camera meters its subject)
        toward = np.asarray(fl.camera_from_env).T @ np.array([0.0, 0.0, 1.0])
        facing = irradiance(np.asarray(sh), toward) * np.asarray(fl.gain) / np.pi
        luma = np.array([0.2126, 0.7152, 0.0722])
        factor = float(facing @ luma) / float(mean @ luma)
        ratio = float(facing @ luma) / float(target @ luma)
        if 0.4 < factor < 2.5:  # CAMERA_METERING_RANGE not reached: the camera side gets exposure x the photo's
            assert 1.2 - 1e-3 <= ratio <= 2.2 + 1e-3, ratio  # exposure range of EnvironmentConfig
        j = fl.to_json()
        assert {"source", "name", "yaw_deg", "gain", "lights", "exposure", "sun_share"} <= j.keys()
        if fl.source == "hdri":
            assert next(h for h in cache.hdris if h.name == fl.name).scene == "indoor"
            # white balance: the lit map is warmer (red over blue) like the photo
            assert mean[0] > mean[2]
    assert {fl.source for fl in many} == {"hdri", "photo"}


def test_a_room_view_is_lit_by_its_own_panorama_at_the_turn_that_shows_it():
    """The bundled views name the HDRI they show and the yaw; own_share of their HDRI-lit frames take exactly that
    light. Oracle: the view's pixels against the panorama sampled through the frame's own camera_from_env (the
    map look-up every backend uses: u = atan2(x, -z), v = acos(y)) correlate as one image."""
    import math

    import cv2

    from chocaff.core.camera import CHOC_INTRINSICS as K
    from chocaff.scene.backgrounds import bundled_backgrounds
    from chocaff.scene.shadows import pixel_rays

    bg = next(b for b in bundled_backgrounds() if b.name == "000010.jpg")  # the hotel room, turned 140 degrees
    assert bg.environment == ("blender-interior", 140.0)
    photo = bg.read()
    cache = EnvironmentCache()
    draws = [draw_environment_lighting(np.random.default_rng(s), background_name=bg.name, photo=photo,
                                       pitch_deg=bg.camera_pitch_deg, scene=bg.scene, cache=cache,
                                       own=bg.environment) for s in range(40)]
    own = [d for d in draws if d.params["own_view"]]
    assert own and all(d.name == "blender-interior" and d.yaw_deg == 140.0 for d in own)
    hdri_lit = [d for d in draws if d.source == "hdri"]
    assert 0.5 < len(own) / len(hdri_lit) < 0.9  # own_share 0.7 of them
    assert not any(d.params["own_view"] for d in draws if d.source == "photo")
    pano = next(h for h in cache.hdris if h.name == "blender-interior").read()
    rays = pixel_rays(K)
    e = (rays / np.linalg.norm(rays, axis=-1, keepdims=True)) @ np.asarray(own[0].camera_from_env)
    h, w = pano.shape[:2]
    u = (np.arctan2(e[..., 0], -e[..., 2]) / (2 * math.pi) + 0.5) * w - 0.5
    v = np.arccos(np.clip(e[..., 1], -1, 1)) / math.pi * h - 0.5
    seen = cv2.remap(pano, u.astype(np.float32) % w, v.astype(np.float32), cv2.INTER_LINEAR)
    luma = np.array([0.2126, 0.7152, 0.0722])
    assert np.corrcoef(np.log(seen @ luma + 1e-3).ravel(), np.log(photo / 255.0 @ luma + 1e-3).ravel())[0, 1] > 0.9
    # without the own view the draws are those of before (no other draw moved)
    plain = draw_environment_lighting(np.random.default_rng(3), background_name=bg.name, photo=photo,
                                      pitch_deg=bg.camera_pitch_deg, scene=bg.scene, cache=cache)
    assert plain.params["own_view"] is False
