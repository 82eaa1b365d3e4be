"""The RGB look of new frames (light, shadows, camera, clutter): each switch changes its own pixels only, and
the light follows the photo (a photo at half its brightness, half as bright a render).

Oracles: the exact label pass (the same views with and without an effect), the frames' recorded draws,
and what an effect can do to a pixel: a shadow only darkens, and only outside the meshes; clutter only
changes pixels inside its own silhouettes or darkens (its shadows); the camera changes no draw of any
other concern. Every frame is built by the job itself (`chocaff.render.job.NewFrameJob`), so what is
compared is exactly what `chocaff render` writes.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from chocaff.core.camera import CHOC_INTRINSICS
from chocaff.render.config import RenderConfig, RunOptions
from chocaff.render.inputs import resolve_inputs
from chocaff.render.job import NewFrameJob
from chocaff.render.new import run_new_full
from chocaff.scene.camera_effects import CameraEffects
from chocaff.scene.look import Look, compose

PHOTOS = Path(__file__).parent / "data" / "backgrounds"  # test photos with their own tables (not the default set)

SMALL = CHOC_INTRINSICS.with_size(320, 240)
ALWAYS = CameraEffects(defocus_probability=1.0, motion_probability=1.0, jpeg_probability=1.0)
#: A photo with its own table (plane shadows from its JSON) and two room views (tablecloth and clutter).
BACKGROUNDS = ("000003.png", "000016.jpg", "000027.jpg")
OBJECTS = (0, 1, 3)
#: Switches compared with camera effects and colour jitter off, so a pixel's change stays where it is made.
PLAIN = Look.from_options("environment", True, "none")


def _config(**kw) -> RenderConfig:
    base = dict(intrinsics=SMALL, object_ids=OBJECTS, backgrounds=PHOTOS, background_names=BACKGROUNDS, frames_per_pair=2,
                table_top_fraction=0.5, randomise=False, look=PLAIN, seed=4)
    return RenderConfig(**{**base, **kw})


def _frames(config: RenderConfig, tmp: Path, n: int = 8) -> dict[str, tuple]:
    """index -> (frame, views, rgb, record) of the first n planned frames, made as `chocaff render` makes them."""
    inputs = resolve_inputs(config)
    job = NewFrameJob(config, tmp, inputs)
    out = {}
    try:
        for spec in inputs.frames[:n]:
            frame, views = job.describer.describe(spec.index)
            layers = job.backend(frame).layers(frame, views)
            rgb, camera = compose(frame, layers, views.depth, views.instance)
            out[spec.index] = (frame, views, rgb, {**frame.record(), **camera, **layers.record})
    finally:
        job.teardown()
    return out


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    return _frames(_config(), tmp_path_factory.mktemp("base"))


def _same_draws(a: dict, b: dict, *, but: tuple[str, ...]) -> None:
    keys = (set(a) | set(b)) - set(but)
    for k in sorted(keys):
        assert a.get(k) == b.get(k), k


def _dilate(mask: np.ndarray, px: int) -> np.ndarray:
    return cv2.dilate(mask.astype(np.uint8), np.ones((2 * px + 1, 2 * px + 1), np.uint8)) > 0


def test_no_shadows_changes_only_shadowed_pixels(base, tmp_path):
    off = _frames(_config(look=replace(PLAIN, shadows=False)), tmp_path)
    plane_shadowed = 0
    for idx, (_frame, views, rgb, rec) in base.items():
        f2, v2, rgb2, rec2 = off[idx]
        _same_draws(rec, rec2, but=("plane_shadow", "contact_shadow"))
        assert np.array_equal(views.labels, v2.labels) and np.array_equal(views.depth, v2.depth)
        outside = ~_dilate(views.instance > 0, 1)
        a, b = rgb.astype(int), rgb2.astype(int)
        assert (a[outside] <= b[outside]).all(), idx  # outside the meshes a shadow only darkens
        plane_shadowed += int(((a < b).any(axis=2) & outside).sum() > 50)
        assert rec2["plane_shadow"] is None and rec2["contact_shadow"] is None
    assert plane_shadowed >= 2, "the run must show plane shadows for the test to mean anything"


def test_no_distractors_changes_only_their_pixels_and_shadows(base, tmp_path):
    off = _frames(_config(distractors=False, second_hand=False), tmp_path)
    with_clutter = 0
    for idx, (frame, views, rgb, rec) in base.items():
        f2, v2, rgb2, rec2 = off[idx]
        _same_draws(rec, rec2, but=("distractors", "distractor_containers", "distractor_labels", "second_hand",
                                    "plane_shadow"))
        assert frame.annotation == f2.annotation  # the pose did not move
        # their silhouettes and the anti-aliasing round them (a 1.5 px Gaussian of the coverage: 5 px reach)
        theirs = _dilate((views.instance == 3) | ((views.instance == 2) & (v2.instance != 2)), 5)
        changed = views.labels != v2.labels
        assert not (changed & ~theirs).any(), idx  # labels change only where clutter stands in front
        a, b = rgb.astype(int), rgb2.astype(int)
        elsewhere = ~theirs
        assert (a[elsewhere] <= b[elsewhere] + 1).all(), idx  # elsewhere clutter only casts shadows
        with_clutter += bool(frame.clutter)
    assert with_clutter >= 2


def test_camera_effects_move_no_other_draw(base, tmp_path):
    on = _frames(_config(look=replace(PLAIN, camera=ALWAYS)), tmp_path)
    for idx, (_frame, views, rgb, rec) in base.items():
        f2, v2, rgb2, rec2 = on[idx]
        _same_draws(rec, rec2, but=("camera",))
        assert rec["camera"] is None and rec2["camera"]["jpeg_quality"] >= 70
        assert np.array_equal(views.labels, v2.labels)
        assert not np.array_equal(rgb, rgb2)


def _files(out: Path) -> dict[str, bytes]:
    return {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted(out.rglob("*"))
            if p.is_file() and p.suffix in (".png", ".json") and "mixed-reality" in p.parts}


def test_a_run_with_every_effect_and_one_with_none_share_every_label_file(tmp_path):
    """Through `run_new_full`: the flat path (Look.flat(), no randomisation) and the full look give
    byte-identical label, mask, amodal, depth and annotation files; every frame records its light and camera."""
    cfg = _config(limit=4, background_names=("000003.png",), object_ids=(0,), frames_per_pair=4)
    opts = RunOptions(workers=1, progress=False, contact_sheet=False)
    run_new_full(replace(cfg, look=Look.flat()), replace(opts, out=tmp_path / "off"))
    run_new_full(replace(cfg, look=Look(camera=ALWAYS), randomise=True), replace(opts, out=tmp_path / "on"))
    off, on = _files(tmp_path / "off"), _files(tmp_path / "on")
    assert off.keys() == on.keys()
    kinds = ("mask", "depth", "amodal", "annotations", "affordance", "nocs")
    checked = [k for k in off if k.split("/")[1] in kinds]
    assert len(checked) == 4 * len(kinds)
    assert all(off[k] == on[k] for k in checked)
    rgb = [k for k in off if k.split("/")[1] == "rgb"]
    assert rgb and all(off[k] != on[k] for k in rgb)
    rows = [json.loads(line) for m in sorted((tmp_path / "on").glob("*/manifest.jsonl"))
            for line in m.read_text().splitlines()]
    assert len(rows) == 4
    for r in rows:
        e = r["extra"]
        assert e["lighting"]["source"] in ("hdri", "photo") and len(e["lighting"]["gain"]) == 3
        assert e["camera"]["jpeg_quality"] >= 70 and e["camera"]["motion_length_px"] > 0
        assert e["camera"]["grain"] and "defocus_sigma_px" in e["camera"]  # per rendered part: soften, noise, ratio
        assert "plane_shadow" in e and e["renderer"] == {"backend": "raster"}


def test_a_darker_photo_darkens_what_is_rendered_in_proportion(tmp_path):
    """The light follows the photo: the same frames over the same photos at half their linear brightness (every
    draw the same) give an object and arm at half their linear brightness. Oracle: light transport is linear, and
    the environment's gain follows the photo's mean (chocaff.scene.environment), so radiance scales with it;
    what the measure of issue 21 (arm / skin tone against the photo, over frames) can only see through the
    skin tones and the photo set's spread is checked here frame by frame, tone apart."""
    from chocaff.core.colour import linear_to_srgb, srgb_to_linear
    from chocaff.core.images import read_image

    def lin(x):
        return srgb_to_linear(np.asarray(x) / 255.0, np.float64)

    bright, dark = tmp_path / "bright", tmp_path / "dark"
    for d in (bright, dark):
        d.mkdir()
    for name in BACKGROUNDS:
        photo = read_image(PHOTOS / name, mode="rgb")
        half = np.rint(linear_to_srgb(0.5 * lin(photo)) * 255.0).astype(np.uint8)
        for d, img in ((bright, photo), (dark, half)):
            # both copies lossless (PNG bytes under the photo's own name): only the brightness differs
            ok, data = cv2.imencode(".png", np.ascontiguousarray(img[:, :, ::-1]))
            assert ok
            (d / name).write_bytes(data.tobytes())
            (d / name).with_suffix(".json").write_bytes((PHOTOS / name).with_suffix(".json").read_bytes())
    a = _frames(_config(backgrounds=bright), tmp_path / "a", n=8)
    b = _frames(_config(backgrounds=dark), tmp_path / "b", n=8)
    hands = 0
    for index, (frame, views, rgb, record) in a.items():
        _, views_b, rgb_b, record_b = b[index]
        assert np.array_equal(views.instance, views_b.instance)  # the same poses
        assert record["lighting"]["exposure"] == record_b["lighting"]["exposure"]  # the same light draws
        inside = cv2.erode((views.instance > 0).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
        # pixels neither clipped in the bright frame nor lost to 8-bit quantisation in the dark one
        usable = inside & (rgb.max(axis=2) < 250) & (rgb_b.min(axis=2) >= 24)
        if usable.sum() < 200:
            continue
        ratio = lin(rgb_b[usable]).sum(axis=1) / np.maximum(lin(rgb[usable]).sum(axis=1), 1e-9)
        assert abs(float(np.median(ratio)) - 0.5) < 0.03, (index, float(np.median(ratio)))
        hands += int(frame.grasp is not None)
    assert hands >= 2  # held objects with their arm, not only table-top ones
