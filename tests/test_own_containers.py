"""A user's own container, outside the bundled library, gets hand-held frames: grasps fitted once under the
contact rule, cached beside its USD keyed by the file's content, and frames whose labels `render --choc`
reproduces exactly from the written CHOC root (a second, independent route to the labels)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from chocaff.core.images import read_image
from chocaff.hands import contact
from chocaff.hands import grasps as grasp_meshes
from chocaff.hands.own import cache_folder

PHOTOS = Path(__file__).parent / "data" / "backgrounds"  # test photos with their own tables (not the default set)

PROTOCOL = """
name = "mine"
description = "one user object, every bundled photo, all in training"

[universe]
objects = [60]

[[split]]
name = "training"
objects = "all"
backgrounds = "all"
"""


def _cup(path):
    wall = trimesh.creation.annulus(r_min=0.03, r_max=0.033, height=0.1)
    base = trimesh.creation.cylinder(radius=0.033, height=0.005)
    base.apply_translation([0, 0, -0.0475])
    cup = trimesh.util.concatenate([wall, base])
    cup.apply_translation([0.004, 0.0, 0.05])  # bottom at z = 0, slightly off-axis: not the library's symmetry
    cup.export(path)
    return cup


def test_own_container_gets_hand_held_frames_with_exact_labels(tmp_path):
    from typer.testing import CliRunner

    from chocaff.cli import app
    from chocaff.render.choc import build_config, run_choc
    from chocaff.render.config import RenderConfig, RunOptions
    from chocaff.render.inputs import resolve_inputs
    from chocaff.render.new import run_new_full

    objs = tmp_path / "mine"
    objs.mkdir()
    cup = _cup(tmp_path / "cup.obj")
    res = CliRunner().invoke(app, ["label-mesh", str(tmp_path / "cup.obj"), "--category", "nonstem", "--object-id",
                                   "60", "-o", str(objs / "cup.usdc")])
    assert res.exit_code == 0, res.output
    (tmp_path / "mine.toml").write_text(PROTOCOL)
    cfg = RenderConfig(objects=objs, protocol=str(tmp_path / "mine.toml"), frames_per_pair=3,
                       table_top_fraction=0.0, backgrounds=PHOTOS, background_names=("000000.png",))
    out = tmp_path / "out"
    run = run_new_full(cfg, RunOptions(out=out, workers=1, progress=False, contact_sheet=False))
    folder = cache_folder(objs / "cup.usdc")
    assert any("grasps fitted" in n for n in run.inputs.notes), run.inputs.notes
    assert not run.result.failures and len(run.result.records) == 3
    for rec in run.result.records:
        assert rec.grasp_id is not None and rec.grasp_id // 6 == 60
        assert rec.class_pixels["arm"] > 0 and rec.class_pixels["graspable"] > 0
        # the grasp meets the contact rule on the user's container (checked with trimesh's signed distance)
        mesh = grasp_meshes.read_grasp_mesh(rec.grasp_id, folder)
        sd = trimesh.proximity.signed_distance(cup, np.asarray(mesh.vertices))
        assert (sd < contact.MAX_PENETRATION).mean() >= contact.MIN_SHARE_OK
    # exact labels: render --choc on the written root rebuilds the same label and affordance images
    config = build_config(out, objs, tmp_path / "aff", protocol=str(tmp_path / "mine.toml"), files="none")
    again = run_choc(config, [r.index for r in run.result.records], workers=1, progress=False)
    assert not again.result.failures
    for mine, theirs in zip(run.result.records, again.result.records):
        for kind in ("label", "affordance"):
            a = read_image(out / mine.files[kind], mode="label")
            b = read_image(tmp_path / "aff" / theirs.files[kind], mode="label")
            assert np.array_equal(a, b), (mine.index, kind)
    # cached by content: a second run refits nothing; an edited file gets a new folder
    table = folder / "grasp_datastructure.json"
    before = table.stat().st_mtime_ns
    resolve_inputs(cfg)
    assert table.stat().st_mtime_ns == before
    edited = tmp_path / "cup.usdc"
    edited.write_bytes((objs / "cup.usdc").read_bytes() + b"\0")
    assert cache_folder(edited).name != folder.name
