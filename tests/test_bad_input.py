"""Every bad input is one clear line, never a traceback or a hang, and is refused rather than wrongly accepted.

Commands run through `chocaff.cli.main` in this process (tests/cli_main.py): an exception other than the
one-line exit fails the test with the traceback a user would have seen. Values that JSON can hold but that
mean something else (`true` for a number, "01" for two numbers) are refused by the field readers of
chocaff.core.jsonio, naming the file and the field."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import chocaff.core.images as images
from _dataset_factory import build_dataset, tamper_rows
from chocaff.core.errors import ChocaffError
from chocaff.core.images import sha256_file, write_label_png, write_png
from cli_main import make_read_only, read_only_folder, run_main
from test_limits import _cup_mesh
from test_safety_paths import _own_container
from test_upgrade import _old_palette_png

TESTS = Path(__file__).resolve().parent
REPO = TESTS.parent
CAMERA = {"fx": 151.352, "fy": 151.127, "cx": 80.0, "cy": 60.0, "width": 160, "height": 120}


@pytest.fixture
def camera(tmp_path) -> Path:
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps(CAMERA))
    return cam


@pytest.fixture
def photo(tmp_path) -> Path:
    p = tmp_path / "photos" / "000000.png"
    p.parent.mkdir()
    write_png(p, np.full((48, 64, 3), 120, np.uint8))
    return p


# --------------------------------------------------------------------------- outputs that cannot be written


def test_label_mesh_output_under_a_file_is_one_line(tmp_path, capsys):
    src = _cup_mesh(tmp_path / "cup.ply")
    before = src.read_bytes()
    for option in ("-o", "--preview", "--export-colored"):
        target = {"-o": src / "x.usda", "--preview": src / "p.png", "--export-colored": src / "c.glb"}[option]
        args = ["label-mesh", src, "-c", "nonstem", "-o", tmp_path / "ok.usda", option, target]
        code, err = run_main(args, capsys)
        assert code == 1 and f"lies under {src}, which is a file" in err, (option, err)
    assert src.read_bytes() == before and not (tmp_path / "ok.usda").exists()  # refused before any work


def test_describe_background_preview_under_a_file_is_one_line(tmp_path, photo, capsys):
    code, err = run_main(["describe-background", photo, "--camera-height", "0.5", "--pitch", "20", "--preview",
                          photo / "p.png"], capsys)
    assert code == 1 and "--preview: lies under" in err
    assert not photo.with_suffix(".json").exists()


def test_describe_background_on_a_read_only_folder_is_one_line(tmp_path, capsys):
    folder, release = read_only_folder(tmp_path / "ro")
    try:
        write_png(folder / "000000.png", np.full((48, 64, 3), 120, np.uint8))
        make_read_only(folder)
        code, err = run_main(["describe-background", folder / "000000.png", "--camera-height", "0.5", "--pitch",
                              "20"], capsys)
        assert code == 1 and "cannot write in" in err and "000000.json" in err
    finally:
        release()


def test_upgrade_on_a_read_only_dataset_is_one_line(tmp_path, monkeypatch, capsys):
    folder, release = read_only_folder(tmp_path / "ro")
    try:
        with monkeypatch.context() as m:
            m.setattr(images, "encode_label_png", _old_palette_png)
            build_dataset(folder / "ds")
        make_read_only(folder)
        code, err = run_main(["upgrade", folder / "ds"], capsys)
        assert code == 1 and "cannot write in" in err
    finally:
        release()


def test_render_with_own_containers_in_a_read_only_folder_is_one_line(tmp_path, camera, capsys, monkeypatch):
    """Their grasps are fitted once and cached beside them: a read-only folder is said before the fitting."""
    import chocaff.hands.build as build

    folder, release = read_only_folder(tmp_path / "ro")
    try:
        _own_container(folder)
        make_read_only(folder)
        monkeypatch.setattr(build, "grasp_rows", lambda *a, **k: pytest.fail("fitted grasps it could not cache"))
        out = tmp_path / "out"
        code, err = run_main(["render", "--out", out, "--objects", folder, "--camera", camera, "--limit", "1", "-j",
                              "1", "--no-progress"], capsys)
        assert code == 1 and "grasp cache" in err and "cannot write in" in err
        assert not out.exists()
    finally:
        release()


# --------------------------------------------------------------------------- meshes


def test_render_objects_with_a_nan_vertex_is_one_line_naming_the_file(tmp_path, camera, capsys):
    from pxr import Usd, UsdGeom

    usd = _own_container(tmp_path / "objs")
    stage = Usd.Stage.Open(str(usd))
    mesh = next(UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh))
    pts = np.array(mesh.GetPointsAttr().Get(), np.float32)
    pts[3] = np.nan
    mesh.GetPointsAttr().Set([tuple(map(float, p)) for p in pts])
    stage.GetRootLayer().Save()
    out = tmp_path / "out"
    code, err = run_main(["render", "--out", out, "--objects", usd.parent, "--camera", camera, "--limit", "1", "-j",
                          "1", "--no-progress"], capsys)
    assert code == 1 and str(usd) in err and "1 points that are not finite" in err
    assert not out.exists()


# --------------------------------------------------------------------------- the Blender interpreter


def _fake_python(tmp_path: Path, body: str) -> Path:
    fake = tmp_path / "fake-python"
    fake.write_text(f"#!/bin/sh\n{body}\n")
    fake.chmod(0o755)
    return fake


def test_a_blender_interpreter_printing_garbage_is_one_line(tmp_path, camera, capsys, monkeypatch):
    from renderers.cycles.client import CyclesWorker
    from renderers.errors import RendererError

    fake = _fake_python(tmp_path, 'echo "Blender 5.0 (hash 1234) starting"; exec cat > /dev/null')
    with pytest.raises(RendererError, match="answered ping with 'Blender 5.0") as info:
        CyclesWorker(fake).start()
    assert str(fake) in str(info.value) and "\n" not in str(info.value)
    monkeypatch.setenv("CHOCAFF_BLENDER_PYTHON", str(fake))
    out = tmp_path / "out"
    code, err = run_main(["render", "--renderer", "cycles", "--out", out, "--camera", camera, "--limit", "1", "-j", "1",
                          "--no-progress"], capsys)
    assert code == 1 and "not chocaff's JSON protocol" in err
    assert not out.exists()  # checked before any frame, and before anything is written


def test_a_blender_interpreter_that_hangs_times_out_in_one_line(tmp_path, camera):
    """The handshake timeout is stated (HANDSHAKE_TIMEOUT_S) and set by CHOCAFF_CYCLES_HANDSHAKE_S."""
    fake = _fake_python(tmp_path, "exec sleep 600")
    env = {**os.environ, "CHOCAFF_BLENDER_PYTHON": str(fake), "CHOCAFF_CYCLES_HANDSHAKE_S": "1",
           "PYTHONPATH": os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.Popen([sys.executable, "-m", "chocaff", "render", "--renderer", "cycles", "--out",
                             str(tmp_path / "out"), "--camera", str(camera), "--limit", "1", "-j", "1", "--no-progress"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        _, stderr = proc.communicate(timeout=90)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, 9)  # the render and the fake interpreter it started
        proc.communicate()
        pytest.fail("render hung on a Blender interpreter that never answers")
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert proc.returncode == 1 and len(lines) == 1, stderr
    assert "did not answer ping within 1 s" in lines[0] and "CHOCAFF_CYCLES_HANDSHAKE_S" in lines[0]
    from renderers.cycles.client import HANDSHAKE_TIMEOUT_S

    assert HANDSHAKE_TIMEOUT_S == 120  # the default, stated in the README


# --------------------------------------------------------------------------- values that mean something else


@pytest.mark.parametrize("plane, fragment", [
    ({"camera_height_m": True}, "'camera_height_m': expected a finite number, found True"),
    ({"camera_pitch_deg": "20"}, "'camera_pitch_deg': expected a finite number, found '20'"),
    ({"rows": "01"}, "'rows': expected a list of 2 numbers, found '01'"),
    ({"rows": [0.5, True]}, "'rows': expected a finite number, found True"),
])
def test_background_json_fields_of_the_wrong_type_are_refused(photo, plane, fragment):
    from chocaff.scene.backgrounds import read_backgrounds

    meta = photo.with_suffix(".json")
    meta.write_text(json.dumps({"support_plane": {"camera_height_m": 0.5, "camera_pitch_deg": 20, **plane}}))
    with pytest.raises(ChocaffError, match="support_plane " + fragment.replace("[", r"\[").replace("(", r"\(")) as info:
        read_backgrounds(photo.parent, size=(64, 48))
    assert str(meta) in str(info.value)


@pytest.mark.parametrize("field, value", [("width", True), ("fx", "600"), ("height", 120.5)])
def test_camera_file_fields_of_the_wrong_type_are_refused(tmp_path, field, value):
    from chocaff.core.camera import read_intrinsics

    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps({**CAMERA, field: value}))
    with pytest.raises(ChocaffError, match=f"camera field '{field}': expected") as info:
        read_intrinsics(cam)
    assert str(cam) in str(info.value)


@pytest.mark.parametrize("change, fragment", [
    ({"id": True}, "'id': expected an integer"),
    ({"id": 12.5}, "'id': expected an integer"),
    ({"alignment_angle": "0.3"}, "'alignment_angle': expected a finite number"),
    ({"skin_tone": [True, 0.5, 0.5]}, "'skin_tone': expected a finite number"),
])
def test_grasp_table_fields_of_the_wrong_type_are_refused(change, fragment):
    from chocaff.choc.tables import parse_grasp_table

    row = {"id": 0, "object_id": 0, "hand_side": 0, "grasp_type": 1, "alignment_angle": 0.0, **change}
    with pytest.raises(ChocaffError, match=fragment):
        parse_grasp_table({"grasps": [row]}, Path("g.json"))


def test_a_checkpoint_config_of_the_wrong_types_is_refused():
    from chocaff.acanet.trainer import TrainConfig

    with pytest.raises(ChocaffError, match="checkpoint config field 'size': expected an integer, found True") as info:
        TrainConfig.from_json({"data": "d", "out": "o", "size": True}, "run/last.pt")
    assert "run/last.pt" in str(info.value)
    assert TrainConfig.from_json({"data": "d", "out": "o", "size": 480.0, "lr": 1}).size == 480


def test_clutter_with_no_tablecloth_is_refused_or_not_drawn(tmp_path, camera, capsys):
    """On a virtual support plane clutter stands on the tablecloth: asked for explicitly without one, the
    run is refused; left at its default, a --no-tablecloth run draws none (it would float in mid-air)."""
    from chocaff.render.config import RenderConfig, RunOptions
    from chocaff.render.new import run_new_full

    for flags in (["--distractors"], ["--second-hand"], ["--distractors", "--second-hand"]):
        code, err = run_main(["render", "--out", tmp_path / "o", "--no-tablecloth", *flags, "--limit", "1"], capsys)
        assert code == 1 and "need the tablecloth" in err and "float in mid-air" in err, err
    assert not (tmp_path / "o").exists()
    from chocaff.scene.distractors import clutter_stands

    assert not clutter_stands(False, True, True, "virtual") and clutter_stands(True, True, False, "virtual")
    from chocaff.core.camera import read_intrinsics

    cfg = RenderConfig(seed=3, frames_per_pair=2, object_ids=(0, 1), limit=4, background_names=("000009.jpg",),
                       intrinsics=read_intrinsics(camera), tablecloth=False)
    run = run_new_full(cfg, RunOptions(out=tmp_path / "out", workers=1, progress=False, contact_sheet=False))
    assert run.result.records
    for r in run.result.records:
        assert not r.extra.get("distractors") and not r.extra.get("distractor_containers")
        assert not r.extra.get("second_hand") and "tablecloth" not in r.extra


# --------------------------------------------------------------------------- exports of frames that do not add up


def test_coco_and_bop_refuse_a_label_whose_size_differs_from_its_image(tmp_path, capsys):
    root = tmp_path / "ds"
    build_dataset(root)
    small = root / "validation" / "rgb" / "000003.png"
    write_png(small, np.zeros((24, 32, 3), np.uint8))
    tamper_rows(root, "validation", lambda r: {**r, "sha256": {**r["sha256"], "rgb": sha256_file(small)}}
                if r["index"] == "000003" else r)
    for fmt, out in ((["-f", "coco"], tmp_path / "c.json"), (["-f", "bop"], tmp_path / "bop")):
        code, err = run_main(["export", root, *fmt, "-o", out, "--no-progress"], capsys)
        assert code == 1 and "is 64x48 but the frame's rgb" in err and "is 32x24" in err, err
        assert not out.exists()  # every frame checked before anything is written


def test_exports_refuse_label_values_outside_the_classes(tmp_path, capsys):
    root = tmp_path / "ds"
    build_dataset(root)
    label = root / "validation" / "label" / "000003.png"
    bad = np.zeros((48, 64), np.uint8)
    bad[5:9, 5:9] = 7
    write_label_png(label, bad)
    tamper_rows(root, "validation", lambda r: {**r, "sha256": {**r["sha256"], "label": sha256_file(label)}}
                if r["index"] == "000003" else r)
    for mode in ("class", "instance"):
        code, err = run_main(["export", root, "-f", "coco", "-m", mode, "-o", tmp_path / "c.json", "--no-progress"],
                             capsys)
        assert code == 1 and "label values [7] outside [0, 1, 2, 3]" in err and str(label) in err, err
    assert not (tmp_path / "c.json").exists()


def test_a_card_camera_of_the_wrong_types_is_refused_by_check_and_export(tmp_path, capsys):
    from chocaff.dataset.check import check_dataset

    root = tmp_path / "ds"
    build_dataset(root, config={"intrinsics": {**CAMERA, "width": 64, "height": 48, "fx": True}})
    problems = [e.problem for e in check_dataset(root).errors]
    assert any("config.intrinsics" in p and "'fx': expected a finite number, found True" in p for p in problems), problems
    code, err = run_main(["export", root, "-f", "bop", "-o", tmp_path / "bop", "--no-progress"], capsys)
    assert code == 1 and "'fx': expected a finite number, found True" in err


@pytest.mark.parametrize("value", [[0, 0, True], ["1", 0, 0], "001"])
def test_override_vectors_of_the_wrong_type_are_refused(tmp_path, value):
    from chocaff.mesh.overrides import read_overrides

    path = tmp_path / "ov.json"
    path.write_text(json.dumps({"override": [{"plane": {"point": [0, 0, 0.05], "normal": value}, "label": "contain"}]}))
    with pytest.raises(ChocaffError, match="expected three finite numbers") as info:
        read_overrides(path)
    assert str(path) in str(info.value)
