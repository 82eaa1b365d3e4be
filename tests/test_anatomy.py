"""The anatomical arm (MakeHuman / MPFB2, CC0): the bundled extract, linear blend skinning, the
self-intersection check, and the fitter's stricter contact rule on a container (checked with trimesh's
signed distance, an oracle independent of the fitter's own proximity code)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from chocaff.core.classes import Category
from chocaff.hands import anatomy, contact
from chocaff.hands import fit as grasp_fit
from chocaff.hands import model as hands
from chocaff.hands.extract import ASSET_INFO


@pytest.fixture(scope="module")
def model():
    return anatomy.anatomical_hand()


def _zero(model):
    return hands.HandPose(tuple((0.0, 0.0, 0.0) for _ in model.digits))


def test_asset_records_its_source_and_licence():
    info = json.loads(ASSET_INFO.read_text())
    assert info["licence"].startswith("CC0-1.0") and "MPFB2" in info["source"] and "anny" in info["source"]
    assert "MANO" not in info["source"] and "SMPL" not in info["source"]
    asset = anatomy.read_asset()
    assert len(asset["vertices"]) == info["n_vertices"] >= 1800
    assert len(asset["faces"]) == info["n_faces"]
    assert np.allclose(asset["weights"].sum(axis=1), 1.0, atol=1e-5)


def test_mesh_is_one_skin_open_only_at_the_upper_arm_cut(model):
    hm = hands.build_hand_mesh(model, _zero(model))
    mesh = trimesh.Trimesh(hm.vertices, hm.faces, process=False)
    boundary = mesh.edges[trimesh.grouping.group_rows(mesh.edges_sorted, require_count=1)]
    loop = np.unique(boundary)
    # the only opening is the cut: its vertices are the arm's farthest from the wrist (> 0.3 m)
    assert len(loop) > 0 and np.linalg.norm(hm.vertices[loop], axis=1).min() > 0.3
    assert len(mesh.split(only_watertight=False)) == 1
    assert 0.17 <= model.hand_length <= 0.2  # adult hand, wrist to the middle fingertip
    assert np.dot(model.forearm, (-1.0, 0.0, 0.0)) > 0.95


def test_zero_angles_reproduce_the_rest_mesh_and_links_stay_rigid(model):
    asset = anatomy.read_asset()
    rest = hands.build_hand_mesh(model, _zero(model))
    assert np.allclose(rest.vertices, asset["vertices"], atol=1e-6)
    angles = [(0.0, 0.0, 0.0)] * 5
    angles[2] = (0.6, 0.9, 0.5)  # middle finger
    bent = hands.build_hand_mesh(model, hands.HandPose(tuple(angles)))
    w = asset["weights"]
    moved = np.linalg.norm(bent.vertices - rest.vertices, axis=1) > 1e-9
    assert not moved[w[:, 7:10].sum(axis=1) == 0].any()  # only vertices weighted to the middle finger move
    for link in (7, 8, 9):  # vertices entirely on one link keep their distances (a rigid motion)
        sel = np.where(w[:, link] > 1 - 1e-6)[0][:40]
        d0 = np.linalg.norm(rest.vertices[sel, None] - rest.vertices[None, sel], axis=-1)
        d1 = np.linalg.norm(bent.vertices[sel, None] - bent.vertices[None, sel], axis=-1)
        assert np.allclose(d0, d1, atol=1e-6)
    # flexion curls toward the palm (-z); the kinematic chain keeps its link lengths
    middle = model.digit("middle")
    j0, j1 = middle.joints((0, 0, 0)), middle.joints((0.6, 0.9, 0.5))
    assert j1[3, 2] < j0[3, 2] - 0.03
    assert np.allclose(np.linalg.norm(np.diff(j1, axis=0), axis=1), middle.lengths)


def test_self_intersection_check_on_known_shapes():
    a = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    b = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    b.apply_translation((0.05, 0.03, 0.02))
    c = b.copy()
    c.apply_translation((0.5, 0.0, 0.0))
    both = trimesh.util.concatenate([a, b])
    apart = trimesh.util.concatenate([a, c])
    assert len(contact.self_intersections(both.vertices, both.faces)) > 0
    assert len(contact.self_intersections(apart.vertices, apart.faces)) == 0
    sphere = trimesh.creation.icosphere(3)
    assert len(contact.self_intersections(sphere.vertices, sphere.faces)) == 0


def test_every_joint_limit_keeps_the_skin_free_of_itself(model):
    """The limits in anatomy.UPPER are where linear blend skinning still leaves every crease clear."""
    for k, digit in enumerate(model.digits):
        for j in range(3):
            angles = [(0.0, 0.0, 0.0)] * 5
            a = [0.0, 0.0, 0.0]
            a[j] = digit.upper[j]
            angles[k] = tuple(a)
            hm = hands.build_hand_mesh(model, hands.HandPose(tuple(angles)))
            assert len(contact.self_intersections(hm.vertices, hm.faces)) == 0, (digit.name, j)


def test_skinned_grasp_meets_the_strict_contact_rule(model):
    cyl = trimesh.creation.cylinder(radius=0.035, height=0.12, sections=48)
    cyl.apply_translation((0, 0, 0.06))
    fit = grasp_fit.fit_grasp(cyl, Category.NONSTEM, "natural", model)
    assert fit.metrics.rule is contact.SKINNED_RULE and fit.metrics.valid
    sd = trimesh.proximity.signed_distance(cyl, fit.vertices)  # > 0 inside
    assert sd.max() < contact.MAX_PENETRATION  # no vertex 2 mm inside
    tips = np.abs(trimesh.proximity.signed_distance(cyl, fit.vertices[list(fit.fingertips)]))
    assert (tips <= contact.TIP_DISTANCE).sum() >= 4
    assert len(contact.self_intersections(fit.vertices, fit.faces)) == 0
    # mirrored for a left hand: still outward, same contact
    v, f = hands.mirror_y(fit.vertices, fit.faces)
    assert np.allclose(v[:, 1], -fit.vertices[:, 1]) and len(contact.self_intersections(v, f)) == 0
