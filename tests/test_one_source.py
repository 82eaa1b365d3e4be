"""Issue 10's defects, each pinned by a test that failed before the fix.

- One reader of CHOC's tables: on a CHOC root carrying its own alignment-angle
  table, `render --grasps ROOT` (the grasp table) and `render --choc ROOT` (the
  annotation pose) used 1.0 and 0.456 rad for the same grasp.
- Silent fallbacks become visible: a mesh whose parts cannot keep their UVs,
  a runner without the output-folder lock, options of the other render mode.
- Old import paths still work for one release, with a DeprecationWarning.
"""

from __future__ import annotations

import errno
import json
import warnings
from pathlib import Path

import numpy as np
import pytest
import trimesh
from typer.testing import CliRunner

from chocaff.choc import poses, tables
from chocaff.cli import app
from chocaff.core.errors import ChocaffError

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


def _textured_and_plain_parts(tmp_path: Path) -> Path:
    textured = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    uv = np.random.default_rng(0).random((len(textured.vertices), 2))
    textured.visual = trimesh.visual.TextureVisuals(uv=uv, image=None)
    plain = trimesh.creation.icosphere(radius=0.02)
    plain.apply_translation((0.2, 0, 0))
    plain.visual = trimesh.visual.ColorVisuals(plain, face_colors=[255, 0, 0, 255])
    path = tmp_path / "parts.glb"
    trimesh.Scene([textured, plain]).export(path)
    return path


def test_parts_whose_uvs_cannot_be_kept_warn(tmp_path):
    from chocaff.mesh.meshio import read_mesh

    loaded = read_mesh(_textured_and_plain_parts(tmp_path))
    assert len(loaded.mesh.faces) == 12 + 1280, "the geometry of both parts is kept (box + icosphere)"
    assert any("UVs and materials were dropped" in w for w in loaded.conversion["warnings"])


def test_a_failed_merge_warns_too(tmp_path, monkeypatch):
    from chocaff.mesh import meshio

    real = trimesh.util.concatenate

    def fussy(meshes, *a, **k):
        if any(getattr(m.visual, "uv", None) is not None for m in meshes):
            raise ValueError("incompatible visuals")
        return real(meshes, *a, **k)

    monkeypatch.setattr(trimesh.util, "concatenate", fussy)
    loaded = meshio.read_mesh(_textured_and_plain_parts(tmp_path))
    assert any("incompatible visuals" in w for w in loaded.conversion["warnings"])


def test_label_mesh_prints_and_records_the_warning(tmp_path):
    from chocaff.mesh.usd_io import read_labelled_usd

    out = tmp_path / "parts.usda"
    res = CliRunner().invoke(app, ["label-mesh", str(_textured_and_plain_parts(tmp_path)), "-c", "box", "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert "UVs and materials were dropped" in res.output
    assert "UVs and materials were dropped" in json.dumps(read_labelled_usd(out).meta)


def test_runner_says_when_it_runs_without_the_lock(tmp_path, monkeypatch):
    import fcntl

    from chocaff.render import report
    from chocaff.runner.driver import run_frames
    from runner_jobs import NoiseJob, names

    def no_lock(fd, op):
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(fcntl, "flock", no_lock)
    res = run_frames(NoiseJob(str(tmp_path)), names(1, 3), tmp_path, workers=1, progress=False)
    assert len(res.records) == 3
    assert len(res.warnings) == 1 and "running unlocked" in res.warnings[0]
    summary = report.summarise(res.records, res.failures, run=res)
    assert summary["run"]["warnings"] == list(res.warnings)


def test_runner_lock_refuses_a_second_run(tmp_path):
    from chocaff.runner.journal import Journal

    first = Journal(tmp_path, "f", resume=True)
    try:
        with pytest.raises(ChocaffError, match="another chocaff run is writing to this output folder"):
            Journal(tmp_path, "f", resume=True)
    finally:
        first.close()
    Journal(tmp_path, "f", resume=True).close()  # free again once the first run ends


@pytest.mark.parametrize("args, flag", [
    (["--choc", "ROOT", "--labels", "L", "--out", "O", "--seed", "3"], "--seed"),
    (["--choc", "ROOT", "--labels", "L", "--out", "O", "--no-randomise", "--limit", "2"], "--limit, --randomise"),
    (["--out", "O", "--qc-threshold", "0.5"], "--qc-threshold"),
    (["--out", "O", "--convention", "none", "--indices", "1-3"], "--convention, --indices"),
])
def test_options_of_the_other_mode_are_refused(tmp_path, args, flag):
    args = [a.replace("ROOT", str(tmp_path / "root")).replace("O", str(tmp_path / "out")) if a in ("ROOT", "O") else a
            for a in args]
    res = CliRunner().invoke(app, ["render", *args])
    assert res.exit_code != 0
    assert f"{flag} only appl" in str(res.exception or res.output)
    assert not (tmp_path / "out").exists(), "nothing is written when the command line is refused"


def test_cli_and_api_share_the_render_defaults():
    from chocaff.render import defaults
    from chocaff.render.config import RenderConfig, RunOptions

    cfg, opts = RenderConfig(), RunOptions()
    assert (opts.workers, cfg.seed, cfg.frames_per_pair, cfg.table_top_fraction, cfg.max_clip) == (
        defaults.WORKERS, defaults.SEED, defaults.FRAMES_PER_PAIR, defaults.TABLE_TOP_FRACTION, defaults.MAX_CLIP)
    assert opts.workers is None, "the API, like the CLI, uses every core by default"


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
])
def test_names_a_split_module_gave_away_warn_and_give_the_new_object(old, name, new, new_name):
    import importlib

    target = getattr(importlib.import_module(new), new_name)
    with pytest.warns(DeprecationWarning, match=new):
        assert getattr(importlib.import_module(old), name) is target


def test_renderers_import_nothing_from_chocaff():
    import ast

    for path in (TESTS.parent / "renderers").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            assert not any(n == "chocaff" or n.startswith("chocaff.") for n in names), f"{path} imports {names}"


def _stage_imports() -> dict[str, set[str]]:
    """package stage -> stages it imports (parsed, so lazy imports inside functions count too)."""
    import ast

    edges: dict[str, set[str]] = {}
    pkg = TESTS.parent / "chocaff"
    for path in pkg.rglob("*.py"):
        parts = path.relative_to(pkg).parts
        if len(parts) < 2:
            continue
        src = parts[0]
        for node in ast.walk(ast.parse(path.read_text())):
            mods = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [node.module] if isinstance(node, ast.ImportFrom) and node.module else [])
            for mod in mods:
                p = mod.split(".")
                if p[0] == "chocaff" and len(p) > 1 and p[1] != src and not p[1].startswith("_"):
                    edges.setdefault(src, set()).add(p[1])
    return edges


def test_stages_import_each_other_without_cycles():
    edges = _stage_imports()

    def reach(a: str) -> set[str]:
        seen, todo = set(), [a]
        while todo:
            for b in edges.get(todo.pop(), ()):
                if b not in seen:
                    seen.add(b)
                    todo.append(b)
        return seen

    assert not [a for a in edges if a in reach(a)], edges
    assert not edges.get("core"), "chocaff.core is the bottom layer inside chocaff"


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
