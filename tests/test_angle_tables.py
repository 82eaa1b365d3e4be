"""One reader of CHOC's tables: on a CHOC root carrying its own alignment-angle table, `render --grasps ROOT`
(the grasp table) and `render --choc ROOT` (the annotation pose) turn the same grasp by the same angle (0.1 used 1.0
and 0.456 rad), and without one both fall back to the CHOC toolkit's table."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from chocaff.choc import poses, tables

TESTS = Path(__file__).resolve().parent
#: The CHOC toolkit's angle for grasp 7, read from the project's independent copy of the sample folder's table.
TOOLKIT_TABLE = json.loads((TESTS / "data" / "choc-sample" / "mapping_graspID_2_changeAngle.json").read_text())


def _choc_root(tmp: Path, own_angle: float) -> Path:
    """A CHOC root in the release layout, with its own angle table at the top (as the toolkit keeps it)."""
    grasps = tmp / "mixed-reality" / "extra" / "grasps"
    (grasps / "meshes").mkdir(parents=True)
    rows = [{"id": 7, "object_id": 29, "hand_side": 0, "grasp_type": 1}]
    (grasps / tables.GRASP_TABLE).write_text(json.dumps({"grasps": rows}))
    trimesh.creation.box(extents=(0.05, 0.02, 0.1)).export(grasps / "meshes" / "0007.glb")
    (tmp / tables.ANGLE_TABLE).write_text(json.dumps({"7": own_angle}))
    for kind in ("annotations", "mask"):
        (tmp / "mixed-reality" / kind).mkdir(parents=True)
    return tmp


def test_grasp_table_and_choc_render_use_the_same_angle(tmp_path):
    own = 1.0
    assert abs(own - TOOLKIT_TABLE["7"]) > 0.1, "the test needs a root angle that differs from CHOC's own"
    root = _choc_root(tmp_path, own)
    # what `render --grasps ROOT` places the hand with
    grasp_angle = tables.read_grasp_table(root)[7].alignment_angle
    # what `render --choc ROOT` turns the object with
    from chocaff.render.choc import build_config

    from chocaff.core.classes import Category
    from chocaff.mesh.labelled import LabelledMesh
    from chocaff.mesh.usd_io import write_labelled_usd

    lib = tmp_path / "labels"
    lib.mkdir()
    box = trimesh.creation.box(extents=(0.05, 0.05, 0.1))
    lm = LabelledMesh(box, np.ones(len(box.faces), np.uint8), Category.BOX, object_id=29, name="box")
    write_labelled_usd(lib / "box.usdc", lm, source_name="test", source_sha256="0" * 64, method={"kind": "test"})
    cfg = build_config(root, lib, tmp_path / "out")
    a = poses.Annotation(background_id="000000", flip_box=False, grasp_id=7, location_xyz=(0, 0.5, 0),
                         pose_quaternion_wxyz=(1, 0, 0, 0), object_id=29)
    choc_angle = poses.alignment_angle(a, cfg.angles)
    assert grasp_angle == pytest.approx(own) and choc_angle == pytest.approx(own)
    # and the run records which table it used
    assert cfg.to_json()["tables"][tables.ANGLE_TABLE] == str((root / tables.ANGLE_TABLE).resolve())


def test_without_an_own_table_both_fall_back_to_chocs(tmp_path):
    root = _choc_root(tmp_path, 0.0)
    (root / tables.ANGLE_TABLE).unlink()
    assert tables.read_grasp_table(root)[7].alignment_angle == pytest.approx(TOOLKIT_TABLE["7"])
    assert tables.read_angle_table(root).bundled
    assert tables.table_sources(root)[tables.ANGLE_TABLE] == str(tables.TOOLKIT_ANGLE_TABLE)
