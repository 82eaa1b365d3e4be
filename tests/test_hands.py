"""The procedural hand: proportions, closed outward-facing shells, mirroring, GLB bytes, and the
fitter's contact rule on simple containers."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
import trimesh

from chocaff.hands import alignment, contact, glb
from chocaff.hands import fit as grasp_fit
from chocaff.hands import model as hands
from chocaff.hands.procedural import procedural_hand
from chocaff.core.classes import Category


@pytest.fixture(scope="module")
def model():
    return procedural_hand()


def _parts(hm: hands.HandMesh):
    for pid in np.unique(hm.part):
        vid = np.where(hm.part == pid)[0]
        keep = np.isin(hm.faces[:, 0], vid)
        yield int(pid), trimesh.Trimesh(hm.vertices, hm.faces[keep], process=False)


def test_adult_proportions(model):
    # hand length (wrist crease to middle fingertip) of an adult: about 18-19.5 cm
    assert 0.178 <= model.hand_length <= 0.195
    assert 0.25 <= model.elbow_at <= 0.30  # forearm
    palm_width = 2 * model.palm_half_width_knuckles
    assert 0.075 <= palm_width <= 0.09
    assert model.arm_sections[-1][0] >= 0.5  # the arm reaches well out of a close-up frame
    lengths = {d.name: sum(d.lengths) + d.radii[3] for d in model.digits}
    assert lengths["middle"] > lengths["ring"] > lengths["index"] > lengths["little"]


def test_every_part_is_a_closed_outward_shell(model):
    hm = hands.build_hand_mesh(model, hands.HandPose.open(model))
    parts = dict(_parts(hm))
    assert set(parts) == {0, 1, 2, 3, 4, 5, 6}  # palm, arm, five digits
    for pid, part in parts.items():
        assert part.is_watertight, pid
        fixed = part.copy()
        fixed.fix_normals()
        assert np.array_equal(fixed.faces, part.faces), f"part {pid} has inward faces"
        assert part.volume > 0
    # a finger of about 2 cm thickness and 9 cm length, not a sliver
    assert 15e-6 < parts[4].volume < 40e-6


def test_flexion_curls_toward_the_palm(model):
    index = model.digit("index")
    straight = index.joints((0.0, 0.0, 0.0))
    assert np.allclose(straight[:, 2], straight[0, 2])  # a straight finger stays in the palm plane
    bent = index.joints((0.5, 0.8, 0.5))
    assert bent[3, 2] < straight[3, 2] - 0.03  # tip moved palmar (-z)
    seg = np.linalg.norm(np.diff(bent, axis=0), axis=1)
    assert np.allclose(seg, index.lengths)  # rigid links


def test_mirror_keeps_outward_winding(model):
    hm = hands.build_hand_mesh(model, hands.HandPose.open(model))
    v, f = hands.mirror_y(hm.vertices, hm.faces)
    assert np.allclose(v[:, 1], -hm.vertices[:, 1]) and np.allclose(v[:, [0, 2]], hm.vertices[:, [0, 2]])
    right = trimesh.Trimesh(hm.vertices, hm.faces, process=False)
    left = trimesh.Trimesh(v, f, process=False)
    assert left.volume == pytest.approx(right.volume, rel=1e-9) and left.volume > 0
    # thumb on the radial side: +y for the right hand, -y for the left hand
    thumb = np.where(hm.part == 2)[0]
    assert hm.vertices[thumb, 1].mean() > 0 > v[thumb, 1].mean()


def test_glb_round_trip_and_deterministic_bytes(model):
    hm = hands.build_hand_mesh(model, hands.HandPose.open(model))
    v = hm.vertices.astype(np.float32)
    data = glb.encode_glb(v, hm.faces, (0.8, 0.6, 0.5))
    assert data == glb.encode_glb(v, hm.faces, (0.8, 0.6, 0.5))
    assert data[:4] == b"glTF" and len(data) % 4 == 0
    loaded = trimesh.load(io.BytesIO(data), file_type="glb", force="mesh", process=False)
    assert np.array_equal(np.asarray(loaded.vertices, dtype=np.float32), v)
    assert np.array_equal(loaded.faces, hm.faces)
    colour = loaded.visual.material.baseColorFactor
    assert np.allclose(np.asarray(colour[:3], float) / (255.0 if np.max(colour) > 1 else 1.0), (0.8, 0.6, 0.5), atol=0.01)


def test_penetration_depth_is_exact_for_a_box():
    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    pts = np.array([[0.0, 0.0, 0.049], [0.0, 0.0, 0.051], [0.045, 0.0, 0.0], [0.3, 0.0, 0.0]])
    depth = contact.penetration_depths(box, pts)
    assert depth == pytest.approx([0.001, 0.0, 0.005, 0.0], abs=1e-9)


@pytest.mark.parametrize("grasp_type", ["bottom", "natural", "top"])
def test_fitter_wraps_a_plain_cylinder(grasp_type):
    cyl = trimesh.creation.cylinder(radius=0.035, height=0.12, sections=48)
    cyl.apply_translation((0, 0, 0.06))  # origin at the bottom centre, like the library
    fit = grasp_fit.fit_grasp(cyl, Category.NONSTEM, grasp_type)
    m = fit.metrics
    assert m.share_ok >= 0.99 and m.n_tips >= 3
    # the fitter's own exact check agrees with an independent one (trimesh's signed distance)
    sd = trimesh.proximity.signed_distance(cyl, fit.vertices)  # > 0 inside
    assert (sd < 0.002).mean() >= 0.99
    tips = np.abs(trimesh.proximity.signed_distance(cyl, fit.vertices[list(fit.fingertips)]))
    assert (tips <= 0.005).sum() >= 3
    # the arm leaves the object: the farthest vertex lies along the forearm direction
    far = fit.vertices[np.argmax(np.linalg.norm(fit.vertices - fit.wrist, axis=1))]
    assert np.dot(far - fit.wrist, fit.arm_direction) / np.linalg.norm(far - fit.wrist) > 0.95
    if grasp_type == "bottom":
        assert fit.arm_direction[2] < -0.3  # forearm points down
    if grasp_type == "top":
        assert fit.wrist[2] > 0.12  # hand above the rim


def test_forearm_alignment_points_the_arm_at_the_camera_side():
    for side, sign in (("right", 1.0), ("left", -1.0)):
        for ang in np.linspace(-math.pi, math.pi, 7):
            d = np.array([math.cos(ang), math.sin(ang), -0.3])
            a = alignment.forearm_alignment(d, side)
            c, s = math.cos(a), math.sin(a)
            x, y = c * d[0] - s * d[1], s * d[0] + c * d[1]
            tx, ty = alignment.RIGHT_ARM_TARGET
            assert y < 0 and sign * x > 0  # toward the camera (-y) and the viewer's right/left
            assert math.atan2(y, x) == pytest.approx(math.atan2(ty, sign * tx), abs=1e-9)


def test_a_third_arm_is_its_own_class_and_one_line_in_arms(tmp_path, monkeypatch):
    """What differs between arms (mesh, contact rule, length, description) is the arm's own: a new arm is a
    HandModel subclass plus one entry in chocaff.hands.arms.ARMS, and the fitter and the table writer follow
    it without naming it. Oracle: trimesh's signed distance, not the fitter's checks."""
    import json
    from dataclasses import dataclass, replace

    from chocaff.hands import arms, build
    from chocaff.hands.grasps import TABLE_NAME
    from chocaff.hands.procedural import ProceduralHand

    rule = replace(contact.PROCEDURAL_RULE, name="no vertex inside", every_vertex=True)

    @dataclass(frozen=True)
    class LongArm(ProceduralHand):
        contact_rule = rule
        description = "a test arm: 0.2's hand on an arm 10 cm longer"

    base = procedural_hand()
    longer = base.arm_sections + ((base.arm_sections[-1][0] + 0.1,) + base.arm_sections[-1][1:],)
    monkeypatch.setitem(arms.ARMS, "long", lambda: LongArm(base.digits, base.thumb_variants, arm_sections=longer))
    model = arms.hand_model("long")
    cyl = trimesh.creation.cylinder(radius=0.035, height=0.12, sections=48)
    cyl.apply_translation((0, 0, 0.06))
    built = build.grasp_rows(60, cyl, Category.NONSTEM, model=model)
    build.write_tables(tmp_path, [b.row for b in built], model)
    table = json.loads((tmp_path / TABLE_NAME).read_text())
    assert table["hand"]["model"] == LongArm.description
    assert table["hand"]["arm_length_m"] == pytest.approx(longer[-1][0])
    for b in built:
        mesh = trimesh.load(io.BytesIO(b.glb), file_type="glb", force="mesh", process=False)
        assert trimesh.proximity.signed_distance(cyl, mesh.vertices).max() < contact.MAX_PENETRATION, b.grasp_id
        assert np.ptp(mesh.vertices, axis=0).max() > longer[-1][0], "the longer arm is the one drawn"
    assert grasp_fit.fit_grasp(cyl, Category.NONSTEM, "natural", model).metrics.rule is rule, "judged by its own rule"
    with pytest.raises(ValueError, match="unknown hand model 'short'"):
        arms.hand_model("short")
