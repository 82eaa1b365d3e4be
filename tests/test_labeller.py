"""The geometric labeller on the bundled library and on third-party-style meshes.

Pass marks are the figures README states as measured: 100.00% of surface area agrees with the
library's construction labels; on meshes built differently (CSG, separate handle, damaged like real files)
100.0% of the cavity area is contain and >= 98.5% of the outer area graspable (the original targets were 99%
and 95%).
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

import label_fixtures as fx
from chocaff.core.classes import Category
from chocaff.mesh.labeller import (
    LabelResult,
    fill_unknown,
    hemisphere_directions,
    label_faces,
    lid_levels,
    plausibility_problem,
    thicken_single_sheet,
    weld_adjacency,
)

#: README's measured figures are the pass marks: contain covers 100.0% of the cavity area in every variant
#: (0.9995 rounds to it), graspable >= 98.5% of the outer area, and the library agrees on 100.00% of its area.
CONTAIN_TARGET = 0.9995
GRASPABLE_TARGET = 0.985
LIBRARY_TARGET = 0.99995


def _check(f: fx.Fixture, category: Category) -> LabelResult:
    result = label_faces(f.mesh, category)
    assert result.labels.shape == (len(f.mesh.faces),)
    assert set(np.unique(result.labels)) <= {1, 2}
    inner, outer = fx.score(result.labels, f)
    assert inner >= CONTAIN_TARGET, f"{f.name}: only {inner:.4f} of the cavity area is contain"
    assert outer >= GRASPABLE_TARGET, f"{f.name}: only {outer:.4f} of the outer area is graspable"
    assert plausibility_problem(f.mesh, category, result) is None
    return result


# ----------------------------------------------------------------------------- library


@pytest.mark.parametrize("object_id", [0, 1, 2, 5, 7, 8, 11, 12, 18])  # one of each kind
def test_library_agreement(object_id):
    from chocaff.mesh import library

    gen = library.generate(object_id)
    result = label_faces(gen.mesh, gen.spec.category)
    area = gen.mesh.area_faces
    agreement = area[result.labels == gen.truth_labels].sum() / area.sum()
    assert agreement >= LIBRARY_TARGET, f"{gen.name}: {agreement:.5f}"
    if gen.spec.category is Category.BOX:
        assert (result.labels == 1).all()
    else:
        assert (result.labels == 2).any() and (result.labels == 1).any()


# ----------------------------------------------------------------------------- third-party style

_BASES = {
    "cup": lambda: fx.boolean_cup(),
    "flared_thin_tilted20": lambda: fx.boolean_cup(radius=0.03, radius_top=0.042, wall=0.0015, base=0.004, tilt_deg=20),
    "tapered_1mm_thickbase": lambda: fx.boolean_cup(radius=0.035, radius_top=0.03, wall=0.001, base=0.012, segments=64),
    "mug_separate_handle": lambda: fx.mug_with_handle(),
    "stem_glass": lambda: fx.stem_glass(),
}
_CATEGORY = {"stem_glass": Category.STEM}
_DAMAGE = {
    "clean": lambda f: f,
    "inconsistent_winding": fx.flip_some,
    "inverted_normals": fx.flip_all,
    "duplicated_vertices": fx.unweld,
    "not_watertight": lambda f: fx.punch_holes(fx.subdivided(f)),
    "other_tessellation": fx.subdivided,
}


@pytest.fixture(scope="module")
def bases():
    return {k: make() for k, make in _BASES.items()}


@pytest.mark.parametrize("damage", list(_DAMAGE))
@pytest.mark.parametrize("base", list(_BASES))
def test_third_party_meshes(bases, base, damage):
    f = _DAMAGE[damage](bases[base])
    if damage == "duplicated_vertices":
        assert not f.mesh.is_watertight  # really unwelded
    if damage == "not_watertight":
        assert not f.mesh.is_watertight
    _check(f, _CATEGORY.get(base, Category.NONSTEM))


def test_internal_faces_do_not_disturb(bases):
    _check(fx.with_internal_disc(bases["cup"]), Category.NONSTEM)


def test_rim_sheets_not_joined(bases):
    f = fx.without_rim(bases["cup"])
    assert not f.mesh.is_watertight
    _check(f, Category.NONSTEM)


def _rim_mask(f: fx.Fixture, top: float) -> np.ndarray:
    """Faces on top of the rim: above `top`, material-outward normal within 45 degrees of +z
    (manifold3d winds the fixtures outwards, so the face normal is the material-outward one)."""
    c, n = f.mesh.triangles_center, f.mesh.face_normals
    return (c[:, 2] > top - 1e-9) & (n[:, 2] > np.cos(np.radians(45)))


@pytest.mark.parametrize("damage", ["clean", "inverted_normals", "duplicated_vertices"])
def test_rounded_rim_is_graspable(damage):
    # a thick (6 mm) wall with a half-round bead on top: the bead's inner half lies under the
    # lid and sees only the lid and the cavity, yet a hand rests on it, so it is graspable
    base = fx.rounded_rim_cup(wall=0.006)
    f = _DAMAGE[damage](base)
    rim = _rim_mask(base, 0.09)
    inner_half = rim & (np.einsum("ij,ij->i", base.mesh.face_normals[:, :2], base.mesh.triangles_center[:, :2]) < 0)
    assert inner_half.sum() >= 48
    result = _check(f, Category.NONSTEM)
    assert (result.labels[rim] == 1).all()
    assert result.stats["rim_faces"] >= inner_half.sum()
    # the bead's flank past 45 degrees rolls down into the cavity: contain, as the inner wall
    flank = (base.truth == 2) & (base.mesh.triangles_center[:, 2] > 0.09)
    assert flank.any() and (result.labels[flank] == 2).all()
    if damage == "clean":
        # without the rim rule the rays call the inner half of the bead contain
        plain = label_faces(f.mesh, Category.NONSTEM, rim_max_angle_deg=0.0)
        assert (plain.labels[inner_half] == 2).mean() > 0.9


def test_flat_rim_of_thick_cup_is_graspable():
    f = fx.boolean_cup(wall=0.008, base=0.01)
    rim = _rim_mask(f, 0.095)
    assert rim.sum() >= 48
    result = _check(f, Category.NONSTEM)
    assert (result.labels[rim] == 1).all()


def test_handle_rising_above_the_rim():
    # the full hull's top then floats over the opening: a cut-off lid at the rim ring is found
    f = fx.mug_with_handle(handle_z=0.09)
    assert f.mesh.bounds[1, 2] > 0.11
    result = _check(f, Category.NONSTEM)
    assert result.stats["lid_level"] is not None


def test_several_components_and_tilted_top_keep_face_order(bases):
    f = bases["mug_separate_handle"]
    assert len(f.mesh.split(only_watertight=False)) >= 2
    result = label_faces(f.mesh, Category.NONSTEM)
    # every handle face (appended after the cup's) is graspable
    n_handle = int((np.arange(len(f.mesh.faces)) >= len(f.mesh.faces) - 32 * 12 * 2).sum())
    assert (result.labels[-n_handle:] == 1).mean() > 0.95


def test_box_all_graspable_and_method_recorded():
    box = fx.closed_box()
    result = label_faces(box, Category.BOX)
    assert (result.labels == 1).all()
    assert result.method["category"] == "box"
    open_result = label_faces(fx.boolean_cup().mesh, "nonstem")
    assert open_result.method["name"] and open_result.method["params"]["rays_per_side"] == 64


def test_deterministic(bases):
    a = label_faces(bases["stem_glass"].mesh, Category.STEM)
    b = label_faces(bases["stem_glass"].mesh, Category.STEM)
    np.testing.assert_array_equal(a.labels, b.labels)
    assert a.method == b.method


def test_unknown_parameter_rejected():
    with pytest.raises(ValueError, match="unknown labeller parameters"):
        label_faces(fx.closed_box(), Category.NONSTEM, rays=3)


# ----------------------------------------------------------------------------- plausibility


def test_closed_box_called_open_container_has_no_cavity():
    box = fx.closed_box()
    for cat in (Category.NONSTEM, Category.STEM):
        problem = plausibility_problem(box, cat, label_faces(box, cat))
        assert problem and "cavity" in problem


def test_open_box_called_stem_has_no_stem():
    # an open-topped box has a cavity but no narrow stem
    outer = trimesh.creation.box((0.08, 0.06, 0.12))
    outer.apply_translation((0, 0, 0.06))
    import manifold3d as mf

    solid = mf.Manifold.cube((0.08, 0.06, 0.12), center=True).translate((0, 0, 0.06)) - mf.Manifold.cube(
        (0.074, 0.054, 0.2), center=True
    ).translate((0, 0, 0.105))
    mesh = fx._tm(solid)
    result = label_faces(mesh, Category.STEM)
    problem = plausibility_problem(mesh, Category.STEM, result)
    assert problem and "stem" in problem
    assert plausibility_problem(mesh, Category.NONSTEM, label_faces(mesh, Category.NONSTEM)) is None


# ----------------------------------------------------------------------------- pieces


def test_hemisphere_directions_cover_evenly():
    d = hemisphere_directions(256)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    assert (d[:, 2] > 0).all()
    assert abs(d[:, 2].mean() - 0.5) < 0.01  # uniform in solid angle
    assert np.linalg.norm(d[:, :2].mean(axis=0)) < 0.02


def test_weld_adjacency_and_fill():
    f = fx.unweld(fx.boolean_cup())
    adj = weld_adjacency(f.mesh)
    assert len(adj) >= 1.4 * len(f.mesh.faces)  # unwelded faces still find their neighbours
    labels = f.truth.copy()
    holes = np.zeros(len(labels), bool)
    holes[::7] = True
    labels[holes] = 0
    filled = fill_unknown(labels, adj, f.mesh.area_faces)
    assert (filled != 0).all()
    assert (filled == f.truth).mean() > 0.97


def test_lid_levels_find_the_rim_ring():
    f = fx.mug_with_handle(handle_z=0.09)
    levels = lid_levels(np.asarray(f.mesh.vertices), (0.9,))
    assert levels[0] is None
    assert any(lv is not None and abs(lv - 0.1) < 1e-6 for lv in levels)


def test_single_sheet_walls_are_reported_and_thicken_gives_both_sides():
    sheet = fx.flip_some(fx.Fixture("s", fx.single_sheet_cup(), np.ones(0, np.uint8))).mesh
    result = label_faces(sheet, Category.NONSTEM)
    assert (result.single_sheet != 0).all()  # every face: outside on one side, cavity on the other
    problem = plausibility_problem(sheet, Category.NONSTEM, result)
    assert problem and "single surfaces" in problem and "--thicken" in problem
    mesh, labels, added = thicken_single_sheet(sheet, result, 0.001)
    n = len(sheet.faces)
    assert added == n and len(mesh.faces) == 2 * n
    np.testing.assert_array_equal(mesh.vertices[: len(sheet.vertices)], sheet.vertices)  # input kept
    assert (labels[:n] == 1).all() and (labels[n:] == 2).all()
    # the skin lies inside: nearer the axis on the wall, above the bottom
    skin = mesh.triangles_center[n:]
    orig = sheet.triangles_center
    wall = np.abs(sheet.face_normals[:, 2]) < 0.5
    assert (np.hypot(*skin[wall, :2].T) < np.hypot(*orig[wall, :2].T)).all()
    # and labelling the thickened mesh again agrees with itself: it is now a proper double wall
    again = label_faces(mesh, Category.NONSTEM)
    assert (again.labels == labels).mean() > 0.99
    assert plausibility_problem(mesh, Category.NONSTEM, again) is None
