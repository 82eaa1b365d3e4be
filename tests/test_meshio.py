"""Reading user meshes: formats, scenes, UVs/materials, up-axis and unit conversions, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh
from typer.testing import CliRunner

import label_fixtures as fx
from chocaff.cli import app
from chocaff.core.classes import Category
from chocaff.core.errors import ChocaffError
from chocaff.mesh.meshio import detect_up, read_mesh, rotated, unit_scale

Y_UP = np.array([[1, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]], float)  # z-up -> y-up


@pytest.fixture(scope="module")
def cup():
    return fx.boolean_cup().mesh


@pytest.mark.parametrize("suffix", ["obj", "ply", "stl", "off", "glb", "gltf"])
def test_formats_keep_geometry(tmp_path, cup, suffix):
    path = tmp_path / f"cup.{suffix}"
    cup.export(path)
    loaded = read_mesh(path, category="nonstem")
    assert len(loaded.mesh.faces) == len(cup.faces)
    np.testing.assert_allclose(loaded.mesh.bounds, cup.bounds, atol=1e-6)
    assert loaded.conversion["changed"] is False
    assert len(loaded.sha256) == 64


def test_vertices_kept_exactly_without_conversion(tmp_path, cup):
    unwelded = fx.unweld(fx.Fixture("c", cup, np.ones(len(cup.faces), np.uint8))).mesh
    path = tmp_path / "c.ply"
    unwelded.export(path)
    loaded = read_mesh(path)
    # PLY stores float32; beyond that nothing moves and nothing is welded
    np.testing.assert_array_equal(loaded.mesh.vertices, unwelded.vertices.astype(np.float32))
    np.testing.assert_array_equal(loaded.mesh.faces, unwelded.faces)  # no reordering


def test_scene_is_concatenated_with_transforms(tmp_path):
    a = trimesh.creation.box((0.1, 0.1, 0.1))
    b = trimesh.creation.icosphere(radius=0.02)
    scene = trimesh.Scene()
    scene.add_geometry(a, node_name="a")
    t = np.eye(4)
    t[:3, 3] = (0.3, 0, 0)
    scene.add_geometry(b, node_name="b", transform=t)
    path = tmp_path / "scene.glb"
    scene.export(path)
    loaded = read_mesh(path, category="box")
    assert len(loaded.mesh.faces) == len(a.faces) + len(b.faces)
    assert loaded.mesh.bounds[1, 0] == pytest.approx(0.32, abs=1e-6)


def test_uvs_and_material_kept(tmp_path, cup):
    mesh = cup.copy()
    uv = np.random.default_rng(0).random((len(mesh.vertices), 2))
    mat = trimesh.visual.material.PBRMaterial(baseColorFactor=[0.2, 0.4, 0.9, 0.3], metallicFactor=0.0, roughnessFactor=0.1)
    mesh.visual = trimesh.visual.TextureVisuals(uv=uv, material=mat)
    path = tmp_path / "glass.glb"
    mesh.export(path)
    loaded = read_mesh(path)
    assert loaded.mesh.visual.uv is not None and len(loaded.mesh.visual.uv) == len(loaded.mesh.vertices)
    m = loaded.material
    assert m["kind"] == "glass" and m["opacity"] == pytest.approx(0.3, abs=0.01)
    assert m["base_color"] == pytest.approx([0.2, 0.4, 0.9], abs=0.01)


def test_usd_input_with_stage_units_and_up_axis(tmp_path, cup):
    from pxr import Gf, Usd, UsdGeom

    path = tmp_path / "cup_yup_cm.usda"
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 0.01)
    xf = UsdGeom.Xform.Define(stage, "/world")
    xf.AddTranslateOp().Set(Gf.Vec3d(0, 0, 0))
    m = UsdGeom.Mesh.Define(stage, "/world/cup")
    v = trimesh.transform_points(cup.vertices, Y_UP) * 100.0  # y-up centimetres
    m.CreatePointsAttr(v.tolist())
    m.CreateFaceVertexCountsAttr([3] * len(cup.faces))
    m.CreateFaceVertexIndicesAttr(cup.faces.reshape(-1).tolist())
    stage.Save()
    plain = read_mesh(path)
    assert plain.mesh.extents[1] == pytest.approx(cup.extents[2] * 100, rel=1e-5)  # kept as is
    auto = read_mesh(path, category="nonstem", up="auto", unit="auto")
    assert auto.conversion["up"] == "y" and auto.conversion["scale"] == pytest.approx(0.01)
    np.testing.assert_allclose(auto.mesh.bounds, cup.bounds, atol=1e-6)


def test_up_and_unit_conversion(tmp_path, cup):
    mesh = cup.copy()
    mesh.apply_transform(Y_UP)
    mesh.apply_scale(1000.0)
    path = tmp_path / "cup_yup_mm.obj"
    mesh.export(path)
    explicit = read_mesh(path, up="y", unit="mm")
    np.testing.assert_allclose(explicit.mesh.bounds, cup.bounds, atol=1e-6)
    auto = read_mesh(path, category=Category.NONSTEM, up="auto", unit="auto")
    assert auto.conversion["up"] == "y" and auto.conversion["scale"] == 0.001
    assert auto.conversion["changed"] is True
    np.testing.assert_allclose(auto.mesh.bounds, cup.bounds, atol=1e-6)


@pytest.mark.parametrize("axis", ["x", "-x", "y", "-y", "z", "-z"])
def test_rotations_take_axis_to_up_and_detect_up_finds_it(cup, axis):
    # build a cup whose opening points along `axis`, then undo it
    from chocaff.mesh.meshio import _TO_Z_UP

    t = np.eye(4)
    t[:3, :3] = _TO_Z_UP[axis].T  # z-up -> opening along axis
    tilted = cup.copy()
    tilted.apply_transform(t)
    back = rotated(tilted, axis)
    np.testing.assert_allclose(back.vertices, cup.vertices, atol=1e-9)
    found, scores = detect_up(tilted, Category.NONSTEM, prior="z")
    assert found == axis, scores


def test_unit_heuristic():
    m = trimesh.creation.box((0.1, 0.1, 0.2))
    assert unit_scale("auto", m, None)[0] == 1.0
    m.apply_scale(100)
    assert unit_scale("auto", m, None)[0] == 0.01
    m.apply_scale(10)
    assert unit_scale("auto", m, None)[0] == 0.001
    assert unit_scale("cm", m, None)[0] == 0.01


def test_gltf_box_auto_up_uses_format_convention(tmp_path):
    box = trimesh.creation.box((0.06, 0.2, 0.1))  # tall along y, as a y-up file would store it
    path = tmp_path / "box.glb"
    box.export(path)
    loaded = read_mesh(path, category="box", up="auto")
    assert loaded.conversion["up"] == "y"
    assert loaded.mesh.extents[2] == pytest.approx(0.2)


# ----------------------------------------------------------------------------- bad input


def test_missing_and_empty_and_garbage(tmp_path):
    with pytest.raises(ChocaffError, match="nope.obj: file not found"):
        read_mesh(tmp_path / "nope.obj")
    empty = tmp_path / "empty.stl"
    empty.write_bytes(b"")
    with pytest.raises(ChocaffError, match="empty.stl: file is empty"):
        read_mesh(empty)
    garbage = tmp_path / "garbage.ply"
    garbage.write_bytes(b"\x00\x01 this is not a ply file at all")
    with pytest.raises(ChocaffError, match="garbage.ply"):
        read_mesh(garbage)
    unknown = tmp_path / "mesh.xyz123"
    unknown.write_text("1 2 3\n")
    with pytest.raises(ChocaffError, match="mesh.xyz123"):
        read_mesh(unknown)
    bad_usd = tmp_path / "bad.usda"
    bad_usd.write_text("#usda 1.0\n(((( broken")
    with pytest.raises(ChocaffError, match="bad.usda"):
        read_mesh(bad_usd)


def test_no_faces(tmp_path):
    path = tmp_path / "points.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    with pytest.raises(ChocaffError, match="points.obj: no triangles"):
        read_mesh(path)


def test_nan_coordinates(tmp_path):
    path = tmp_path / "nan.obj"
    path.write_text("v 0 0 0\nv nan 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 3 4\n")
    with pytest.raises(ChocaffError, match="nan.obj: .*NaN"):
        read_mesh(path)


def test_only_degenerate_faces(tmp_path):
    path = tmp_path / "flat.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nv 3 0 0\nf 1 2 3\nf 2 3 4\n")
    with pytest.raises(ChocaffError, match="flat.obj: all 2 faces are degenerate"):
        read_mesh(path)


def test_bad_options(tmp_path, cup):
    path = tmp_path / "c.stl"
    cup.export(path)
    with pytest.raises(ChocaffError, match="c.stl: unknown category 'bottle'"):
        read_mesh(path, category="bottle")
    with pytest.raises(ChocaffError, match="unknown up axis"):
        read_mesh(path, up="w")
    with pytest.raises(ChocaffError, match="unknown unit"):
        read_mesh(path, unit="inch")


# --------------------------------------------------------------------------- a silent fallback made visible:
# parts whose UVs cannot be kept are merged without them, with a warning that label-mesh prints and records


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
