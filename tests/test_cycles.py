"""`chocaff render --renderer cycles|hybrid`: Blender Cycles draws the RGB of the same frame description, lit by
the same light; the exact renderer still draws the labels.

Oracles: the exact label renderer (its masks on disk and its instance images), known sRGB values
(IEC 61966-2-1: linear 0.5 is sRGB 188), the pose sampler's own support-plane height, the raster
run's files, and the raster backend drawing the same frame (the same light must give the same colours).
The Blender tests need Blender's Python environment (`chocaff setup-cycles`, or CHOCAFF_BLENDER_PYTHON);
they skip with that reason where it is missing, and fail under CI=true, where `.ci/setup` builds it.
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from chocaff.core.camera import CHOC_INTRINSICS, Intrinsics
from chocaff.render.config import RenderConfig, RunOptions
from chocaff.render.cycles import CyclesOptions, layers_from_passes, principled
from chocaff.render.inputs import resolve_inputs
from chocaff.render.job import NewFrameJob
from chocaff.render.new import run_new_full
from chocaff.scene.frame import FrameDescription, FrameMesh, support_plane
from chocaff.scene.look import Look
from chocaff.scene.materials import skin_surface, surface_of
from renderers.cycles.client import CyclesWorker, find_blender_python
from renderers.errors import RendererError

PHOTOS = Path(__file__).parent / "data" / "backgrounds"  # test photos with their own tables (not the default set)

BLENDER = find_blender_python()
needs_blender = pytest.mark.skipif(
    BLENDER is None and os.environ.get("CI") != "true",
    reason="no Blender Python environment (run `chocaff setup-cycles` or set CHOCAFF_BLENDER_PYTHON)")

SMALL = CHOC_INTRINSICS.with_size(80, 60)
#: CHOC's focal lengths, the principal point moved off the centre and fy shortened 4%: every part of the
#: Blender camera mapping (lens, shift_x, shift_y, pixel aspect) changes the silhouettes.
OFF_CENTRE = Intrinsics(fx=605.408875, fy=580.0, cx=291.5, cy=262.25, width=640, height=480)
#: A narrow view filling 80x60 pixels with a 0.1 m sphere 0.6 m away (33 px radius).
SPHERE_VIEW = Intrinsics(fx=200.0, fy=200.0, cx=40.0, cy=30.0, width=80, height=60)
GLASS, BOX = 29, 0  # a clear glass cup and a cereal box of the bundled library
BACKGROUNDS = ("000000.png", "000003.png")
#: The runs' frames (one per object and photo): box held, box standing, glass held twice.
FRAMES = 4


def _config(renderer: str, **kw) -> RenderConfig:
    return RenderConfig(intrinsics=SMALL, object_ids=(BOX, GLASS), backgrounds=PHOTOS, background_names=BACKGROUNDS, frames_per_pair=1,
                        table_top_fraction=0.25, renderer=renderer, cycles=CyclesOptions(samples=4, denoise=False),
                        **kw)


def _options(out: Path, *, workers: int = 1, threads: int = 1) -> RunOptions:
    return RunOptions(out=out, workers=workers, progress=False, contact_sheet=False, resume=False,
                      cycles_threads=threads)


class _Plane:
    """A background record's plane fields (what the backends read of it)."""

    name, plane_from_json, camera_height_m, camera_pitch_deg, support_rows = "grey", False, 0.5, 20.0, (0.5, 1.0)


def _frame(meshes, light, k=SMALL, photo=None) -> FrameDescription:
    """A frame description of the given meshes and light over a grey photo, without shadows or camera."""
    photo = np.full((k.height, k.width, 3), 128, np.uint8) if photo is None else photo
    return FrameDescription(index="000001", spec=None, intrinsics=k, annotation=None, plan=None, pose_attempts=1,
                            category=None, grasp=None, background=_Plane(), photo=photo, light_photo=photo,
                            meshes=tuple(meshes), light=light, shadows=False, support_plane=support_plane(0.5, 20.0),
                            footprint_uv=None, contact_shadow=None, camera=None, randomisation=None, cycles_seed=1)


# --------------------------------------------------------------------------- pure


def test_layers_keep_untouched_photo_bytes_and_darken_in_linear_light():
    photo = np.full((4, 6, 3), 255, np.uint8)
    photo[0, 0] = (17, 99, 201)
    rgba = np.zeros((4, 6, 4), np.float32)
    catcher = np.ones((4, 6, 3), np.float32)
    layer, under = layers_from_passes({"rgba": rgba, "catcher": catcher}, photo)
    assert np.array_equal(under, photo) and not layer.any()  # no object, no shadow: the photo's own bytes
    # a uniform shadow factor 0.5 on white: half the linear light, sRGB 188 (IEC 61966-2-1)
    _, under = layers_from_passes({"rgba": rgba, "catcher": np.full_like(catcher, 0.5)}, photo)
    assert np.all(under[1:, 1:] == 188)
    # an opaque pixel of linear 0.2158 (sRGB 128); half covered by premultiplied linear 0.1079: straight 128
    rgba[2, 3] = (0.2158, 0.2158, 0.2158, 1.0)
    rgba[1, 3] = (0.1079, 0.1079, 0.1079, 0.5)
    layer, _ = layers_from_passes({"rgba": rgba, "catcher": catcher}, photo)
    assert tuple(layer[2, 3]) == (128, 128, 128, 255) and tuple(layer[1, 3]) == (128, 128, 128, 128)


def test_the_catcher_acts_only_where_the_support_surface_shows_and_only_with_a_plane_json():
    """A table painted on a virtual plane limits Cycles' catcher to its top (as the raster path's shadows); a
    background whose JSON gives no support plane gets no catcher at all (no shadow where no plane is known)."""
    import dataclasses

    from chocaff.render.cycles import scene_spec
    from chocaff.scene.environment import EnvironmentCache
    from chocaff.scene.lighting import draw_flat_lighting
    from chocaff.scene.materials import SurfaceCache

    photo = np.full((4, 6, 3), 255, np.uint8)
    rgba = np.zeros((4, 6, 4), np.float32)
    cover = np.zeros((4, 6), np.float32)
    cover[:, 3:] = 1.0
    _, under = layers_from_passes({"rgba": rgba, "catcher": np.full((4, 6, 3), 0.5, np.float32)}, photo, cover)
    assert np.all(under[:, :3] == 255) and np.all(under[1:, 4:] == 188)  # half the linear light on the table only
    frame = dataclasses.replace(_frame([], draw_flat_lighting(np.random.default_rng(0))), shadows=True)
    assert "support_plane" not in scene_spec(frame, CyclesOptions(), 1, SurfaceCache(), EnvironmentCache())[0]
    known = dataclasses.replace(frame, background=type("Known", (_Plane,), {"plane_from_json": True})())
    assert "support_plane" in scene_spec(known, CyclesOptions(), 1, SurfaceCache(), EnvironmentCache())[0]


def test_principled_mapping_glass_skin_and_texture():
    import trimesh

    box = trimesh.creation.box((0.1, 0.1, 0.1))
    _, glass = surface_of("object:29", box, {"kind": "glass", "base_color": [0.95] * 3, "opacity": 0.25,
                                             "roughness": 0.05, "ior": 1.5})
    p = principled(glass)
    assert p["transmission"] == 1.0 and p["ior"] == 1.5 and p["roughness"] <= 0.05
    skin = principled(skin_surface((0.8, 0.6, 0.5)), skin=True)
    assert skin["subsurface"]["weight"] > 0 and skin["tone_variation"]["amount"] > 0
    assert skin["base_color"] == [0.8, 0.6, 0.5]
    _, card = surface_of("object:0", box, {"kind": "cardboard", "roughness": 0.85})
    assert principled(card)["roughness"] >= 0.8 and principled(card).get("transmission", 0.0) == 0.0


def test_the_arm_look_reaches_the_worker_as_the_raster_path_draws_it():
    """The arm's per-frame look (chocaff.scene.skin) goes to Blender as per-corner colours and UVs, one material
    slot per face group and the same textures the raster path uploads."""
    import dataclasses

    import trimesh

    from chocaff.render.cycles import scene_spec
    from chocaff.scene import skin as S
    from chocaff.scene.environment import EnvironmentCache
    from chocaff.scene.lighting import draw_flat_lighting
    from chocaff.scene.materials import SurfaceCache

    arm = trimesh.creation.cylinder(radius=0.03, height=0.4, sections=24)
    dist = S.wrist_distance(arm.vertices, (0.0, 0.0, 1.0), 0.2)
    draw = dataclasses.replace(S.draw_skin(S.skin_rng(0, 1)),
                               sleeve=S.SleeveDraw(0.05, "checker", ((0.2, 0.5, 0.3),), 0.08, 0.02, (0.9, 0.9, 0.9), 3))
    look = S.arm_look(S.arm_geometry(arm.vertices, arm.faces, dist), draw)
    frame = _frame([FrameMesh("grasp:1", "arm", arm, np.eye(4), 2, 3, skin_tone=(0.8, 0.6, 0.5), appearance=look)],
                   draw_flat_lighting(np.random.default_rng(0)))
    spec, arrays, images = scene_spec(frame, CyclesOptions(), 1, SurfaceCache(), EnvironmentCache())
    obj = spec["objects"][0]
    n = len(arm.faces)
    assert arrays[obj["corner_colour"]].shape == (3 * n, 3) and arrays[obj["corner_uv"]].shape == (3 * n, 2)
    assert np.array_equal(arrays[obj["face_material"]], look.face_group)
    assert set(np.unique(look.face_group)) == {0, 1, 2} and len(obj["materials"]) == 3
    assert all(m["vertex_colour"] for m in obj["materials"]) and "subsurface" in obj["materials"][0]
    for g, m in enumerate(obj["materials"]):
        assert np.array_equal(images[m["texture"]], look.textures[g])
        assert m["roughness"] == look.roughness[g]


def test_support_plane_in_the_camera_frame_matches_the_sampler():
    from chocaff.choc.poses import camera_from_world
    from chocaff.scene.sampler import height_above_plane

    rng = np.random.default_rng(3)
    pts = rng.uniform(-1, 1, (20, 3))
    plane = support_plane(0.45, 25.0)
    gl = pts @ camera_from_world("opengl")[:3, :3].T
    n, p0 = np.asarray(plane.normal), np.asarray(plane.point)
    assert np.allclose((gl - p0) @ n, height_above_plane(pts, 0.45, 25.0))


def test_a_python_without_bpy_is_a_one_line_error():
    with pytest.raises(RendererError) as err:
        CyclesWorker(sys.executable).start()
    assert "\n" not in str(err.value) and "exited" in str(err.value)


# --------------------------------------------------------------------------- Blender


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("cycles")
    raster = run_new_full(_config("raster"), _options(root / "raster"))
    cycles = run_new_full(_config("cycles"), _options(root / "cycles", workers=2))
    return root, raster, cycles


def _rows(out: Path) -> dict[str, dict]:
    rows = {}
    for m in sorted(out.glob("*/manifest.jsonl")):
        for line in m.read_text().splitlines():
            r = json.loads(line)
            rows[r["index"]] = r
    return rows


#: What the camera's record holds of its draw (the rest it measured on the backend's image).
CAMERA_DRAW = ("focus_ratio", "aperture_mm", "motion_length_px", "motion_angle_deg", "vignetting", "jpeg_quality",
               "noise", "noise_seed")


@needs_blender
def test_labels_light_and_draws_identical_between_raster_and_cycles(runs):
    root, raster, cycles = runs
    assert not raster.result.failures and not cycles.result.failures
    a, b = _rows(root / "raster"), _rows(root / "cycles")
    assert sorted(a) == sorted(b) and len(a) == FRAMES
    compared = 0
    for idx, ra in a.items():
        rb = b[idx]
        assert rb["extra"]["renderer"]["backend"] == "cycles" and ra["extra"]["renderer"]["backend"] == "raster"
        for kind in ("label", "affordance", "mask", "depth", "amodal"):
            fa, fb = root / "raster" / ra["files"][kind], root / "cycles" / rb["files"][kind]
            assert fa.read_bytes() == fb.read_bytes(), (idx, kind)
            compared += 1
        for kind in ("annotations", "nocs"):  # CHOC-root files from the label pass too
            rel = ra["extra"]["choc_files"][kind]
            assert (root / "raster" / rel).read_bytes() == (root / "cycles" / rel).read_bytes(), (idx, kind)
        assert ra["sha256"]["rgb"] != rb["sha256"]["rgb"]  # the RGB did come from another backend
        # one frame description: the same light record, colour and camera draws, cloth, clutter and skin
        drawn = lambda r: {**{k: v for k, v in r["extra"].items() if k not in ("renderer", "plane_shadow", "camera")},
                           "camera": {k: r["extra"]["camera"][k] for k in CAMERA_DRAW}}
        assert drawn(ra) == drawn(rb)
        assert ra["extra"]["lighting"]["source"] in ("hdri", "photo")
        strip = lambda r: {**r, "sha256": {**r["sha256"], "rgb": None}, "extra": None}
        assert strip(ra) == strip(rb)
        assert ("skin" in ra["extra"]) == (ra["grasp_id"] is not None)  # both backends drew the same arm look
    assert compared == 5 * FRAMES
    assert {r["object_id"] for r in a.values()} == {BOX, GLASS}
    card = json.loads((root / "cycles" / "dataset.json").read_text())
    assert "bitwise" in json.dumps(card)  # the card says how far the RGB is reproducible


@needs_blender
def test_cycles_index_pass_equals_the_exact_label_mask(runs, tmp_path):
    """Cycles' object-index pass (1 sample at pixel centres) against the exact renderer at 640x480, with an
    off-centre principal point and fx != fy, so the camera's shift and pixel aspect matter (at
    80x60 one pixel is 0.3-1% of an object, and llvmpipe snaps vertices to 1/256 px, which moves a pixel centre
    lying within 1/500 px of an edge to the other side). Every frame of the runs, plus each box turned by
    flip_box, plus each frame's mirror-image hand side where there is one."""
    from chocaff.render.cycles import index_iou
    from chocaff.render.label_pass import label_views

    cfg = replace(_config("cycles", distractors=False, second_hand=False), intrinsics=OFF_CENTRE)
    inputs = resolve_inputs(cfg)
    job = NewFrameJob(cfg, tmp_path, inputs)
    job.setup()
    seen = {"glass": 0, "box_flipped": 0, "left": 0, "right": 0, "table": 0}
    try:
        for spec in inputs.frames:
            frame, _ = job.describer.describe(spec.index)
            a = frame.annotation
            variants = [a]
            if a.object_id == BOX:
                variants.append(replace(a, flip_box=True))
            if a.grasp_id is not None:  # the same grasp type by the other hand (grasp id = 6 obj + 3 hand + type)
                variants.append(replace(a, grasp_id=a.grasp_id - 3 if (a.grasp_id % 6) >= 3 else a.grasp_id + 3))
            for v in variants:
                grasp = inputs.grasps[v.grasp_id] if v.grasp_id is not None else None
                meshes = job.describer.held(v, job.describer.assets.object(v.object_id)[0], grasp)
                views = label_views(job.describer.labels, meshes)
                index = job.cycles_backend().render_index(replace(frame, annotation=v, meshes=tuple(meshes)))
                iou = index_iou(index, views.instance)
                assert iou and min(iou.values()) >= 0.999, (spec.index, v.flip_box, iou)
                seen["glass"] += v.object_id == GLASS
                seen["box_flipped"] += bool(v.flip_box)
                seen["table"] += grasp is None
                if grasp is not None:
                    seen[grasp.hand_side] += 1
    finally:
        job.teardown()
    assert all(seen.values()), seen


@needs_blender
def test_hybrid_sends_only_glass_to_cycles_and_cycles_repeats_bitwise(runs):
    """A hybrid run (2 Blender threads instead of 1, another run): its glass frames are byte-identical to the
    Cycles run's, its other frames to the raster run's."""
    root, _, _ = runs
    hybrid = run_new_full(_config("hybrid"), _options(root / "hybrid", threads=2))
    assert not hybrid.result.failures
    h, c, r = _rows(root / "hybrid"), _rows(root / "cycles"), _rows(root / "raster")
    kinds = set()
    for idx, row in h.items():
        backend = row["extra"]["renderer"]["backend"]
        kinds.add(backend)
        assert backend == ("cycles" if row["object_id"] == GLASS else "raster"), idx
        ref = c if backend == "cycles" else r
        assert row["sha256"]["rgb"] == ref[idx]["sha256"]["rgb"], (idx, backend)
        assert row["extra"]["lighting"] == r[idx]["extra"]["lighting"]  # hybrid lights every frame alike
    assert kinds == {"cycles", "raster"}


@needs_blender
def test_a_bad_frame_fails_alone_and_the_worker_goes_on(tmp_path):
    with CyclesWorker(BLENDER) as worker:
        (tmp_path / "scene.json").write_text('{"version": 2, "camera": {}}')
        with pytest.raises(RendererError) as err:
            worker.render(tmp_path)
        assert "Cycles:" in str(err.value) and "\n" not in str(err.value)
        assert worker.start()["blender"]  # still alive, answers the next request


def _map_frame(tmp_path: Path, env: np.ndarray, yaw_deg: float, material: dict):
    """A white sphere 0.6 m before the camera lit only by the map `env` (no lamps) turned by `yaw_deg`, and
    the EnvironmentCache that knows the map."""
    import OpenEXR
    import trimesh

    from chocaff.scene.environment import EnvironmentCache, FrameLighting, Hdri, camera_from_env

    path = tmp_path / f"map{yaw_deg:+.0f}.exr"
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                 {"RGB": np.ascontiguousarray(env, np.float32)}).write(str(path))
    hdri = Hdri(path.stem, path, "indoor", "CC0-1.0", "test")
    rot = camera_from_env(0.0, yaw_deg)
    light = FrameLighting("hdri", hdri.name, str(path), yaw_deg, tuple(tuple(r) for r in rot), (1.0, 1.0, 1.0))
    pose = np.eye(4)
    pose[2, 3] = -0.6
    sphere = FrameMesh(f"object:sphere:{material['kind']}", "object", trimesh.creation.icosphere(3, radius=0.1), pose,
                       1, material=material)
    return _frame([sphere], light, k=SPHERE_VIEW), EnvironmentCache(hdris=[hdri])


def _both(frame, environments) -> dict[str, np.ndarray]:
    """The frame's layer from each backend."""
    from chocaff.render.cycles import CyclesBackend
    from chocaff.render.raster import RasterBackend

    raster = RasterBackend(frame.intrinsics, environments)
    try:
        out = {"raster": raster.renderer.render(raster.items(frame.meshes), raster.lighting(frame))}
    finally:
        raster.close()
    cycles = CyclesBackend(CyclesOptions(samples=16, denoise=False), 1, environments=environments)
    try:
        out["cycles"] = layers_from_passes(cycles.render(frame).passes, frame.photo)[0]
    finally:
        cycles.close()
    return out


def _linear(layer: np.ndarray, sel: np.ndarray) -> np.ndarray:
    from chocaff.core.colour import srgb_to_linear

    return srgb_to_linear(layer[:, :, :3][sel] / 255.0).mean(axis=0)


@needs_blender
def test_one_map_lights_a_sphere_from_the_same_side_in_both_backends(tmp_path):
    """A dark map with one bright patch (left of the camera, then, turned 90 degrees, behind it), and a white
    sphere: both backends light the sphere on the side the patch is, by the same amount; a uniform map gives
    both the same colour (to 2%), for a diffuse, a glazed and a metal surface."""
    from renderers.ibl import directions

    dirs = directions(64, 128)
    patch = np.full((64, 128, 3), 0.02, np.float32)
    patch[dirs @ np.array([-1.0, 0.0, 0.0]) > 0.97] = 40.0  # the map's -x: the camera's left when not turned
    white = {"kind": "plastic", "base_color": [0.9] * 3, "roughness": 1.0}
    for yaw, side in ((0.0, -1), (-90.0, 0)):
        frame, envs = _map_frame(tmp_path, patch, yaw, white)
        for name, layer in _both(frame, envs).items():
            cover = layer[:, :, 3] == 255
            lum = layer[:, :, :3].astype(float).mean(axis=2)
            ys, xs = np.nonzero(cover)
            dx = float((xs * lum[cover]).sum() / lum[cover].sum() - xs.mean())
            if side:
                assert dx * side > 5.0, (name, yaw, dx)  # the lit side is the patch's
            else:
                assert abs(dx) < 2.0, (name, yaw, dx)  # turned behind the camera: lit head-on
    uniform = np.full((64, 128, 3), 0.5, np.float32)
    for material in (white, {"kind": "ceramic", "base_color": [0.9, 0.3, 0.2], "roughness": 0.25},
                     {"kind": "metal", "base_color": [0.72, 0.58, 0.04], "metallic": 1.0, "roughness": 0.3}):
        frame, envs = _map_frame(tmp_path, uniform, 0.0, material)
        got = _both(frame, envs)
        sel = (got["raster"][:, :, 3] == 255) & (got["cycles"][:, :, 3] == 255)
        r, c = _linear(got["raster"], sel), _linear(got["cycles"], sel)
        tol = 0.2 if material["kind"] == "metal" else 0.02  # metals: the split-sum fit against a path tracer
        assert np.allclose(r, c, rtol=tol, atol=0.004), (material["kind"], r, c)


#: Objects of the light-agreement test: the first eight of the bundled library (boxes, mugs, a metal goblet,
#: plastic cups and stems, a wine glass, which the comparison leaves out: glass refracts only in Cycles).
AGREE_OBJECTS = (0, 1, 2, 3, 5, 6, 7, 8)
AGREE_BACKGROUNDS = ("000003.png", "000016.jpg")


@needs_blender
def test_raster_and_cycles_give_the_object_and_arm_the_same_light(tmp_path):
    """The same frames drawn by both backends (no camera effects or colour jitter, which are the same draws
    for both): per frame, the object's and the arm's mean linear colour agree within a factor 1.5 in luminance
    and 0.03 in red and blue share, on at least 80% of the frames without glass (before one frame description,
    Cycles lit every frame with two flat lamps and the photo's mean colour: 0 of these frames agreed)."""
    from chocaff.core.colour import LUMA

    look = Look.from_options("environment", True, "none")
    cfg = RenderConfig(intrinsics=CHOC_INTRINSICS.with_size(160, 120), object_ids=AGREE_OBJECTS,
                       backgrounds=PHOTOS, background_names=AGREE_BACKGROUNDS, frames_per_pair=1, table_top_fraction=0.0,
                       randomise=False, look=look, renderer="hybrid", cycles=CyclesOptions(samples=16, denoise=True))
    inputs = resolve_inputs(cfg)
    job = NewFrameJob(cfg, tmp_path, inputs, cycles_threads=2)
    job.setup()
    results = []
    try:
        for spec in inputs.frames:
            frame, views = job.describer.describe(spec.index)
            if frame.has_glass:
                continue
            raster = job.backend(frame).layers(frame, views)
            cycles = job.cycles_backend().layers(frame, views)
            ok = True
            for inst in (1, 2):
                import cv2

                # the object's outer (graspable) surface: inside a cup a path tracer's interreflections saturate the
                # colour (measured +0.06 red share in red cups), which no rasteriser without global light draws
                region = (views.labels == 1) & (views.instance == 1) if inst == 1 else views.instance == 2
                sel = cv2.erode(region.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
                if sel.sum() < 20:
                    continue
                r, c = _linear(raster.rgba, sel), _linear(cycles.rgba, sel)
                ratio = float(r @ LUMA) / max(float(c @ LUMA), 1e-6)
                share = np.abs(r / r.sum() - c / c.sum())[[0, 2]].max()
                ok &= 1 / 1.5 <= ratio <= 1.5 and share <= 0.03
            results.append(ok)
    finally:
        job.teardown()
    assert len(results) >= 10
    assert np.mean(results) >= 0.8, results
