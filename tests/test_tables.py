"""Tables on a virtual support plane (chocaff.scene.tables): real materials by default, patterns only on request,
painted exactly on the plane, lit by the frame's light with the sheen of their finish; and the soft occlusion of
the environment round a standing object (chocaff.scene.shadows.plane_occlusion) against a ray caster."""

from __future__ import annotations

import colorsys
import math
from dataclasses import replace

import numpy as np
import pytest
import trimesh

from chocaff.core.camera import Intrinsics
from chocaff.core.colour import srgb_to_linear
from chocaff.scene import tables
from chocaff.scene.backgrounds import horizon_row
from chocaff.scene.shadows import Plane, pixel_rays, plane_occlusion

K = Intrinsics(fx=300.0, fy=300.0, cx=160.0, cy=120.0, width=320, height=240)
H, PITCH = 0.45, 25.0


def _light(e: float = 1.0, env: np.ndarray | None = None) -> tables.TableLight:
    return tables.TableLight(np.full(3, e), np.full(3, 0.6 * e), env, np.eye(3), np.ones(3), ())


def test_default_tables_are_real_materials_and_patterns_only_on_request():
    draws = [tables.draw_table(np.random.default_rng(s)) for s in range(300)]
    kinds = {d.kind for d in draws}
    assert kinds == set(tables.TABLE_KINDS)  # wood, laminate, stone, glass, cloth, patterned cloth; no "pattern"
    assert draws[7] == tables.draw_table(np.random.default_rng(7))  # reproducible
    for d in draws:  # the colours of real rooms: no saturated albedo
        for c in d.colours:
            assert colorsys.rgb_to_hsv(*c)[1] <= 0.65, (d.kind, c)  # walnut ~0.6; a red cloth 0.85
    strong = [tables.draw_table(np.random.default_rng(s), pattern_share=1.0) for s in range(20)]
    assert all(d.kind == "pattern" and d.cloth is not None for d in strong)
    # the share moves no other draw: where the table is, how thick, its finish and seed
    for a, b in zip(draws, strong):
        assert (a.near_m, a.far_m, a.thickness_m, a.roughness, a.seed) == (b.near_m, b.far_m, b.thickness_m,
                                                                            b.roughness, b.seed)
    half = [tables.draw_table(np.random.default_rng(s), pattern_share=0.3).kind == "pattern" for s in range(300)]
    assert 0.2 < np.mean(half) < 0.4


def test_the_table_lies_on_the_plane_lit_by_the_frame_light():
    photo = np.full((K.height, K.width, 3), 90, np.uint8)
    draw = replace(tables.draw_table(np.random.default_rng(3)), kind="laminate", near_m=-0.3, roughness=1.0,
                   mat=None, centre_right_m=0.0, half_width_m=2.0)
    out, cover = tables.paint_table(photo, draw, K, H, PITCH, _light(1.0))
    again, _ = tables.paint_table(photo, draw, K, H, PITCH, _light(1.0))
    assert np.array_equal(out, again)
    changed = np.any(out != photo, axis=2)
    assert not changed[: max(int(horizon_row(PITCH, K.fy, K.cy)) + 1, 0)].any()
    # the far edge straight ahead where the ray meets the plane draw.far_m ahead of the camera's foot
    p = math.radians(PITCH)
    below = math.atan2(H, draw.far_m)  # the edge's angle below the horizontal
    edge_row = K.cy + K.fy * math.tan(below - p)
    col = cover[:, K.width // 2]
    assert abs(np.argmax(col > 0.5) - edge_row) <= 1.5 and (col[int(edge_row) + 2:] == 1).all()
    # twice the light on the top: twice the linear radiance (a rough finish: no sheen)
    brighter, _ = tables.paint_table(photo, draw, K, H, PITCH, _light(2.0))
    rows = slice(int(edge_row) + 10, K.height)
    a, b = srgb_to_linear(out[rows] / 255.0, np.float64), srgb_to_linear(brighter[rows] / 255.0, np.float64)
    keep = (b < 0.95) & (a > 0.01)
    assert np.median(b[keep] / a[keep]) == pytest.approx(2.0, rel=0.03)


def test_a_glossy_top_reflects_the_environment_with_schlick_fresnel():
    photo = np.zeros((K.height, K.width, 3), np.uint8)
    env = np.full((32, 64, 3), 0.5, np.float32)  # a uniform sky of radiance 0.5
    draw = replace(tables.draw_table(np.random.default_rng(1)), kind="stone", near_m=-0.3, roughness=0.2, mat=None,
                   centre_right_m=0.0, half_width_m=3.0, far_m=5.0)
    out, cover = tables.paint_table(photo, draw, K, H, PITCH, _light(0.0, env))  # no diffuse light: only the sheen
    rays = pixel_rays(K)
    n = np.array([0.0, math.cos(math.radians(PITCH)), math.sin(math.radians(PITCH))])
    for row in (60, 150, 230):
        v = rays[row, K.width // 2] / np.linalg.norm(rays[row, K.width // 2])
        cos = -float(v @ n)
        expected = 0.5 * (0.04 + 0.96 * (1 - cos) ** 5) * (1 - draw.roughness) ** 2
        got = float(srgb_to_linear(out[row, K.width // 2] / 255.0, np.float64).mean())
        assert cover[row, K.width // 2] == 1.0
        assert got == pytest.approx(expected, rel=0.08, abs=0.002), (row, got, expected)


def test_a_near_edge_in_view_shows_the_top_s_thickness_and_objects_stand_behind_it():
    photo = np.full((K.height, K.width, 3), 200, np.uint8)
    draw = replace(tables.draw_table(np.random.default_rng(2)), kind="wood", near_m=0.75, far_m=1.8, mat=None,
                   thickness_m=0.04, centre_right_m=0.0, half_width_m=2.0)
    out, cover = tables.paint_table(photo, draw, K, H, PITCH, _light(1.0))
    col = cover[:, K.width // 2]
    top = np.nonzero(col > 0.5)[0]
    p = math.radians(PITCH)
    near_row = K.cy + K.fy * math.tan(math.atan2(H, draw.near_m) - p)
    assert abs(top.max() - near_row) <= 1.5
    face = out[int(near_row) + 2, K.width // 2]
    assert (face != 200).any()  # the front face is painted just under the near edge
    r0, r1 = tables.table_rows(draw, K, H, PITCH)
    assert r1 * K.height < near_row and r0 * K.height > top.min()


def test_occlusion_round_a_standing_box_against_a_ray_caster():
    k = K
    plane = Plane.support(H, PITCH)
    n = np.asarray(plane.normal)
    ray = np.array([0.0, -0.1, -1.0])
    foot = ray * (-plane.offset / (ray @ n))
    box = trimesh.creation.box((0.08, 0.08, 0.16))
    up = trimesh.geometry.align_vectors([0, 0, 1], n)
    box.apply_transform(up)
    box.apply_translation(foot + n * 0.08)  # standing on the plane

    class Uniform:  # a uniform white environment (SH of a constant), no lights
        sh = np.zeros((9, 3))
        sh[0] = 1.0 / 0.282095
        camera_from_env = np.eye(3)
        gain = (1.0, 1.0, 1.0)
        lights = ()

    region = np.ones((k.height, k.width), bool)
    occ = plane_occlusion([box.vertices], plane, k, region, Uniform())
    rays = pixel_rays(k)
    rng = np.random.default_rng(0)
    # cosine-distributed rays from plane points in front of the box, cast at the box (trimesh, not the code)
    e1 = np.cross(n, [1.0, 0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    u = rng.uniform(size=(4000, 2))
    r = np.sqrt(u[:, 0])
    dirs = (r * np.cos(2 * np.pi * u[:, 1]))[:, None] * e1 + (r * np.sin(2 * np.pi * u[:, 1]))[:, None] * e2 \
        + np.sqrt(1 - r * r)[:, None] * n
    centre_px = k.fx * foot[0] / -foot[2] + k.cx, -k.fy * foot[1] / -foot[2] + k.cy
    checked = 0
    for dv in (0, 8, 20, 45):  # pixels below the box's foot: nearer the camera, on the plane
        y, x = int(round(centre_px[1])) + 14 + dv, int(round(centre_px[0]))
        pt = rays[y, x] * (-plane.offset / (rays[y, x] @ n))
        blocked = box.ray.intersects_any(np.repeat(pt[None] + 1e-5 * n, len(dirs), axis=0), dirs).mean()
        assert abs(occ[y, x] - blocked) < 0.1, (dv, occ[y, x], blocked)
        checked += 1
    assert checked == 4 and occ[int(centre_px[1]) + 14, int(centre_px[0])] > 0.1
    assert occ[5, 5] == 0.0
