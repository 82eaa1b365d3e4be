"""Camera effects: RGB only (labels byte-identical with effects on and off), noise matched to the photo."""

from __future__ import annotations

import math

import cv2
import numpy as np

from chocaff.scene.camera_effects import (CameraEffects, blur_layer, defocus_sigma, draw_camera, jpeg_roundtrip,
                                          match_grain, vignette)


def grain(rgb: np.ndarray, region: np.ndarray) -> float:
    """The oracle: median |grey - Gaussian(1.5 px)| inside the region less 3 px over the ring 3-15 px outside it."""
    g = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)
    res = np.abs(g - cv2.GaussianBlur(g, (0, 0), 1.5))
    inside = cv2.erode(region.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7))) > 0
    dist = cv2.distanceTransform((~region).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return float(np.median(res[inside]) / np.median(res[(dist > 3) & (dist <= 15)]))


def _layer(region: np.ndarray, rgb) -> np.ndarray:
    rgba = np.zeros(region.shape + (4,), np.uint8)
    rgba[region, :3] = rgb
    rgba[region, 3] = 255
    return rgba


def _noisy_photo_with_clean_square(sigma: float = 6.0):
    rng = np.random.default_rng(3)
    photo = np.clip(np.rint(120 + rng.normal(0, sigma, (120, 160, 1)) + np.zeros(3)), 0, 255).astype(np.uint8)
    region = np.zeros((120, 160), bool)
    region[40:80, 50:110] = True
    photo[region] = (90, 140, 60)  # a rendered, perfectly clean patch
    return photo, region


def test_a_clean_render_gets_the_grain_of_what_surrounds_each_part():
    # two parts: one over a grainy photo, one over a smooth one; each must match its own surroundings
    rng = np.random.default_rng(3)
    photo = np.full((120, 240, 3), 120, np.uint8)
    photo[:, :120] = np.clip(np.rint(120 + rng.normal(0, 8, (120, 120, 1))), 0, 255).astype(np.uint8)
    photo[:, 120:] = np.clip(np.rint(120 + rng.normal(0, 2, (120, 120, 1))), 0, 255).astype(np.uint8)
    a, b = np.zeros((120, 240), bool), np.zeros((120, 240), bool)
    a[35:85, 30:90], b[35:85, 150:210] = True, True
    rgba = _layer(a | b, (90, 140, 60))  # perfectly clean
    instance = (a * 1 + b * 3).astype(np.uint8)
    from chocaff.scene.composite import alpha_composite

    assert grain(alpha_composite(rgba, photo), a) < 0.1
    out, record = match_grain(rgba, photo, instance, seed=4)
    for region in (a, b):
        assert 1 / 1.25 < grain(out, region) < 1.25, grain(out, region)
    assert (out[~(a | b)] == photo[~(a | b)]).all()  # the photo itself is not touched
    assert len(record["grain"]) == 2 and all(p["noise_sigma"] > 0 for p in record["grain"])
    # the same draw again: the same bytes
    assert np.array_equal(match_grain(rgba, photo, instance, seed=4)[0], out)


def test_grain_is_matched_after_what_the_camera_does_to_the_frame():
    rng = np.random.default_rng(5)
    photo = np.clip(np.rint(120 + rng.normal(0, 6, (120, 160, 1)) + np.zeros(3)), 0, 255).astype(np.uint8)
    region = np.zeros((120, 160), bool)
    region[30:90, 40:120] = True
    rgba = _layer(region, (90, 140, 60))
    out, _ = match_grain(rgba, photo, region.astype(np.uint8), seed=1, finish=lambda x: jpeg_roundtrip(x, 70))
    assert 1 / 1.25 < grain(out, region) < 1.25  # measured after the JPEG that eats part of the noise


def test_draws_do_not_depend_on_which_effects_are_on():
    on = draw_camera(np.random.default_rng(5))
    off = draw_camera(np.random.default_rng(5), CameraEffects.off())
    assert on["noise_seed"] == off["noise_seed"] and on["motion_angle_deg"] == off["motion_angle_deg"]
    assert off["jpeg_quality"] == 0 and off["vignetting"] == 0.0 and off["motion_length_px"] == 0.0
    assert off["focus_ratio"] == 1.0 and not off["noise"]


def test_thin_lens_defocus():
    # focused on the object: sharp; a 4 mm pupil, fx 600 px, object at 0.6 m, focus at 1.2 m: CoC 2 px
    assert defocus_sigma(0.6, 1.0, 4.0, 600.0) == 0.0
    assert math.isclose(defocus_sigma(0.6, 2.0, 4.0, 600.0), 600 * 0.004 * 0.6 / (0.6 * 1.2) / 2.4)


def test_blur_keeps_the_covered_area_and_only_blurs_the_layer():
    rgba = np.zeros((60, 60, 4), np.uint8)
    rgba[20:40, 20:40] = (200, 50, 50, 255)
    out = blur_layer(rgba, 1.5, 4.0, 30.0)
    assert abs(out[:, :, 3].astype(float).sum() - rgba[:, :, 3].astype(float).sum()) < 0.02 * rgba[:, :, 3].sum()
    assert ((out[:, :, 3] > 0) & (out[:, :, 3] < 255)).sum() > 40  # soft edges now
    covered = out[:, :, 3] > 128
    assert np.abs(out[covered][:, :3].astype(int) - (200, 50, 50)).max() <= 1  # colour kept (premultiplied blur)


def test_vignetting_and_jpeg_are_deterministic():
    img = np.full((48, 64, 3), 200, np.uint8)
    v = vignette(img, 0.25)
    assert v[24, 32, 0] >= 199 and v[0, 0, 0] == int(np.rint(200 * 0.75))
    a, b = jpeg_roundtrip(cv2.GaussianBlur(v, (5, 5), 2), 80), jpeg_roundtrip(cv2.GaussianBlur(v, (5, 5), 2), 80)
    assert (a == b).all()


def test_a_render_more_detailed_than_a_soft_photo_is_softened():
    rng = np.random.default_rng(1)
    photo = cv2.GaussianBlur(rng.integers(0, 256, (120, 160, 3), dtype=np.uint8), (0, 0), 1.0)  # soft photo
    region = np.zeros((120, 160), bool)
    region[30:90, 40:120] = True
    rgba = _layer(region, 0)
    rgba[30:90, 40:120, :3] = rng.integers(0, 256, (60, 80, 3), dtype=np.uint8)  # crisp texture
    out, record = match_grain(rgba, photo, region.astype(np.uint8), seed=2)
    assert record["grain"][0]["soften_sigma_px"] > 0
    assert 1 / 1.25 < grain(out, region) < 1.25
    # over a grainy photo the same texture is left as it is
    grainy = rng.integers(0, 256, (120, 160, 3), dtype=np.uint8)
    same, rec = match_grain(rgba, grainy, region.astype(np.uint8), seed=2)
    assert rec["grain"][0]["soften_sigma_px"] == 0
