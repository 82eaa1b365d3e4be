"""Old import paths and names still work for one release, with a DeprecationWarning naming the new place, and
give the very same object; files are read with read_* and written with write_* (0.1's load_/save_ verbs warn)."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent


@pytest.mark.parametrize("old, new, name", [
    ("chocaff.poses", "chocaff.choc.poses", "read_annotation"),
    ("chocaff.render_new", "chocaff.render.new", "run_new_full"),
    ("chocaff.runner", "chocaff.runner.driver", "run_frames"),
    ("chocaff.runner.engine", "chocaff.runner.driver", "run_frames"),  # 0.2's module, split by job
    ("chocaff.runner.engine", "chocaff.runner.records", "FrameOutcome"),
    ("chocaff.runner.engine", "chocaff.runner.seeds", "frame_rng"),
    ("chocaff.hands", "chocaff.hands.model", "DIGITS"),
    ("chocaff.dataset", "chocaff.dataset.reader", "read_kind"),
    ("chocaff.classes", "chocaff.core.classes", "Affordance"),
])
def test_old_import_paths_warn_and_give_the_same_object(old, new, name, monkeypatch):
    import importlib
    import sys

    target = getattr(importlib.import_module(new), name)
    if old in sys.modules and sys.modules[old] is sys.modules.get(new):
        monkeypatch.delitem(sys.modules, old)  # imported earlier in this session: import it afresh
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        module = importlib.import_module(old)
        assert getattr(module, name) is target
    assert any(issubclass(w.category, DeprecationWarning) and new in str(w.message) for w in caught)


@pytest.mark.parametrize("old, name, new, new_name", [
    ("chocaff.hands.model", "encode_glb", "chocaff.hands.glb", "encode_glb"),
    ("chocaff.hands.model", "default_hand", "chocaff.hands.procedural", "procedural_hand"),
    ("chocaff.hands", "default_hand", "chocaff.hands.procedural", "procedural_hand"),
    ("chocaff.hands.fit", "penetration_depths", "chocaff.hands.contact", "penetration_depths"),
    ("chocaff.hands.fit", "alignment_angle", "chocaff.hands.alignment", "forearm_alignment"),
    ("chocaff.hands.build", "HANDS", "chocaff.hands.arms", "HANDS"),
    ("chocaff.mesh.library", "SPECS", "chocaff.mesh.catalogue", "SPECS"),
    ("chocaff.mesh.library", "profile", "chocaff.mesh.revolve", "profile"),
    ("chocaff.scene.distractors", "paint_tablecloth", "chocaff.scene.tablecloth", "paint_tablecloth"),
    ("chocaff.scene.distractors", "_plane_map", "chocaff.scene.plane", "plane_map"),
])
def test_names_a_split_module_gave_away_warn_and_give_the_new_object(old, name, new, new_name):
    import importlib

    target = getattr(importlib.import_module(new), new_name)
    with pytest.warns(DeprecationWarning, match=new):
        assert getattr(importlib.import_module(old), name) is target


@pytest.mark.parametrize("module, old, new", [
    ("chocaff.dataset.protocol", "load_protocol", "read_protocol"),
    ("chocaff.mesh.meshio", "load_mesh", "read_mesh"),
    ("chocaff.choc.tables", "load_grasp_table", "read_grasp_table"),
    ("chocaff.acanet.trainer", "save_checkpoint", "write_checkpoint"),
])
def test_old_verbs_warn_and_give_the_read_write_function(module, old, new):
    import importlib

    if module.startswith("chocaff.acanet"):
        pytest.importorskip("torch", reason="needs the [train] extra (torch)")
    mod = importlib.import_module(module)
    with pytest.warns(DeprecationWarning, match=new):
        assert getattr(mod, old) is getattr(mod, new)


def test_one_verb_for_file_io():
    """Files are read with read_* and written with write_*: no load_/save_ function is defined any more."""
    import ast

    for path in (TESTS.parent / "chocaff").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                assert not node.name.startswith(("load_", "save_")), f"{path}: def {node.name}"
