"""Object ids for containers that bring none (your own containers, held).

`label-mesh` without `--object-id` and `render --objects DIR` over files that record no id both number them by
one rule (chocaff.mesh.label_library.assign_object_ids): sorted file names, the lowest free ids at or above 1000,
clear of the folder's other ids and of the grasp table (an object's grasps are 6 x id + 0..5). The ids are read
back with pxr alone (tests/raycast_oracle.py), and the hand-held frames of a container numbered by the run are
checked against the ray caster, which places the meshes from the annotation JSON by CHOC-FORMAT.md's conventions.
"""

from __future__ import annotations

from pathlib import Path

import hashlib
import json
from dataclasses import replace

import numpy as np
import pytest
import trimesh

import raycast_oracle as ro
from chocaff.choc.layout import frame_path
from chocaff.cli import main
from chocaff.core.camera import CHOC_INTRINSICS
from chocaff.core.errors import ChocaffError
from chocaff.mesh.label_library import OWN_ID_BASE, assign_object_ids, read_label_library

PHOTOS = Path(__file__).parent / "data" / "backgrounds"  # test photos with their own tables (not the default set)

SIZE = (160, 120)
CAMERA = ro.Camera.choc(*SIZE)

PROTOCOL = """
name = "mine"
description = "the user's objects, all in training"

[[split]]
name = "training"
objects = "all"
backgrounds = "all"
"""


def _cup(path, radius=0.03):
    wall = trimesh.creation.annulus(r_min=radius, r_max=radius + 0.003, height=0.1)
    base = trimesh.creation.cylinder(radius=radius + 0.003, height=0.005)
    base.apply_translation([0, 0, -0.0475])
    cup = trimesh.util.concatenate([wall, base])
    cup.apply_translation([0.004, 0.0, 0.05])
    cup.export(path)


@pytest.fixture
def label(capsys):
    """`chocaff label-mesh ARGS -c nonstem` as the console runs it: (exit code, stdout, stderr)."""

    def run(*args):
        try:
            main(["label-mesh", *map(str, args), "--category", "nonstem"])
            code = 0
        except SystemExit as exc:
            code = int(exc.code or 0)
        got = capsys.readouterr()
        return code, got.out, got.err

    return run


def _id(path) -> "int | None":
    return ro.read_labelled_usd.__wrapped__(str(path)).object_id  # pxr only, uncached: files are rewritten


def test_rule_sorted_names_free_ids_clear_of_grasps():
    assert OWN_ID_BASE == 1000
    assert assign_object_ids(["b.usdc", "a.usdc", "c.usdc"]) == {"a.usdc": 1000, "b.usdc": 1001, "c.usdc": 1002}
    # 1000 is another file's, 1001's grasps (6006..6011) are in the grasp table: the next free ones
    assert assign_object_ids(["b", "a"], taken=[1000, 7], grasp_ids=[6011]) == {"a": 1002, "b": 1003}
    assert assign_object_ids([]) == {}


def test_label_mesh_assigns_records_and_keeps_ids(tmp_path, label):
    for name in ("mug", "beaker"):
        _cup(tmp_path / f"{name}.obj")
    out = tmp_path / "labelled"
    code, stdout, err = label(tmp_path / "mug.obj", tmp_path / "beaker.obj", "-o", out)
    assert code == 0, err
    assert (_id(out / "beaker.usdc"), _id(out / "mug.usdc")) == (1000, 1001)  # sorted names, not argument order
    assert "object id 1000 (assigned)" in stdout, stdout
    # re-run: the same ids; a new file in the folder takes the next free one
    code, _, err = label(tmp_path / "mug.obj", tmp_path / "beaker.obj", "-o", out)
    assert code == 0, err
    assert (_id(out / "beaker.usdc"), _id(out / "mug.usdc")) == (1000, 1001)
    _cup(tmp_path / "aaa.obj")
    assert label(tmp_path / "aaa.obj", "-o", out / "aaa.usdc")[0] == 0
    assert _id(out / "aaa.usdc") == 1002
    # relabelling a file keeps the id it records, not the lowest free one (1000, once beaker's file is gone)
    (out / "beaker.usdc").unlink()
    assert label(tmp_path / "mug.obj", "-o", out)[0] == 0 and _id(out / "mug.usdc") == 1001
    assert label(tmp_path / "beaker.obj", "-o", out)[0] == 0 and _id(out / "beaker.usdc") == 1000
    # a clash no rule can resolve: one line naming both files, nothing written
    code, _, err = label(tmp_path / "aaa.obj", "--object-id", "1000", "-o", out / "other.usdc")
    lines = err.strip().splitlines()
    assert code == 1 and len(lines) == 1 and lines[0].startswith("error: "), err
    assert "1000" in lines[0] and "beaker.usdc" in lines[0] and "other.usdc" in lines[0], lines
    assert not (out / "other.usdc").exists()


def test_two_files_claiming_one_id_is_one_line_error(tmp_path, label):
    _cup(tmp_path / "cup.obj")
    objs = tmp_path / "objs"
    assert label(tmp_path / "cup.obj", "--object-id", "1005", "-o", objs / "one.usdc")[0] == 0
    (objs / "two.usdc").write_bytes((objs / "one.usdc").read_bytes())  # a copy: label-mesh itself refuses the clash
    with pytest.raises(ChocaffError) as err:
        read_label_library(tmp_path / "objs", unnumbered_ok=True)
    msg = str(err.value)
    assert "\n" not in msg and "1005" in msg and "one.usdc" in msg and "two.usdc" in msg, msg


def _unnumbered(src, dst):
    """`src` rewritten without an object id: what another tool or an older chocaff writes."""
    from chocaff.mesh.usd_io import read_labelled_usd, write_labelled_usd

    lm = read_labelled_usd(src)
    write_labelled_usd(dst, replace(lm, object_id=None, meta={k: v for k, v in lm.meta.items() if k != "object_id"}),
                       source_name="cup.obj", source_sha256="0" * 64, method=lm.meta.get("method", {}))


def test_render_numbers_held_containers_without_ids(tmp_path, label):
    from chocaff.dataset.reader import open_dataset
    from chocaff.render.config import RenderConfig, RunOptions
    from chocaff.render.inputs import resolve_inputs
    from chocaff.render.new import run_new_full

    _cup(tmp_path / "cup.obj")
    _cup(tmp_path / "big.obj", radius=0.035)
    objs = tmp_path / "objs"
    # one numbered file (1000, by label-mesh's rule) and one without an id: the run gives it 1001
    assert label(tmp_path / "big.obj", "-o", objs / "big.usdc")[0] == 0
    assert _id(objs / "big.usdc") == 1000
    assert label(tmp_path / "cup.obj", "--object-id", "5", "-o", tmp_path / "cup.usdc")[0] == 0
    _unnumbered(tmp_path / "cup.usdc", objs / "cup.usdc")
    assert _id(objs / "cup.usdc") is None
    (tmp_path / "mine.toml").write_text(PROTOCOL)
    cfg = RenderConfig(objects=objs, protocol=str(tmp_path / "mine.toml"), frames_per_pair=2,
                       table_top_fraction=0.0, backgrounds=PHOTOS, background_names=("000003.png",), object_ids=(1001,),
                       intrinsics=CHOC_INTRINSICS.with_size(*SIZE), randomise=False,
                       limit=2, distractors=False, second_hand=False)  # the oracle: object + arm
    run = run_new_full(cfg, RunOptions(out=tmp_path / "out", workers=1, progress=False, contact_sheet=False))
    assert run.inputs.assigned_ids == {"cup.usdc": 1001}
    assert any("cup.usdc records no object id: rendered as object 1001" in n for n in run.inputs.notes)
    assert not run.result.failures and len(run.result.records) == 2
    out = tmp_path / "out"
    card = json.loads((out / "dataset.json").read_text())
    assert card["config"]["assigned_object_ids"] == {"cup.usdc": 1001}
    table = json.loads((out / "mixed-reality" / "extra" / "object_models" / "object_datastructure.json").read_text())
    assert table["assigned_object_ids"] == {"cup.usdc": 1001} and table["objects"][1001]["id"] == 1001
    obj = ro.read_labelled_usd.__wrapped__(str(objs / "cup.usdc"))
    ds = open_dataset(out)
    for r in ds.all_records():
        a = json.loads(frame_path(out, "annotations", r.index).read_text())
        assert a["object_id"] == 1001 and r.grasp_id is not None and r.grasp_id // 6 == 1001
        world_from_object, world_from_hand = ro.placements(a)
        glb = out / "mixed-reality" / "extra" / "grasps" / "meshes" / f"{a['grasp_id']:04d}.glb"
        parts = [ro.object_part(obj, world_from_object), ro.hand_part(ro.read_grasp_glb(str(glb)), world_from_hand)]
        full, alone = ro.cast(CAMERA, parts), ro.cast(CAMERA, parts[:1])
        assert (full.cls == ro.ARM).any() and (full.cls == 1).any()
        for kind, expected, scene, seen in (("label", full.cls, parts, [full.cls, full.instance]),
                                            ("affordance", alone.cls, parts[:1], [alone.cls])):
            got = ds.read(r, kind)
            bad = np.argwhere(got != expected)
            assert len(bad) <= 0.001 * got.size, (r.index, kind, len(bad))
            explained = ro.on_edge(CAMERA, scene, bad, 1 / 64, 0.001) | ro.beside_an_edge(seen, bad, (got, expected))
            assert explained.all(), (r.index, kind, bad[~explained][:10])
    # the same inputs: the same ids, no refit (the grasp cache names the id the file does not record), same bytes
    folder = objs / "cup.grasps"
    (cached,) = folder.iterdir()
    assert cached.name.endswith("-id1001")
    stamp = (cached / "grasp_datastructure.json").stat().st_mtime_ns
    again = run_new_full(cfg, RunOptions(out=tmp_path / "again", workers=1, progress=False, contact_sheet=False))
    assert again.inputs.assigned_ids == {"cup.usdc": 1001}
    assert (cached / "grasp_datastructure.json").stat().st_mtime_ns == stamp
    for mine, theirs in zip(run.result.records, again.result.records):
        for kind in ("label", "affordance", "rgb"):
            a, b = (root / rec.files[kind] for root, rec in ((out, mine), (tmp_path / "again", theirs)))
            assert hashlib.sha256(a.read_bytes()).digest() == hashlib.sha256(b.read_bytes()).digest(), kind
    assert resolve_inputs(cfg).assigned_ids == {"cup.usdc": 1001}
    # readers of the run's output find the numbered file by the card's record (BOP obj_id = CHOC id + 1)
    from chocaff.dataset.bop import export_bop

    export_bop(out, tmp_path / "bop")
    meta = json.loads((tmp_path / "bop" / "chocaff_bop.json").read_text())
    assert meta["objects"]["1002"]["choc_object_id"] == 1001
    assert (tmp_path / "bop" / "models" / "obj_001002.ply").is_file()
