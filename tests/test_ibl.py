"""Image-based lighting (real offscreen GL): a white Lambertian sphere against the analytic irradiance.

Oracles: for radiance L(w) the irradiance at normal n is E(n) = integral L(w) max(n.w, 0) dw, so a
constant environment L gives E = pi L and a white Lambertian surface sends out E / pi = L everywhere; the
environment L(w) = a + b w_y gives E(n) = pi a + (2 pi / 3) b n_y. The sphere's normal per pixel comes from
intersecting the pixel's ray with the analytic sphere, not from the renderer.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
import trimesh

from chocaff.core.camera import Intrinsics
from renderers.ibl import (Ibl, directions, dominant_light, irradiance, prefilter_atlas, project_sh,
                           remove_directional, sh_basis, solid_angles)
from chocaff.scene.materials import rgb_item
from renderers.rgb_renderer import RgbRenderer

K = Intrinsics(fx=200.0, fy=200.0, cx=64.0, cy=64.0, width=128, height=128)
CENTRE = np.array([0.0, 0.0, -1.0])
RADIUS = 0.25
WHITE = {"kind": "plastic", "base_color": [1.0, 1.0, 1.0], "roughness": 1.0, "metallic": 0.0}


def srgb(linear: np.ndarray) -> np.ndarray:
    c = np.clip(linear, 0.0, 1.0)
    return 255.0 * np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


def sphere_normals() -> tuple[np.ndarray, np.ndarray]:
    """(H, W) pixels well inside the sphere's silhouette and the analytic normal at each pixel's hit."""
    ys, xs = np.mgrid[0:K.height, 0:K.width] + 0.5
    d = np.stack([(xs - K.cx) / K.fx, -(ys - K.cy) / K.fy, -np.ones_like(xs)], axis=-1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    b = d @ CENTRE
    disc = b * b - (CENTRE @ CENTRE - RADIUS ** 2)
    t = b - np.sqrt(np.maximum(disc, 0.0))
    n = (d * t[..., None] - CENTRE) / RADIUS
    inside = cv2.erode((disc > 0).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    return inside, n


@pytest.fixture(scope="module")
def sphere_render():
    mesh = trimesh.creation.icosphere(subdivisions=5, radius=RADIUS)
    pose = np.eye(4)
    pose[:3, 3] = CENTRE
    item = rgb_item("sphere", mesh, pose, WHITE)
    r = RgbRenderer(K)
    yield lambda ibl: r.render([item], ibl)
    r.close()


def test_sh_projection_quadrature_is_exact_for_low_orders():
    d = directions(64, 128)
    assert solid_angles(64, 128).sum() * 128 == pytest.approx(4 * math.pi, rel=1e-9)
    # orthonormal basis: the Gram matrix of the 9 functions under the map's quadrature is the identity
    basis = sh_basis(d).reshape(-1, 9)
    w = np.broadcast_to(solid_angles(64, 128), (64, 128)).reshape(-1)
    np.testing.assert_allclose((basis * w[:, None]).T @ basis, np.eye(9), atol=3e-3)


def test_white_lambertian_sphere_under_a_constant_environment_sends_out_the_radiance(sphere_render):
    radiance = np.array([0.5, 0.3, 0.2])
    env = np.broadcast_to(radiance, (32, 64, 3)).copy()
    rgba = sphere_render(Ibl(sh=project_sh(env), atlas=prefilter_atlas(env), atlas_key="constant"))
    inside, _ = sphere_normals()
    # specular on: what the split-sum lobe reflects the diffuse layer does not get, so white stays L
    err = np.abs(rgba[inside][:, :3].astype(float) - srgb(radiance))
    assert err.max() <= 1.0, err.max()
    assert (rgba[inside][:, 3] == 255).all()


def test_directional_gradient_environment_matches_the_analytic_irradiance(sphere_render):
    a, b = 0.4, 0.3
    env = (a + b * directions(64, 128)[..., 1:2]) * np.ones(3)
    rgba = sphere_render(Ibl(sh=project_sh(env), atlas=None, specular=False))
    inside, n = sphere_normals()
    expected = srgb((math.pi * a + 2 * math.pi / 3 * b * n[..., 1]) / math.pi)
    err = np.abs(rgba[..., 0].astype(float) - expected)[inside]
    assert err.max() <= 1.0, err.max()
    # and the gradient is there: the top of the sphere is clearly brighter than its bottom
    assert expected[inside].max() - expected[inside].min() > 60


def test_environment_rotation_turns_the_light(sphere_render):
    """Light from +x in the map, the map turned 90 degrees about y: the light comes from +z (the camera)."""
    env = (0.3 + 0.25 * directions(64, 128)[..., 0:1]) * np.ones(3)
    rot = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])  # env +x -> camera +z
    rgba = sphere_render(Ibl(sh=project_sh(env), atlas=None, specular=False, camera_from_env=rot))
    inside, n = sphere_normals()
    expected = srgb(0.3 + 2.0 / 3.0 * 0.25 * n[..., 2])
    assert np.abs(rgba[..., 0].astype(float) - expected)[inside].max() <= 1.0


def test_dominant_light_and_its_removal():
    d = np.array([0.3, 0.8, -0.52])
    d /= np.linalg.norm(d)
    c = np.array([2.0, 1.5, 1.0])
    sh = np.outer(sh_basis(d), c)  # SH of a directional light: c Y(d)
    sh[0] += 0.5  # plus a constant sky
    got_d, got_c = dominant_light(sh)
    np.testing.assert_allclose(got_d, d, atol=1e-6)
    np.testing.assert_allclose(got_c, c, rtol=1e-6)
    rest = remove_directional(sh, got_d, got_c)
    np.testing.assert_allclose(rest[1:], 0.0, atol=1e-9)
    # what is left is the constant sky: irradiance pi * 0.5 * Y00 in every direction
    np.testing.assert_allclose(irradiance(rest, np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])),
                               math.pi * 0.5 * 0.282095, rtol=1e-6)
