"""A scan keeps its own texture: OBJ + MTL + image and GLB files made here, labelled by `label-mesh`, carry the
image into the USD (a PNG beside it, its sha256 in the provenance, a UsdUVTexture feeding the PreviewSurface),
and both RGB backends draw it on the right faces.

Oracle: a box whose +x half of the faces maps into the red half of a two-colour texture and whose -x half
maps into the blue half (the OBJ and its MTL are written by hand here, not by trimesh); a camera looking at
the +x side must see red, one looking at the -x side blue; a missing image is one warning line naming it.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image
from typer.testing import CliRunner

from chocaff.cli import app
from chocaff.core.images import sha256_file
from renderers.cycles.client import find_blender_python

PHOTOS = Path(__file__).parent / "data" / "backgrounds"  # test photos with their own tables (not the default set)

RED, BLUE = (200, 20, 15), (20, 30, 210)
needs_blender = pytest.mark.skipif(
    find_blender_python() is None and os.environ.get("CI") != "true",
    reason="no Blender Python environment (run `chocaff setup-cycles` or set CHOCAFF_BLENDER_PYTHON)")
W, D, H = 0.06, 0.05, 0.10


def _texture(path: Path) -> None:
    img = np.zeros((16, 32, 3), np.uint8)
    img[:, :16] = RED
    img[:, 16:] = BLUE
    Image.fromarray(img).save(path)


def _split_box() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A closed W x D x H box standing on z = 0, subdivided once so that no face straddles x = 0 (each lies
    wholly on one side), and per corner UVs: inside the red half (u < 0.5) for faces with x > 0, else blue."""
    both = trimesh.creation.box(extents=[W, D, H]).subdivide()
    both.apply_translation([0, 0, H / 2])
    v, f = np.asarray(both.vertices), np.asarray(both.faces)
    cx = v[f].mean(axis=1)[:, 0]
    corner_uv = np.stack([[[(0.05 if cx[k] > 0 else 0.55) + 0.4 * (v[i, 1] / D + 0.5), 0.1 + 0.8 * v[i, 2] / H]
                           for i in face] for k, face in enumerate(f)])
    return v, f, corner_uv


def write_obj(folder: Path, *, image: str = "paint.png") -> Path:
    """A textured OBJ + MTL + PNG written by hand (vt per corner, `map_Kd`)."""
    v, f, uv = _split_box()
    lines = ["mtllib box.mtl", "usemtl paint"]
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in v]
    lines += [f"vt {a:.6f} {b:.6f}" for a, b in uv.reshape(-1, 2)]
    lines += [f"f {a + 1}/{3 * k + 1} {b + 1}/{3 * k + 2} {c + 1}/{3 * k + 3}" for k, (a, b, c) in enumerate(f)]
    (folder / "box.obj").write_text("\n".join(lines) + "\n")
    (folder / "box.mtl").write_text(f"newmtl paint\nKd 0.8 0.8 0.8\nmap_Kd {image}\n")
    _texture(folder / "paint.png")
    return folder / "box.obj"


def write_glb(folder: Path) -> Path:
    """The same box as a GLB with a PBR base-colour texture (glTF's y-up frame: z becomes y)."""
    v, f, uv = _split_box()
    verts = v[f].reshape(-1, 3)
    faces = np.arange(len(verts)).reshape(-1, 3)
    img = Image.open(_texture_path(folder))
    mat = trimesh.visual.material.PBRMaterial(baseColorTexture=img, baseColorFactor=[255, 255, 255, 255])
    mesh = trimesh.Trimesh(verts @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]]).T, faces, process=False,
                           visual=trimesh.visual.TextureVisuals(uv=uv.reshape(-1, 2), material=mat))
    path = folder / "box.glb"
    mesh.export(path)
    return path


def _texture_path(folder: Path) -> Path:
    p = folder / "paint_glb.png"
    _texture(p)
    return p


def _label(src: Path, out: Path, *extra: str):
    res = CliRunner().invoke(app, ["label-mesh", str(src), "--category", "box", "-o", str(out), *extra])
    assert res.exit_code == 0, res.output
    return res


@pytest.mark.parametrize("kind", ["obj", "glb"])
def test_label_mesh_keeps_the_texture_and_records_it(tmp_path, kind):
    from pxr import Usd, UsdShade

    from chocaff.mesh.textures import maps_of
    from chocaff.mesh.usd_io import read_labelled_usd, read_usd_info

    src = write_obj(tmp_path) if kind == "obj" else write_glb(tmp_path)
    out = tmp_path / "lab" / "box.usdc"
    out.parent.mkdir()
    res = _label(src, out, *(["--up", "y"] if kind == "glb" else []))
    assert "texture base_color" in res.output
    png = out.parent / "box.base_color.png"
    assert png.is_file()
    info = read_usd_info(out)
    rec = info["material"]["textures"]["base_color"]
    assert rec["file"] == png.name and rec["sha256"] == sha256_file(png)
    # a UsdUVTexture on `st` feeds the PreviewSurface's diffuseColor: any USD tool shows the texture
    stage = Usd.Stage.Open(str(out))
    shader = UsdShade.Shader(stage.GetPrimAtPath(f"/{stage.GetDefaultPrim().GetName()}/Looks/material/base_color_texture"))
    assert shader.GetIdAttr().Get() == "UsdUVTexture"
    assert Path(shader.GetInput("file").Get().resolvedPath).resolve() == png.resolve()
    # read back: the image on the mesh's UVs, and a face on the +x side samples red, one on -x blue
    lm = read_labelled_usd(out)
    img = maps_of(lm.mesh)["base_color"]
    uv = lm.mesh.visual.uv
    centres = lm.mesh.triangles_center
    for sign, colour in ((1, RED), (-1, BLUE)):
        face = int(np.argmax(sign * centres[:, 0]))
        u, v = uv[lm.mesh.faces[face]].mean(axis=0)
        px = img[int((1 - v) * img.shape[0]), int(u * img.shape[1])]
        assert np.abs(px.astype(int) - colour).max() <= 2, (sign, px)


def test_missing_texture_is_one_warning_line_naming_the_file(tmp_path):
    src = write_obj(tmp_path, image="gone.png")
    res = CliRunner().invoke(app, ["label-mesh", str(src), "--category", "box", "-o", str(tmp_path / "b.usdc")])
    assert res.exit_code == 0, res.output
    lines = [ln for ln in res.output.splitlines() if "gone.png" in ln]
    assert len(lines) == 1 and lines[0].startswith("warning:") and "missing" in lines[0], res.output
    assert not (tmp_path / "b.base_color.png").exists()


def _camera_looking_at(side: int) -> np.ndarray:
    """camera_from_mesh (OpenGL camera: looking down -z) for a camera 0.4 m out along `side` * x, box centred."""
    # the camera's -z axis points from (side*0.4, 0, H/2) to the box: world -side*x
    z = np.array([side, 0.0, 0.0])
    y = np.array([0.0, 0.0, 1.0])
    x = np.cross(y, z)
    world_from_cam = np.eye(4)
    world_from_cam[:3, :3] = np.stack([x, y, z], axis=1)
    world_from_cam[:3, 3] = [side * 0.4, 0.0, H / 2]
    return np.linalg.inv(world_from_cam)


def _box_usd(tmp_path: Path) -> Path:
    out = tmp_path / "lab" / "box.usdc"
    out.parent.mkdir(exist_ok=True)
    _label(write_obj(tmp_path), out)
    return out


def _assert_sides(images: dict[int, np.ndarray]) -> None:
    for side, colour in ((1, RED), (-1, BLUE)):
        rgba = images[side]
        obj = rgba[:, :, 3] == 255
        assert obj.sum() > 200, side
        mean = rgba[obj][:, :3].astype(float).mean(axis=0)
        want = int(np.argmax(colour))
        other = 2 if want == 0 else 0
        assert mean[want] > 2.5 * mean[other] + 20, (side, mean)  # the texture's colour, on its own side


def test_raster_draws_the_texture_on_the_right_faces(tmp_path):
    from chocaff.core.camera import Intrinsics
    from chocaff.mesh.usd_io import read_labelled_usd
    from chocaff.scene.lighting import draw_flat_lighting
    from chocaff.scene.materials import rgb_item
    from renderers.rgb_renderer import RgbRenderer

    lm = read_labelled_usd(_box_usd(tmp_path))
    k = Intrinsics(fx=200.0, fy=200.0, cx=40.0, cy=30.0, width=80, height=60)
    r = RgbRenderer(k)
    try:
        light = draw_flat_lighting(np.random.default_rng(0))
        images = {side: r.render([rgb_item("object:box", lm.mesh, _camera_looking_at(side), lm.meta["material"])],
                                 light) for side in (1, -1)}
    finally:
        r.close()
    _assert_sides(images)


@pytest.mark.parametrize("renderer", ["raster", pytest.param("cycles", marks=needs_blender)])
def test_render_objects_draws_a_scan_texture_in_the_frames(tmp_path, renderer):
    """`render --objects` with a textured scan (table-top, so the object is seen whole): its object pixels take
    the texture's two colours, never the grey of an untextured USD, in raster and in Cycles."""
    from chocaff.core.camera import CHOC_INTRINSICS
    from chocaff.render.cycles import CyclesOptions
    from chocaff.core.images import read_image
    from chocaff.render.config import RenderConfig, RunOptions
    from chocaff.render.new import run_new_full
    from chocaff.scene.look import Look

    usd = _box_usd(tmp_path)
    cfg = RenderConfig(objects=usd.parent, frames_per_pair=1, table_top_fraction=1.0, backgrounds=PHOTOS, background_names=("000000.png",),
                       intrinsics=CHOC_INTRINSICS.with_size(160, 120), randomise=False, tablecloth=False,
                       distractors=False, second_hand=False, protocol=str(_protocol(tmp_path)),
                       look=Look(camera=Look().camera.off()), renderer=renderer,
                       cycles=CyclesOptions(samples=4, denoise=False) if renderer == "cycles" else None)
    run = run_new_full(cfg, RunOptions(out=tmp_path / "out", workers=1, progress=False, contact_sheet=False))
    assert not run.result.failures
    rec = run.result.records[0]
    rgb = read_image(tmp_path / "out" / rec.files["rgb"], mode="rgb").astype(int)
    mask = read_image(tmp_path / "out" / rec.files["mask"], mode="grey") > 0
    px = rgb[mask]
    assert len(px) > 50
    red = (px[:, 0] > px[:, 2] + 40).mean()
    blue = (px[:, 2] > px[:, 0] + 40).mean()
    assert red + blue > 0.8, (red, blue)  # the texture's colours, never the 0.8 grey of an untextured USD


def _protocol(tmp_path: Path) -> Path:
    p = tmp_path / "p.toml"
    p.write_text('name = "scan"\ndescription = "one scan"\n[universe]\nobjects = { range = [1000, 1001] }\n'
                 '[[split]]\nname = "training"\nobjects = "all"\nbackgrounds = "all"\n')
    return p


def _scan_config(tmp_path: Path, usd: Path, **kw):
    from chocaff.core.camera import CHOC_INTRINSICS
    from chocaff.render.config import RenderConfig
    from chocaff.scene.look import Look

    return RenderConfig(objects=usd.parent, frames_per_pair=1, table_top_fraction=1.0, backgrounds=PHOTOS, background_names=("000000.png",),
                        intrinsics=CHOC_INTRINSICS.with_size(96, 72), randomise=False, tablecloth=False,
                        distractors=False, second_hand=False, protocol=str(_protocol(tmp_path)),
                        look=Look(camera=Look().camera.off()), **kw)


def test_a_missing_texture_is_a_note_in_auto_and_an_error_in_scan_mode(tmp_path):
    from chocaff.core.errors import ChocaffError
    from chocaff.render.inputs import resolve_inputs

    usd = _box_usd(tmp_path)
    png = usd.parent / "box.base_color.png"
    png.unlink()
    notes = [n for n in resolve_inputs(_scan_config(tmp_path, usd)).notes if "base_color.png" in n]
    assert len(notes) == 1 and str(png) in notes[0] and "missing" in notes[0], notes
    with pytest.raises(ChocaffError, match="box.base_color.png"):
        resolve_inputs(_scan_config(tmp_path, usd, materials="scan"))
    assert not [n for n in resolve_inputs(_scan_config(tmp_path, usd, materials="random")).notes
                if "base_color.png" in n]
    with pytest.raises(ChocaffError, match="--materials"):
        _scan_config(tmp_path, usd, materials="shiny")


def test_random_materials_change_the_rgb_only(tmp_path):
    """`--materials random` draws another material from the frame's own stream: labels, masks and depth stay
    byte-identical, the RGB changes, and the same seed gives the same frame."""
    from chocaff.render.config import RunOptions
    from chocaff.render.new import run_new_full

    usd = _box_usd(tmp_path)
    outs = {}
    for name, mode in (("auto", "auto"), ("random", "random"), ("again", "random")):
        run = run_new_full(_scan_config(tmp_path, usd, materials=mode),
                           RunOptions(out=tmp_path / name, workers=1, progress=False, contact_sheet=False))
        assert not run.result.failures
        outs[name] = run.result.records[0].files
    def read(name, kind):
        return (tmp_path / name / outs[name][kind]).read_bytes()
    for kind in ("label", "mask", "depth"):
        assert read("auto", kind) == read("random", kind), kind
    assert read("auto", "rgb") != read("random", "rgb")
    assert read("random", "rgb") == read("again", "rgb")


def test_random_material_variants_are_a_pure_function_of_category_and_variant():
    from chocaff.core.classes import Category
    from chocaff.scene.random_material import VARIANTS, draw_material, variant_material

    for cat in Category:
        mats = [variant_material(cat, v) for v in range(VARIANTS)]
        assert mats == [variant_material(cat, v) for v in range(VARIANTS)]
        assert len({json.dumps(m, sort_keys=True) for m in mats}) > VARIANTS // 2
        if cat is Category.BOX:
            assert all(m["kind"] == "cardboard" and "texture" in m for m in mats)
    rng = np.random.default_rng(0)
    assert draw_material(rng, Category.STEM)["kind"] in ("glass", "plastic", "metal")


def test_normal_and_roughness_maps_travel_with_the_base_colour(tmp_path):
    """A GLB's normalTexture and metallicRoughnessTexture (roughness in G) come out of label-mesh as their own PNGs
    and shaders, and the drawn surface carries them (both backends read Surface.normal_texture/roughness_texture)."""
    from pxr import Usd, UsdShade

    from chocaff.mesh.usd_io import read_labelled_usd, read_usd_info
    from chocaff.scene.materials import surface_of

    v, f, uv = _split_box()
    verts = v[f].reshape(-1, 3)
    normal = np.zeros((8, 8, 3), np.uint8)
    normal[:] = (128, 128, 255)  # flat
    mr = np.zeros((8, 8, 3), np.uint8)
    mr[:, :, 1] = 200  # roughness 0.78
    mat = trimesh.visual.material.PBRMaterial(baseColorTexture=Image.open(_texture_path(tmp_path)),
                                              normalTexture=Image.fromarray(normal),
                                              metallicRoughnessTexture=Image.fromarray(mr))
    mesh = trimesh.Trimesh(verts, np.arange(len(verts)).reshape(-1, 3), process=False,
                           visual=trimesh.visual.TextureVisuals(uv=uv.reshape(-1, 2), material=mat))
    mesh.export(tmp_path / "maps.glb")
    out = tmp_path / "maps.usda"
    _label(tmp_path / "maps.glb", out, "--up", "z")
    maps = read_usd_info(out)["material"]["textures"]
    assert set(maps) == {"base_color", "normal", "roughness"}
    stage = Usd.Stage.Open(str(out))
    surface = UsdShade.Shader(stage.GetPrimAtPath(f"/{stage.GetDefaultPrim().GetName()}/Looks/material/PreviewSurface"))
    for name in ("diffuseColor", "normal", "roughness"):
        assert surface.GetInput(name).HasConnectedSource(), name
    lm = read_labelled_usd(out)
    _, s = surface_of("k", lm.mesh, lm.meta["material"])
    assert s.texture is not None and s.normal_texture is not None and s.roughness_texture is not None
    assert int(np.median(s.roughness_texture)) == 200 and tuple(s.normal_texture[0, 0]) == (128, 128, 255)


@needs_blender
def test_cycles_draws_the_texture_on_the_right_faces(tmp_path):
    """The same two views as the raster test, through Cycles (the worker gets the scan's own image and UVs)."""
    from chocaff.core.camera import Intrinsics
    from chocaff.mesh.usd_io import read_labelled_usd
    from chocaff.render.cycles import CyclesBackend, CyclesOptions, layers_from_passes
    from chocaff.scene.frame import FrameMesh
    from chocaff.scene.lighting import draw_flat_lighting
    from test_cycles import _frame

    lm = read_labelled_usd(_box_usd(tmp_path))
    k = Intrinsics(fx=200.0, fy=200.0, cx=40.0, cy=30.0, width=80, height=60)
    light = draw_flat_lighting(np.random.default_rng(0))
    cycles = CyclesBackend(CyclesOptions(samples=8, denoise=False), 1)
    try:
        images = {}
        for side in (1, -1):
            frame = _frame([FrameMesh("object:box", "object", lm.mesh, _camera_looking_at(side), 1,
                                      material=lm.meta["material"])], light, k=k)
            images[side] = layers_from_passes(cycles.render(frame).passes, frame.photo)[0]
    finally:
        cycles.close()
    _assert_sides(images)


def test_a_usd_input_with_a_uvtexture_keeps_it(tmp_path):
    """label-mesh on a USD whose PreviewSurface reads a UsdUVTexture (here: a labelled USD, relabelled into another
    folder): the image is found through the shader network and written beside the new file."""
    from chocaff.mesh.usd_io import read_usd_info

    first = _box_usd(tmp_path)
    again = tmp_path / "again" / "box2.usdc"
    again.parent.mkdir()
    _label(first, again)
    rec = read_usd_info(again)["material"]["textures"]["base_color"]
    assert rec["file"] == "box2.base_color.png" and (again.parent / rec["file"]).is_file()
    assert rec["sha256"] == read_usd_info(first)["material"]["textures"]["base_color"]["sha256"]  # same pixels
