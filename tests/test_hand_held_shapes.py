"""Every container a hand holds gets hand-held frames: a small wide dish (held from below, palm under its
base) and a 20 cm bottle, made here, get grasps of every type that fits, each type fitted on its own, under
the unchanged contact rule, and render hand-held frames.

Oracle: trimesh's signed distance of the written arm meshes against the container (the contact rule's
penetration bound), the grasp table's own numbering, and the rendered arm pixels."""

from __future__ import annotations

import numpy as np
import trimesh
from typer.testing import CliRunner

from chocaff.cli import app
from chocaff.core.classes import GRASP_TYPES
from chocaff.hands import contact
from chocaff.hands import grasps as grasp_meshes
from hand_held_shapes import bottle, dish
from pathlib import Path

PHOTOS = Path(__file__).parent / "data" / "backgrounds"  # test photos with their own tables (not the default set)

PROTOCOL = """
name = "held"
description = "a dish and a bottle, one photo"
[universe]
objects = [70, 71]
[[split]]
name = "training"
objects = "all"
backgrounds = "all"
"""


def test_palm_under_placements_only_for_low_wide_open_containers():
    from chocaff.core.classes import Category
    from chocaff.hands.placement import Shape, low_and_wide
    from chocaff.mesh import catalogue, library

    assert low_and_wide(Shape(0.043, Category.NONSTEM, np.asarray(dish().vertices)))
    assert not low_and_wide(Shape(0.2, Category.NONSTEM, np.asarray(bottle().vertices)))
    # no bundled container is that low: their placements (and so their 288 fitted grasps) are unchanged
    for spec in catalogue.SPECS:
        gen = library.generate(spec.object_id)
        v = np.asarray(gen.mesh.vertices)
        assert not low_and_wide(Shape(float(v[:, 2].max()), spec.category, v)), spec.name


def test_dish_and_bottle_get_hand_held_frames(tmp_path):
    from chocaff.core.camera import CHOC_INTRINSICS
    from chocaff.hands.own import cache_folder, unfitted
    from chocaff.render.config import RenderConfig, RunOptions
    from chocaff.render.new import run_new_full

    objs = tmp_path / "objs"
    objs.mkdir()
    shapes = {70: ("dish", dish()), 71: ("bottle", bottle())}
    for oid, (name, mesh) in shapes.items():
        mesh.export(tmp_path / f"{name}.ply")
        res = CliRunner().invoke(app, ["label-mesh", str(tmp_path / f"{name}.ply"), "--category", "nonstem",
                                       "--object-id", str(oid), "-o", str(objs / f"{name}.usdc")])
        assert res.exit_code == 0, res.output
    (tmp_path / "p.toml").write_text(PROTOCOL)
    cfg = RenderConfig(objects=objs, protocol=str(tmp_path / "p.toml"), frames_per_pair=2, table_top_fraction=0.0,
                       backgrounds=PHOTOS, background_names=("000000.png",), intrinsics=CHOC_INTRINSICS.with_size(128, 96),
                       tablecloth=False, distractors=False, second_hand=False)
    run = run_new_full(cfg, RunOptions(out=tmp_path / "out", workers=1, progress=False, contact_sheet=False))
    assert not run.result.failures
    for oid, (name, mesh) in shapes.items():
        folder = cache_folder(objs / f"{name}.usdc")
        table = grasp_meshes.read_grasp_table(folder)
        types = {g.grasp_type for g in table.values()}
        assert unfitted(folder) == {}, (name, unfitted(folder))
        assert types == set(GRASP_TYPES) and len(table) == 6, name
        assert all(gid // 6 == oid for gid in table)
        for gid in table:  # the contact rule, judged by trimesh's signed distance
            arm = grasp_meshes.read_grasp_mesh(gid, folder)
            sd = trimesh.proximity.signed_distance(mesh, np.asarray(arm.vertices))
            assert sd.max() < contact.MAX_PENETRATION, (name, gid, sd.max())
    held = [r for r in run.result.records if r.grasp_id is not None]
    assert {r.grasp_id // 6 for r in held} == {70, 71}
    assert all(r.class_pixels["arm"] > 0 for r in held)
