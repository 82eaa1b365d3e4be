"""PBR RGB rendering (real offscreen GL), correct glass alpha, textures, lights, compositing, randomisation."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from chocaff.core.camera import Intrinsics
from chocaff.scene.composite import Randomisation, alpha_composite, apply_randomisation, draw_randomisation
from chocaff.scene.lighting import draw_flat_lighting as draw_lighting, kelvin_to_rgb
from chocaff.scene.materials import material_params, procedural_texture, rgb_item
from renderers.rgb_renderer import RgbRenderer

K = Intrinsics(fx=300.0, fy=300.0, cx=80.0, cy=60.0, width=160, height=120)
GLASS = {"kind": "glass", "base_color": [0.9, 0.95, 1.0], "opacity": 0.2, "roughness": 0.05}
CERAMIC = {"kind": "ceramic", "base_color": [0.8, 0.2, 0.2], "roughness": 0.6}
CARD = {"kind": "cardboard", "base_color": [0.6, 0.45, 0.3],
        "texture": {"pattern": "stripes", "seed": 4, "colors": [[0.6, 0.45, 0.3], [0.2, 0.2, 0.6]]}}


def _at(z: float, x: float = 0.0) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = [x, 0.0, z]
    return m


@pytest.fixture(scope="module")
def renderer():
    r = RgbRenderer(K)
    yield r
    r.close()


def test_glass_alpha_is_partial_and_compositing_matches_a_direct_render(renderer):
    plate = trimesh.creation.box(extents=[0.2, 0.15, 0.01])
    arm = trimesh.creation.box(extents=[0.06, 0.3, 0.05])
    items = [rgb_item("glass-plate", plate, _at(-0.6), GLASS),
             rgb_item("arm-bar", arm, _at(-0.8, x=0.1), skin_tone=(0.8, 0.6, 0.5))]
    light = draw_lighting(np.random.default_rng(1))
    rgba = renderer.render(items, light)
    a = rgba[:, :, 3]
    assert a[60, 20] == 0  # background
    assert 10 <= a[60, 60] <= 140  # clear glass: mostly transmissive
    assert a[60, 118] == 255  # the opaque arm seen through the glass
    assert a[5, 118] == 255  # the arm outside the glass
    # the straight-alpha layer over a uniform photo equals drawing the scene over that colour directly
    for grey in (0.3, 0.75):
        direct = renderer.render_over(items, light, (grey, grey, grey)).astype(int)
        photo = np.full((K.height, K.width, 3), round(grey * 255), np.uint8)
        comp = alpha_composite(rgba, photo).astype(int)
        assert np.abs(comp - direct).max() <= 3
    # pyrender's own alpha would be the square of the blend alpha: ours is not
    assert a[60, 60] / 255 > 1.5 * (a[60, 60] / 255) ** 2


def test_materials_textures_and_lights_are_deterministic(renderer):
    box = trimesh.creation.box(extents=[0.12, 0.12, 0.12])
    cup = trimesh.creation.annulus(r_min=0.03, r_max=0.035, height=0.08, sections=32)
    tex_items = [rgb_item("card", box, _at(-0.5), CARD)]  # face-on: the window is one face
    plain_items = [rgb_item("plain", box, _at(-0.5), {"kind": "plastic", "base_color": [0.6, 0.45, 0.3]})]
    l1, l2 = draw_lighting(np.random.default_rng(3)), draw_lighting(np.random.default_rng(4))
    t1 = renderer.render(tex_items, l1)
    assert np.array_equal(t1, renderer.render(tex_items, l1))  # deterministic
    assert not np.array_equal(t1, renderer.render(tex_items, l2))  # lights differ per draw
    face = t1[45:75, 65:95, :3].astype(float)
    plain = renderer.render(plain_items, l1)[45:75, 65:95, :3].astype(float)
    assert face.std(axis=(0, 1)).mean() > 3 * plain.std(axis=(0, 1)).mean() + 1  # the stripes are there
    ceramic = renderer.render([rgb_item("cup", cup, _at(-0.4) @ _rot_x(0.8), CERAMIC)], l1)
    assert (ceramic[:, :, 3] == 255).sum() > 200
    red = ceramic[ceramic[:, :, 3] == 255][:, :3].astype(float).mean(axis=0)
    assert red[0] > red[1] + 40  # red glaze


def _rot_y(a):
    m = np.eye(4)
    m[[0, 0, 2, 2], [0, 2, 0, 2]] = [np.cos(a), np.sin(a), -np.sin(a), np.cos(a)]
    return m


def _rot_x(a):
    m = np.eye(4)
    m[[1, 1, 2, 2], [1, 2, 1, 2]] = [np.cos(a), -np.sin(a), np.sin(a), np.cos(a)]
    return m


def test_pure_helpers():
    warm, cool = kelvin_to_rgb(3000), kelvin_to_rgb(7500)
    assert warm[0] == 1.0 and warm[2] < 0.75 and cool[2] > warm[2]
    t = procedural_texture("checker", 5, [[1, 0, 0], [0, 0, 1]], size=64)
    assert np.array_equal(t, procedural_texture("checker", 5, [[1, 0, 0], [0, 0, 1]], size=64))
    assert not np.array_equal(t, procedural_texture("checker", 6, [[1, 0, 0], [0, 0, 1]], size=64))
    assert material_params(GLASS)["blend"] and material_params(GLASS)["alpha"] < 0.4
    assert material_params(CERAMIC)["roughness"] <= 0.3 and not material_params(CERAMIC)["blend"]
    l = draw_lighting(np.random.default_rng(0))
    assert l.key.intensity > l.fill.intensity and 3000 <= l.temperature_k <= 7500
    assert l.to_json()["key"]["direction"][2] < 0  # lights shine into the scene (camera looks down -z)


def test_composite_and_randomisation():
    rgba = np.zeros((4, 4, 4), np.uint8)
    rgba[0, 0] = [200, 100, 0, 255]
    rgba[1, 1] = [200, 100, 0, 51]
    photo = np.full((4, 4, 3), 50, np.uint8)
    out = alpha_composite(rgba, photo)
    assert out[0, 0].tolist() == [200, 100, 0] and out[3, 3].tolist() == [50, 50, 50]
    assert out[1, 1].tolist() == [80, 60, 40]
    img = np.random.default_rng(0).integers(0, 255, (32, 32, 3), dtype=np.uint8)
    p = draw_randomisation(np.random.default_rng(7))
    assert p == draw_randomisation(np.random.default_rng(7)) and set(p) >= {"brightness", "blur_sigma", "noise_sigma"}
    r1 = apply_randomisation(img, p)
    assert np.array_equal(r1, apply_randomisation(img, p)) and not np.array_equal(r1, img)
    none = draw_randomisation(np.random.default_rng(7), Randomisation(0, 0, 0, 0, 0.0, (0.5, 0.5), (0.0, 0.0)))
    assert np.array_equal(apply_randomisation(img, none), img)


def test_colour_matrix_keeps_greys_and_desaturates():
    from chocaff.scene.composite import colour_matrix

    m = colour_matrix({"brightness": 1.0, "contrast": 1.0, "saturation": 0.6, "hue_deg": 25.0}, mean=0.0)
    np.testing.assert_allclose(m @ [120.0, 120.0, 120.0, 1.0], [120.0] * 3, atol=1e-6)
    red = m @ [200.0, 20.0, 20.0, 1.0]
    assert not np.allclose(red, [200, 20, 20]) and red[0] > red[2]  # still reddish, shifted
    grey = colour_matrix({"brightness": 1.0, "contrast": 1.0, "saturation": 0.0, "hue_deg": 0.0}, 0.0)
    out = grey @ [200.0, 20.0, 20.0, 1.0]
    assert np.ptp(out) < 1e-6  # no chroma left
    lift = colour_matrix({"brightness": 1.2, "contrast": 0.5, "saturation": 1.0, "hue_deg": 0.0}, mean=100.0)
    np.testing.assert_allclose(lift @ [100.0, 100.0, 100.0, 1.0], [120.0] * 3)  # the mean moves with brightness only


def test_noise_reaches_every_channel():
    flat = np.full((60, 80, 3), 128, np.uint8)
    p = {"brightness": 1.0, "contrast": 1.0, "saturation": 1.0, "hue_deg": 0.0, "blur_sigma": 0.0,
         "noise_sigma": 3.0, "noise_seed": 5}
    std = (apply_randomisation(flat, p).astype(float) - 128).reshape(-1, 3).std(axis=0)
    assert np.all(np.abs(std - 3.0) < 0.3)


def test_glass_refraction_and_contact_shadow_touch_only_their_region():
    from chocaff.scene.composite import contact_shadow, glass_refraction

    rng = np.random.default_rng(2)
    photo = rng.integers(60, 200, (120, 160, 3), dtype=np.uint8)
    region = np.zeros((120, 160), bool)
    region[30:90, 50:110] = True
    out = glass_refraction(photo, region)
    assert np.array_equal(out[~region], photo[~region])
    assert not np.array_equal(out[region], photo[region])
    rim = region & ~np.pad(region[1:-1, 1:-1] & region[:-2, 1:-1] & region[2:, 1:-1] & region[1:-1, :-2]
                           & region[1:-1, 2:], 1)
    assert out[rim].mean() < 0.8 * photo[rim].mean()  # Fresnel rim: darker edge
    flat = np.full((120, 160, 3), 150, np.uint8)
    foot = np.array([[60.0, 100.0], [100.0, 100.0], [100.0, 110.0], [60.0, 110.0]])
    shaded = contact_shadow(flat, foot, strength=0.5)
    assert shaded[105, 80].mean() < 120 and shaded[20, 20].tolist() == [150, 150, 150]


def _half_plane(h: int, w: int, slope: float, offset: float, ss: int = 1) -> np.ndarray:
    """Coverage of the half-plane y > slope * x + offset per pixel, from ss x ss samples (ss=1: the centre)."""
    s = (np.arange(ss) + 0.5) / ss
    ys = (np.arange(h)[:, None] + s[None, :]).reshape(-1)
    xs = (np.arange(w)[:, None] + s[None, :]).reshape(-1)
    inside = ys[:, None] > slope * xs[None, :] + offset
    return inside.reshape(h, ss, w, ss).mean(axis=(1, 3))


def test_feather_silhouette_recovers_edge_coverage_without_multisampling():
    from renderers.antialias import feather_silhouette

    h, w = 40, 120
    binary = _half_plane(h, w, 0.12, 12.3)  # a shallow edge: the worst staircase
    truth = _half_plane(h, w, 0.12, 12.3, ss=16)
    fb = np.zeros((h, w, 4), np.uint8)
    fb[binary > 0] = [200, 120, 40, 255]  # premultiplied, opaque
    out = feather_silhouette(fb)
    a = out[:, :, 3] / 255.0
    edge = (truth > 0.02) & (truth < 0.98)
    err_binary = np.abs(binary - truth)[edge].mean()
    err_feather = np.abs(a - truth)[edge].mean()
    assert err_feather < 0.6 * err_binary, (err_feather, err_binary)  # measured 0.14 vs 0.26
    assert abs(a.sum() - truth.sum()) < 0.02 * truth.sum()  # the covered area is kept
    far = np.abs(truth - 0.5) == 0.5
    far &= np.pad(far[1:-1, 1:-1] & far[:-2, 1:-1] & far[2:, 1:-1], 1)
    assert np.array_equal(out[far], fb[far])  # only the edge band changes
    straight = out[a > 0][:, :3] / a[a > 0][:, None]
    assert np.abs(straight - [200, 120, 40]).max() < 12  # edge pixels keep the object's colour
    assert np.array_equal(out, feather_silhouette(fb))  # deterministic
    # a one-pixel-wide line does not vanish
    line = np.zeros((20, 20, 4), np.uint8)
    line[:, 10] = [255, 255, 255, 255]
    assert feather_silhouette(line)[:, 10, 3].min() >= 127
    # colour drawn over a uniform background gives the same picture as compositing the feathered layer
    grey = 0.4
    over = fb.copy()
    over[:, :, :3] = np.where(binary[:, :, None] > 0, fb[:, :, :3], round(grey * 255))
    direct = feather_silhouette(over, background=(grey, grey, grey))[:, :, :3].astype(int)
    layer = out.astype(float)
    comp = layer[:, :, :3] + (1 - layer[:, :, 3:] / 255) * grey * 255
    assert np.abs(direct - comp).max() <= 2


def test_feather_smooths_region_boundaries_inside_the_silhouette():
    from renderers.antialias import feather_silhouette

    fb = np.zeros((30, 30, 4), np.uint8)
    fb[5:25, 5:25] = [200, 0, 0, 255]
    fb[5:25, 15:25] = [0, 0, 200, 255]  # the arm in front of the object
    regions = np.zeros((30, 30), np.uint8)
    regions[5:25, 5:15], regions[5:25, 15:25] = 1, 2
    plain, smooth = feather_silhouette(fb), feather_silhouette(fb, regions)
    assert np.array_equal(plain[10:20, 13:17], fb[10:20, 13:17])  # without regions: inner edge untouched
    assert smooth[12, 14].tolist() == [150, 0, 50, 255] and smooth[12, 15].tolist() == [50, 0, 150, 255]
    assert np.array_equal(smooth[10:20, 8:12], fb[10:20, 8:12])


def test_rgb_renderer_uses_a_single_sample_framebuffer_and_feathers_edges(renderer):
    box = trimesh.creation.box(extents=[0.1, 0.1, 0.1])
    pose = _at(-0.5) @ _rot_y(0.4) @ _rot_x(0.3)
    rgba = renderer.render([rgb_item("edge-box", box, pose, CERAMIC)], draw_lighting(np.random.default_rng(5)))
    inner = renderer._renderer._renderer
    assert inner._main_fb == inner._main_fb_ms  # no multisampled buffer, no resolve blit
    assert renderer._renderer.render(renderer._scene, flags=renderer._pyrender.RenderFlags.RGBA)[1] is None  # no depth
    a = rgba[:, :, 3]
    partial = (a > 0) & (a < 255)
    assert 20 < partial.sum() < 0.5 * (a == 255).sum()  # an anti-aliased rim, not a blurred object
    assert np.all(rgba[a == 0] == 0)


def test_closing_one_renderer_keeps_the_others_of_the_process_working():
    """A worker holds a label and an RGB renderer; closing either must not tear down the other's context
    (pyrender's EGL teardown would terminate the shared display)."""
    from renderers.label_renderer import LabelRenderer, RenderItem

    box = trimesh.creation.box(extents=[0.1, 0.1, 0.1])
    pose = _at(-0.5)
    lighting = draw_lighting(np.random.default_rng(1))
    rgb, labels = RgbRenderer(K), LabelRenderer(K)
    first = rgb.render([rgb_item("b", box, pose, CERAMIC)], lighting)
    labels.close()
    assert np.array_equal(rgb.render([rgb_item("b", box, pose, CERAMIC)], lighting), first)
    labels = LabelRenderer(K)
    rgb.close()
    out = labels.render([RenderItem("b", box, pose, class_id=3)])
    assert (out.labels == 3).sum() > 100
    labels.close()


def test_a_closed_renderer_collected_later_leaves_the_next_ones_shadows_alone():
    """pyrender's renderer deletes its GL objects again when the garbage collector finally frees it (a
    reference cycle keeps it until then); a closed RGB renderer must not take the shadow framebuffer of
    the renderer made after it (same GL name, another context) with it."""
    import gc

    from renderers.ibl import DirectionalLight, Ibl

    box = trimesh.creation.box(extents=[0.1, 0.1, 0.1])
    sun = Ibl(sh=np.zeros((9, 3)), atlas=None, specular=False,
              lights=(DirectionalLight((0.3, -0.6, -0.7), (2.0, 2.0, 2.0), shadows=True),))
    items = [rgb_item("b", box, _at(-0.5), CERAMIC), rgb_item("c", box, _at(-0.7, x=0.05), CERAMIC)]
    gc.disable()  # the old renderer must still be alive when the new one makes its shadow framebuffer
    try:
        old = RgbRenderer(K)
        old.render(items, sun)
        old.close()
        del old
        new = RgbRenderer(K)
        first = new.render(items, sun)
    finally:
        gc.enable()
    gc.collect()  # the old pyrender renderer's __del__ runs now
    try:
        assert np.array_equal(new.render(items, sun), first)
    finally:
        new.close()


_EXIT_SCRIPT = r"""
import atexit, json, sys


def report():
    from renderers import platform
    print("at exit:", json.dumps(platform._LIVE), len(platform._OWNERS), flush=True)


# registered before renderers.platform is imported, so it runs after that module's exit handler (LIFO)
atexit.register(report)
from renderers import platform
platform.select(sys.argv[1])
import numpy as np, trimesh
from chocaff.core.camera import Intrinsics
from renderers.label_renderer import RenderItem, process_renderer
from chocaff.scene.lighting import draw_flat_lighting as draw_lighting
from chocaff.scene.materials import rgb_item
from renderers.rgb_renderer import RgbRenderer

K = Intrinsics(fx=300.0, fy=300.0, cx=80.0, cy=60.0, width=160, height=120)
box = trimesh.creation.box(extents=[0.1, 0.1, 0.1])
pose = np.eye(4); pose[2, 3] = -0.5
labels = process_renderer(K)            # kept for the life of the process, as a render worker does
rgb = RgbRenderer(K)
assert (labels.render([RenderItem("b", box, pose, class_id=1)]).labels == 1).sum() > 100
rgb.render([rgb_item("b", box, pose, {"kind": "ceramic"})], draw_lighting(np.random.default_rng(0)))
spare = RgbRenderer(K); spare.close(); del spare   # one closed early: its context object is collected now
print("rendered", flush=True)
"""


@pytest.mark.parametrize("platform", ["egl", "osmesa"])
def test_a_process_that_leaves_its_renderers_open_exits_cleanly(platform, tmp_path):
    """The render workers and the test process keep their renderers to the end: at interpreter exit every
    one still open is closed (the display terminated with the last) before Python tears its modules down,
    and the process exits 0 (CI once saw 139, a crash in the driver after every test had passed)."""
    import subprocess
    import sys
    from pathlib import Path

    from renderers.platform import available

    if not available(platform):
        pytest.skip(f"{platform} is not installed")
    script = tmp_path / "leave_open.py"
    script.write_text(_EXIT_SCRIPT)
    root = Path(__file__).resolve().parents[1]
    res = subprocess.run([sys.executable, "-X", "faulthandler", str(script), platform], capture_output=True,
                         text=True, timeout=300, cwd=root)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "rendered" in res.stdout
    assert 'at exit: {"egl": 0, "osmesa": 0} 0' in res.stdout, res.stdout + res.stderr
