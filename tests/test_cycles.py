"""`chocaff render --renderer cycles|hybrid`: Blender Cycles draws the RGB, the exact renderer still draws the labels.

Oracles: the exact label renderer (its masks on disk and its instance images), known sRGB values
(IEC 61966-2-1: linear 0.5 is sRGB 188), the pose sampler's own support-plane height, and the raster
run's files. The Blender tests need Blender's Python environment (`chocaff setup-cycles`, or
CHOCAFF_BLENDER_PYTHON); they skip with that reason where it is missing, and fail under CI=true,
where `.ci/setup` builds it.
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
from chocaff.render.cycles import CyclesOptions, composite, principled
from chocaff.render.new import NewDataConfig, NewFrameJob, resolve_inputs, run_new_full
from chocaff.scene.description import SceneMesh, support_plane
from renderers.cycles.client import CyclesWorker, find_blender_python
from renderers.errors import RendererError

BLENDER = find_blender_python()
needs_blender = pytest.mark.skipif(
    BLENDER is None and os.environ.get("CI") != "true",
    reason="no Blender Python environment (run `chocaff setup-cycles` or set CHOCAFF_BLENDER_PYTHON)")

SMALL = CHOC_INTRINSICS.with_size(80, 60)
#: CHOC's focal lengths, the principal point moved off the centre and fy shortened 4%: every part of the
#: Blender camera mapping (lens, shift_x, shift_y, pixel aspect) changes the silhouettes.
OFF_CENTRE = Intrinsics(fx=605.408875, fy=580.0, cx=291.5, cy=262.25, width=640, height=480)
GLASS, BOX = 29, 0  # a clear glass cup and a cereal box of the bundled library
BACKGROUNDS = ("000000.png", "000003.png")
#: The runs' frames (one per object and photo): box held, box standing, glass held twice.
FRAMES = 4


def _config(out: Path, renderer: str, *, workers: int = 1, threads: int = 1) -> NewDataConfig:
    return NewDataConfig(out=out, intrinsics=SMALL, object_ids=(BOX, GLASS), background_names=BACKGROUNDS,
                         frames_per_pair=1, table_top_fraction=0.25, workers=workers, progress=False,
                         contact_sheet=False, resume=False, renderer=renderer,
                         cycles=CyclesOptions(samples=4, denoise=False, threads=threads))


# --------------------------------------------------------------------------- pure


def test_composite_keeps_untouched_photo_bytes_and_darkens_in_linear_light():
    photo = np.full((4, 6, 3), 255, np.uint8)
    photo[0, 0] = (17, 99, 201)
    rgba = np.zeros((4, 6, 4), np.float32)
    catcher = np.ones((4, 6, 3), np.float32)
    out = composite({"rgba": rgba, "catcher": catcher}, photo)
    assert np.array_equal(out, photo)  # no object, no shadow: the photo's own bytes
    # a uniform shadow factor 0.5 on white: half the linear light, sRGB 188 (IEC 61966-2-1)
    out = composite({"rgba": rgba, "catcher": np.full_like(catcher, 0.5)}, photo)
    assert np.all(out[1:, 1:] == 188)
    # an opaque pixel of linear 0.2158 (sRGB 128) replaces the photo
    rgba[2, 3] = (0.2158, 0.2158, 0.2158, 1.0)
    out = composite({"rgba": rgba, "catcher": catcher}, photo)
    assert tuple(out[2, 3]) == (128, 128, 128)


def test_principled_mapping_glass_skin_and_texture():
    import trimesh

    box = trimesh.creation.box((0.1, 0.1, 0.1))
    glass = principled(SceneMesh("object:29", box, np.eye(4), 1, material={"kind": "glass", "base_color": [0.95] * 3,
                                                                          "opacity": 0.25, "roughness": 0.05,
                                                                          "ior": 1.5}))
    assert glass["transmission"] == 1.0 and glass["ior"] == 1.5 and glass["roughness"] <= 0.05
    skin = principled(SceneMesh("grasp:1", box, np.eye(4), 2, skin_tone=(0.8, 0.6, 0.5)))
    assert skin["subsurface"]["weight"] > 0 and skin["tone_variation"]["amount"] > 0
    assert skin["base_color"] == [0.8, 0.6, 0.5]
    card = principled(SceneMesh("object:0", box, np.eye(4), 1, material={"kind": "cardboard", "roughness": 0.85}))
    assert card["roughness"] >= 0.8 and card.get("transmission", 0.0) == 0.0


def test_the_arm_look_reaches_the_worker_as_the_raster_path_draws_it():
    """The arm's per-frame look (chocaff.scene.skin) goes to Blender as per-corner colours and UVs, one material
    slot per face group and the same textures the raster path uploads."""
    import dataclasses

    import trimesh

    from chocaff.render.cycles import scene_spec
    from chocaff.scene import skin as S
    from chocaff.scene.description import Environment, SceneDescription

    arm = trimesh.creation.cylinder(radius=0.03, height=0.4, sections=24)
    dist = S.wrist_distance(arm.vertices, (0.0, 0.0, 1.0), 0.2)
    draw = dataclasses.replace(S.draw_skin(S.skin_rng(0, 1)),
                               sleeve=S.SleeveDraw(0.05, "checker", ((0.2, 0.5, 0.3),), 0.08, 0.02, (0.9, 0.9, 0.9), 3))
    look = S.arm_look(S.arm_geometry(arm.vertices, arm.faces, dist), draw)
    from renderers.rgb_renderer import draw_lighting

    scene = SceneDescription(SMALL, (SceneMesh("grasp:1", arm, np.eye(4), 2, skin_tone=(0.8, 0.6, 0.5),
                                               appearance=look),), draw_lighting(np.random.default_rng(0)),
                             Environment(colour=(1.0, 1.0, 1.0)), None, np.zeros((60, 80, 3), np.uint8), "p")
    spec, arrays, images = scene_spec(scene, CyclesOptions(), 1)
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
    raster = run_new_full(_config(root / "raster", "raster"))
    cycles = run_new_full(_config(root / "cycles", "cycles", workers=2))
    return root, raster, cycles


def _rows(out: Path) -> dict[str, dict]:
    rows = {}
    for m in sorted(out.glob("*/manifest.jsonl")):
        for line in m.read_text().splitlines():
            r = json.loads(line)
            rows[r["index"]] = r
    return rows


@needs_blender
def test_labels_masks_depth_amodal_identical_between_raster_and_cycles(runs):
    root, raster, cycles = runs
    assert not raster.result.failures and not cycles.result.failures
    a, b = _rows(root / "raster"), _rows(root / "cycles")
    assert sorted(a) == sorted(b) and len(a) == FRAMES
    compared = 0
    for idx, ra in a.items():
        rb = b[idx]
        assert rb["extra"]["renderer"]["backend"] == "cycles"
        for kind in ("label", "affordance", "mask", "depth", "amodal"):
            fa, fb = root / "raster" / ra["files"][kind], root / "cycles" / rb["files"][kind]
            assert fa.read_bytes() == fb.read_bytes(), (idx, kind)
            compared += 1
        for kind in ("annotations", "nocs"):  # CHOC-root files from the label pass too
            rel = ra["extra"]["choc_files"][kind]
            assert (root / "raster" / rel).read_bytes() == (root / "cycles" / rel).read_bytes(), (idx, kind)
        assert ra["sha256"]["rgb"] != rb["sha256"]["rgb"]  # the RGB did come from another backend
        # the same row but for the RGB and what each backend records of its look (light, camera, renderer)
        scene = ("source", "mode", "sampler", "choc_files", "tablecloth", "distractors", "skin")
        strip = lambda r: {**r, "sha256": {**r["sha256"], "rgb": None},
                           "extra": {k: v for k, v in r["extra"].items() if k in scene}}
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
    from chocaff.choc.poses import read_annotation
    from chocaff.render.cycles import index_iou
    from renderers.rgb_renderer import draw_lighting

    root, _, _ = runs
    cfg = replace(_config(tmp_path, "cycles"), intrinsics=OFF_CENTRE)
    inputs = resolve_inputs(cfg)
    job = NewFrameJob(cfg, inputs.frames, inputs.objects, inputs.backgrounds, inputs.grasps, inputs.grasp_root)
    job.setup()
    lighting = draw_lighting(np.random.default_rng(0))  # not used by the index pass
    seen = {"glass": 0, "box_flipped": 0, "left": 0, "right": 0, "table": 0}
    try:
        rows = _rows(root / "raster")
        for idx, r in rows.items():
            a = read_annotation(root / "raster" / r["extra"]["choc_files"]["annotations"])
            variants = [a]
            if r["object_id"] == BOX:
                variants.append(replace(a, flip_box=True))
            if a.grasp_id is not None:  # the same grasp type by the other hand (grasp id = 6 obj + 3 hand + type)
                other = a.grasp_id - 3 if (a.grasp_id % 6) >= 3 else a.grasp_id + 3
                variants.append(replace(a, grasp_id=other))
            for v in variants:
                lm, _ = job._object(v.object_id)
                grasp = inputs.grasps[v.grasp_id] if v.grasp_id is not None else None
                hand = job._hand(v.grasp_id)[0] if grasp is not None else None
                views = job._label_views(v, lm, hand)
                scene = job.describe(v, lm, grasp, hand, views, lighting, inputs.backgrounds[v.background_id])
                index = job.cycles_backend().render_index(scene, frame=idx)
                iou = index_iou(index, views["instance"])
                assert iou and min(iou.values()) >= 0.999, (idx, v.flip_box, iou)
                seen["glass"] += r["object_id"] == GLASS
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
    hybrid = run_new_full(_config(root / "hybrid", "hybrid", threads=2))
    assert not hybrid.result.failures
    h, c, r = _rows(root / "hybrid"), _rows(root / "cycles"), _rows(root / "raster")
    kinds = set()
    for idx, row in h.items():
        backend = row["extra"]["renderer"]["backend"]
        kinds.add(backend)
        assert backend == ("cycles" if row["object_id"] == GLASS else "raster"), idx
        ref = c if backend == "cycles" else r
        assert row["sha256"]["rgb"] == ref[idx]["sha256"]["rgb"], (idx, backend)
    assert kinds == {"cycles", "raster"}


@needs_blender
def test_a_bad_frame_fails_alone_and_the_worker_goes_on(tmp_path):
    with CyclesWorker(BLENDER) as worker:
        (tmp_path / "scene.json").write_text('{"version": 1, "camera": {}}')
        with pytest.raises(RendererError) as err:
            worker.render(tmp_path)
        assert "Cycles:" in str(err.value) and "\n" not in str(err.value)
        assert worker.start()["blender"]  # still alive, answers the next request


@needs_blender
def test_an_environment_image_lights_from_its_zenith(tmp_path):
    """An equirectangular sky (bright upper half, dark lower half) and no lamps: a white diffuse sphere is lit from
    above, so its upper half is brighter (the image's zenith is the scene's up, the camera's +y here)."""
    import trimesh

    from chocaff.core.images import write_png
    from chocaff.render.cycles import CyclesBackend
    from chocaff.scene.description import Environment, SceneDescription
    from renderers.rgb_renderer import LightSpec, Lighting

    sky = np.zeros((64, 128, 3), np.uint8)
    sky[:32], sky[32:] = 255, 10
    write_png(tmp_path / "sky.png", sky)
    sphere = trimesh.creation.icosphere(3, radius=0.1)
    pose = np.eye(4)
    pose[2, 3] = -0.6
    dark = LightSpec((0.0, -1.0, 0.0), (1.0, 1.0, 1.0), 0.0)
    scene = SceneDescription(
        intrinsics=SMALL, photo=np.full((60, 80, 3), 128, np.uint8), photo_name="grey",
        meshes=(SceneMesh("object:s", sphere, pose, 1, material={"kind": "plastic", "base_color": [0.9] * 3,
                                                                  "roughness": 1.0}),),
        lighting=Lighting(dark, dark, 0.0, 6500.0), environment=Environment(tmp_path / "sky.png", 0.0, 1.0),
        support_plane=None)
    backend = CyclesBackend(CyclesOptions(samples=16, denoise=False, threads=1))
    try:
        rgba = backend.render(scene, 1).passes["rgba"]
    finally:
        backend.close()
    covered = rgba[:, :, 3] > 0.99
    rows = np.nonzero(covered.any(axis=1))[0]
    quarter = (rows.max() - rows.min()) // 4
    hi, lo = rows.min() + quarter, rows.max() - quarter
    lum = rgba[:, :, :3].mean(axis=2)
    # Lambert under an upper-hemisphere sky: irradiance (1 + cos theta) / 2, ~0.9 near the top, ~0.1 near the bottom
    top, bottom = lum[:hi][covered[:hi]].mean(), lum[lo + 1:][covered[lo + 1:]].mean()
    assert top > 3 * bottom, (top, bottom)
