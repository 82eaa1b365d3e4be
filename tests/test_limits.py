"""Ids, image sizes, frame counts and worker counts have stated limits (chocaff.core.limits), checked up front
from what the user (or a file) gave, with the limit in the one-line message: before any allocation of that
size and before anything is written.

The oracle is the limit table in the README's "Safety" section and CHOC's formats: six-digit frame numbers,
a dense object table indexed by id, grasp ids 6 x id + 0..5."""

from __future__ import annotations

import json
import shutil
import struct
import zlib
from pathlib import Path

import pytest

from _dataset_factory import build_dataset
from chocaff.core.errors import ChocaffError
from cli_main import run_main

TESTS = Path(__file__).resolve().parent
SAMPLE = TESTS / "data" / "choc-sample"
HUGE_ID = 1_000_000_000_000


def test_the_limits_are_what_chocs_formats_hold():
    from chocaff.core import limits

    assert limits.MAX_FRAMES == 999_999  # six digits
    assert limits.MAX_GRASP_ID == 6 * limits.MAX_OBJECT_ID + 5 <= 999_999  # grasp ids keep six digits too
    assert limits.MAX_OBJECT_ID + 1 <= 999_999  # BOP obj ids (id + 1) fit obj_NNNNNN.ply
    assert limits.MAX_SIDE ** 2 <= limits.MAX_IMAGE_PIXELS


# --------------------------------------------------------------------------- object and grasp ids


def _cup_mesh(path: Path) -> Path:
    import trimesh

    wall = trimesh.creation.annulus(r_min=0.03, r_max=0.033, height=0.1)
    base = trimesh.creation.cylinder(radius=0.033, height=0.005)
    base.apply_translation([0, 0, -0.0475])
    cup = trimesh.util.concatenate([wall, base])
    cup.apply_translation([0, 0, 0.05])
    cup.export(path)
    return path


def test_label_mesh_refuses_an_object_id_beyond_the_limit(tmp_path, capsys):
    src = _cup_mesh(tmp_path / "cup.ply")
    code, err = run_main(["label-mesh", src, "-c", "nonstem", "--object-id", HUGE_ID, "-o", tmp_path / "cup.usdc"],
                         capsys)
    assert code == 1 and "--object-id must be within 0..99,999" in err and "1,000,000,000,000" in err
    assert not (tmp_path / "cup.usdc").exists()


def test_a_library_file_recording_a_huge_id_is_refused_before_any_table_is_built(tmp_path):
    """`render --objects` on such a file built a dense object table of that many rows (killed at 20.6 GB)."""
    from chocaff.mesh.label_library import read_label_library
    from chocaff.mesh.labelled import LabelledMesh
    from chocaff.mesh.library import generate
    from chocaff.mesh.usd_io import write_labelled_usd

    g = generate(1)
    objs = tmp_path / "objs"
    objs.mkdir()
    write_labelled_usd(objs / "big.usdc", LabelledMesh(g.mesh, g.truth_labels, g.spec.category, HUGE_ID, "big", {}),
                       source_name="t", source_sha256="0" * 64, method={"kind": "construction"})
    with pytest.raises(ChocaffError, match="within 0..99,999") as info:
        read_label_library(objs, unnumbered_ok=True)
    assert str(objs / "big.usdc") in str(info.value)
    mapping = tmp_path / "map.json"
    mapping.write_text(json.dumps({str(HUGE_ID): "objs/big.usdc"}))
    with pytest.raises(ChocaffError, match="within 0..99,999"):
        read_label_library(mapping)


@pytest.mark.parametrize("field, value", [("object_id", 100_000), ("grasp_id", 600_000)])
def test_annotation_ids_beyond_the_limit_are_refused(field, value):
    from chocaff.choc.poses import annotation_from_json

    doc = {"background_id": "000000.png", "flip_box": False, "grasp_id": 3, "location_xyz": [0, 0, 0.5],
           "object_id": 0, "pose_quaternion_wxyz": [1, 0, 0, 0], field: value}
    with pytest.raises(ChocaffError, match=f"'{field}' must be within 0..") as info:
        annotation_from_json(doc, "a.json")
    assert f"{value:,}" in str(info.value)


def test_grasp_and_object_table_ids_beyond_the_limit_are_refused():
    from chocaff.choc.tables import parse_angle_table, parse_grasp_table, parse_object_table

    row = {"id": 0, "object_id": 0, "hand_side": 0, "grasp_type": 1, "alignment_angle": 0.0}
    with pytest.raises(ChocaffError, match="grasp id must be within 0..599,999"):
        parse_grasp_table({"grasps": [{**row, "id": 10 ** 9}]}, Path("g.json"))
    with pytest.raises(ChocaffError, match="object_id must be within 0..99,999"):
        parse_grasp_table({"grasps": [{**row, "object_id": 10 ** 9}]}, Path("g.json"))
    with pytest.raises(ChocaffError, match="within 0..599,999"):
        parse_angle_table({str(10 ** 9): 0.1}, Path("a.json"))
    with pytest.raises(ChocaffError, match="id must be within 0..99,999"):
        parse_object_table({"objects": [{"id": 10 ** 9, "category": 0}]}, Path("o.json"))


# --------------------------------------------------------------------------- frames


def test_frames_per_pair_beyond_the_limit_is_one_line_even_with_a_small_limit(tmp_path, capsys):
    """0.2 planned every frame before --limit cut the plan (MemoryError)."""
    out = tmp_path / "out"
    code, err = run_main(["render", "--out", out, "--frames-per-pair", "100000000", "--limit", "2", "--no-progress"],
                         capsys)
    assert code == 1 and "--frames-per-pair must be within 1..999,999" in err and "six digits" in err
    assert not out.exists()
    code, err = run_main(["render", "--out", out, "--limit", "5000000", "--no-progress"], capsys)
    assert code == 1 and "--limit must be within 1..999,999" in err


def test_the_plan_stops_at_the_limit_and_its_total_must_fit_six_digits():
    from chocaff.scene.sampler import plan_frames

    pairs = [(i % 48, f"{i:06d}.png", "training") for i in range(3000)]
    grasps = {i: [6 * i, 6 * i + 1] for i in range(48)}
    few = plan_frames(pairs, grasps, frames_per_pair=999_999, table_top_fraction=0.25, limit=3)
    assert [f.index for f in few] == ["000001", "000002", "000003"]
    # the same first frames as an unlimited plan (the limit only cuts it)
    full = plan_frames(pairs[:1], grasps, frames_per_pair=10, table_top_fraction=0.25)
    assert plan_frames(pairs[:1], grasps, frames_per_pair=10, table_top_fraction=0.25, limit=4) == full[:4]
    with pytest.raises(ChocaffError, match="3,000 .* pairs x 1,000 frames per pair = 3,000,000 frames, more than the 999,999"):
        plan_frames(pairs, grasps, frames_per_pair=1000, table_top_fraction=0.25)


def test_workers_beyond_the_limit_are_refused(tmp_path, capsys):
    src = tmp_path / "ds"
    build_dataset(src)
    for args in (["render", "--out", tmp_path / "o", "-j", "100000", "--limit", "1"],
                 ["check", src, "-j", "100000", "--no-progress"],
                 ["crop", src, "--out", tmp_path / "c", "-j", "100000", "--no-progress"],
                 ["export", src, "-f", "bop", "-o", tmp_path / "b", "-j", "100000", "--no-progress"]):
        code, err = run_main(args, capsys)
        assert code == 1 and "--workers must be within 1..512" in err, (args, err)


# --------------------------------------------------------------------------- image sizes


def test_crop_size_beyond_the_limit_is_one_line(tmp_path, capsys):
    src = tmp_path / "ds"
    build_dataset(src)
    code, err = run_main(["crop", src, "--out", tmp_path / "c", "--size", "30000", "--no-progress"], capsys)
    assert code == 1 and "--size must be within 8..8,192" in err and "30,000" in err
    assert not (tmp_path / "c").exists()


@pytest.mark.train
def test_train_size_beyond_the_limit_is_one_line(tmp_path, capsys):
    pytest.importorskip("torch")
    src = tmp_path / "ds"
    build_dataset(src)
    for option, value, limit in (("--size", "65536", "8,192"), ("--crop", "65536", "8,192"),
                                 ("--batch-size", "100000000", "4,096")):
        code, err = run_main(["train", src, "--out", tmp_path / "run", option, value, "--no-progress"], capsys)
        assert code == 1 and f"{option} must be within" in err and limit in err, err
    assert not (tmp_path / "run").exists()


def test_a_camera_file_beyond_the_limit_is_refused(tmp_path):
    from chocaff.core.camera import read_intrinsics

    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps({"fx": 600, "fy": 600, "cx": 50000, "cy": 40, "width": 100000, "height": 80}))
    with pytest.raises(ChocaffError, match="100000x80 is not an image size within 1..8192") as info:
        read_intrinsics(cam)
    assert str(cam) in str(info.value)


def _png_header(w: int, h: int) -> bytes:
    """A small well-formed PNG claiming w x h RGB pixels."""
    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 1000)) + chunk(b"IEND", b"")


def test_render_choc_refuses_photos_beyond_the_limit_before_rendering(tmp_path, capsys):
    """The camera comes from the photo's header; a 20000x15000 photo (300 Mpixel) must not reach the GL."""
    from chocaff.choc.layout import frame_path

    root = tmp_path / "choc"
    for kind in ("annotations", "mask"):
        src = frame_path(SAMPLE, kind, 251)
        dst = frame_path(root, kind, 251)
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(src, dst)
    rgb = frame_path(root, "rgb", 251)
    rgb.parent.mkdir(parents=True, exist_ok=True)
    rgb.write_bytes(_png_header(20000, 15000))
    from chocaff.core.assets import cad_labels_dir

    out = tmp_path / "out"
    code, err = run_main(["render", "--choc", root, "--labels", cad_labels_dir(), "--out", out, "-j", "1",
                          "--no-progress"], capsys)
    assert code == 1 and "20000x15000 is not an image size within 1..8192" in err and str(rgb) in err
    assert not out.exists()
