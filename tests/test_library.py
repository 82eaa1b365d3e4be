"""The bundled container library: generator geometry, construction labels, labeller agreement, bundled files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from chocaff.mesh import catalogue
from chocaff.mesh import library as L
from chocaff.mesh import revolve
from chocaff.core.classes import Category
from chocaff.dataset.protocol import read_protocol
from chocaff.commands import library as cmd
from chocaff.core.errors import ChocaffError

ROOT = Path(__file__).resolve().parents[1]
BUNDLED = ROOT / "cad_labels"
ALL_IDS = list(range(48))
OPEN_IDS = [s.object_id for s in catalogue.SPECS if s.category.is_open]
BOX_IDS = [s.object_id for s in catalogue.SPECS if s.category is Category.BOX]


@pytest.fixture(scope="module")
def generated() -> dict[int, L.GeneratedContainer]:
    return {i: L.generate(i) for i in ALL_IDS}


# ------------------------------------------------------------------ ids and categories


def test_ids_and_categories_follow_the_choc_aff_splits():
    """The catalogue against the split protocol file (the one place of the CHOC-AFF split ids) and CHOC's own
    categories of the held-out ids (CHOC-FORMAT.md section 3)."""
    proto = read_protocol("choc_aff")
    assert [s.object_id for s in catalogue.SPECS] == ALL_IDS
    counts = {c: sum(s.category is c for s in catalogue.SPECS) for c in Category}
    assert counts == {Category.BOX: 16, Category.NONSTEM: 16, Category.STEM: 16}
    cat = {s.object_id: s.category for s in catalogue.SPECS}
    split_of = {i: proto.assign(i, "000000.png") for i in ALL_IDS}  # a training background
    held_out = {split: sorted(i for i in ALL_IDS if split_of[i] == split) for split in ("validation", "test_instances")}
    assert held_out == {"validation": [1, 4, 21, 23, 33, 46], "test_instances": [2, 10, 11, 32, 37, 45]}
    for split, ids in held_out.items():  # two of each category per held-out split
        assert {c: sum(cat[i] is c for i in ids) for c in Category} == {c: 2 for c in Category}, split
    expected = {  # CHOC-FORMAT.md section 3
        Category.BOX: (4, 21, 10, 32),
        Category.STEM: (33, 23, 11, 2),
        Category.NONSTEM: (1, 46, 37, 45, 29),
    }
    for c, ids in expected.items():
        assert all(cat[i] is c for i in ids), (c, [i for i in ids if cat[i] is not c])
    training = [i for i in ALL_IDS if split_of[i] == "training"]
    assert training == [0, 3, 5, 6, 7, 8, 9, 12, 13, 14, 15, 16, 17, 18, 19, 20, 22, 24, 25, 26, 27, 28, 29, 30,
                        31, 34, 35, 36, 38, 39, 40, 41, 42, 43, 44, 47]
    cycle = (Category.BOX, Category.NONSTEM, Category.STEM)
    assert [cat[i] for i in training] == [cycle[k % 3] for k in range(len(training))], \
        "the training ids, in ascending order, cycle box, nonstem, stem"
    assert len({s.name for s in catalogue.SPECS}) == 48
    assert len({catalogue.file_name(s) for s in catalogue.SPECS}) == 48


def test_variety_of_kinds_per_category():
    kinds = {c: {s.kind for s in catalogue.SPECS if s.category is c} for c in Category}
    assert {"cereal box", "tea box", "shoe box", "milk carton", "juice carton"} <= kinds[Category.BOX]
    assert {"cup", "mug", "tumbler", "tapered glass"} <= kinds[Category.NONSTEM]
    assert {"wine glass", "flute", "goblet", "cocktail glass"} <= kinds[Category.STEM]
    assert sum(s.has_handle for s in catalogue.SPECS) >= 5


def test_bad_object_id():
    for bad in (-1, 48, "3", 2.0):
        with pytest.raises(ValueError, match="no bundled container"):
            L.generate(bad)  # type: ignore[arg-type]


def test_object_29_stands_in_for_choc_cup(generated):
    g = generated[29]
    w, d, h = g.extents()
    assert g.spec.category is Category.NONSTEM and g.spec.kind == "cup"
    assert h == pytest.approx(0.1185, abs=1e-6)
    assert w / 2 == pytest.approx(0.033, abs=0.001) and d / 2 == pytest.approx(0.033, abs=0.001)


# -------------------------------------------------------------------- geometry sanity


@pytest.mark.parametrize("oid", ALL_IDS)
def test_geometry_sanity(generated, oid):
    g = generated[oid]
    m = g.mesh
    lo, hi = m.bounds
    assert np.linalg.norm(hi - lo) == pytest.approx(0.205, abs=0.066), "space diagonal outside 140-270 mm"
    assert lo[2] == 0.0, "bottom must sit at z = 0"
    assert hi[2] == pytest.approx(m.extents[2]) and m.extents[2] > 0.06, "z is up"
    if not g.spec.has_handle:
        assert np.allclose((lo + hi)[:2] / 2, 0.0, atol=1e-9), "origin at the bottom centre"
    else:  # the body's axis is the origin; the handle sticks out along +x only
        assert lo[1] == pytest.approx(-hi[1]) and hi[0] > -lo[0] + 0.015
    assert 500 <= len(m.faces) <= 6000
    assert np.isfinite(m.vertices).all() and m.vertices.dtype == np.float64
    assert not (m.area_faces < 1e-12).any(), "degenerate faces"
    merged = trimesh.Trimesh(m.vertices.copy(), m.faces.copy(), process=False)
    merged.merge_vertices()
    assert merged.is_watertight and merged.is_winding_consistent
    assert merged.volume > 0, "faces point outwards"
    if g.spec.category.is_open:
        assert m.is_watertight, "surfaces of revolution are watertight as generated"
        assert len(merged.split(only_watertight=True)) == (2 if g.spec.has_handle else 1)
    else:
        assert len(merged.split(only_watertight=False)) == 1
        assert merged.volume == pytest.approx(np.prod(merged.extents), rel=0.2), "a closed box, not a shell"


def _segments_cross(p: np.ndarray, q: np.ndarray, a: np.ndarray, b: np.ndarray) -> bool:
    def orient(u, v, w):
        return np.sign((v[0] - u[0]) * (w[1] - u[1]) - (v[1] - u[1]) * (w[0] - u[0]))

    return orient(p, q, a) * orient(p, q, b) < 0 and orient(a, b, p) * orient(a, b, q) < 0


@pytest.mark.parametrize("oid", OPEN_IDS)
def test_profile_is_a_simple_polygon(oid):
    """The revolved cross-section never crosses itself (else the solid would self-intersect)."""
    pts, seg_labels = revolve.profile(oid)
    assert pts[0, 0] == 0 and pts[-1, 0] == 0 and (pts[1:-1, 0] > 0).all()
    assert len(seg_labels) == len(pts) - 1
    # Labels: graspable from the underside over the whole rim, then contain to the inner bottom.
    change = np.flatnonzero(np.diff(seg_labels.astype(int)))
    assert len(change) == 1 and seg_labels[0] == 1 and seg_labels[-1] == 2
    edge = change[0] + 1  # first contain segment: it starts at the rim's inner edge
    up = revolve.segment_normals(pts)[:, 1]
    cos45 = np.cos(np.radians(revolve.RIM_MAX_ANGLE_DEG))
    top = int(np.argmax(pts[:, 1]))
    assert edge > top, "the rim's apex (and the rim up to its inner edge) is graspable"
    assert up[edge - 1] >= cos45 > up[edge], "boundary where the surface turns down past 45 degrees"
    t = catalogue.spec(oid).param("t")
    assert pts[:, 1].max() - pts[edge, 1] <= 0.5 * t, "contain starts within the rim, not further down"
    closed = np.concatenate([pts, pts[:1]])
    segs = list(zip(closed[:-1], closed[1:]))
    for i in range(len(segs)):
        for j in range(i + 2, len(segs)):
            if i == 0 and j == len(segs) - 1:
                continue
            assert not _segments_cross(*segs[i], *segs[j]), (i, j)
    with pytest.raises(ValueError):
        revolve.profile(BOX_IDS[0])


@pytest.mark.parametrize("oid", OPEN_IDS)
def test_wall_thickness(generated, oid):
    """Rays from the inner wall into the material hit the outer wall 1-3 mm away."""
    g = generated[oid]
    m = g.mesh
    n = m.face_normals
    c = m.triangles_center
    cavity = g.truth_labels == 2
    z_lo = c[cavity, 2].min()
    z_hi = m.bounds[1, 2]
    side = cavity & (np.abs(n[:, 2]) < 0.7) & (c[:, 2] > z_lo + 0.3 * (z_hi - z_lo)) & (c[:, 2] < z_hi - 0.01)
    idx = np.flatnonzero(side)[::7]
    assert len(idx) >= 20
    origins = c[idx] - 1e-6 * n[idx]
    loc, ray, _ = m.ray.intersects_location(origins, -n[idx], multiple_hits=False)
    assert len(ray) >= 0.95 * len(idx)
    dist = np.linalg.norm(loc - origins[ray], axis=1)
    assert 0.001 <= np.median(dist) <= 0.003
    assert np.median(dist) == pytest.approx(g.spec.wall_thickness, rel=0.2)
    assert (dist >= 0.0009).all()


@pytest.mark.parametrize("oid", [s.object_id for s in catalogue.SPECS if s.has_handle])
def test_handle_ends_stay_inside_the_wall(generated, oid):
    """The handle is attached through the outer wall and never reaches the cavity."""
    g = generated[oid]
    m = g.mesh
    body = m.split(only_watertight=False)
    assert len(body) == 2
    body, handle = sorted(body, key=lambda part: -len(part.faces))
    # The inner wall's radius at each height, from the cavity's own vertices.
    cav = np.unique(m.faces[g.truth_labels == 2])
    cz, cr = m.vertices[cav, 2], np.linalg.norm(m.vertices[cav, :2], axis=1)
    keep = cr > 0.5 * cr.max()
    order = np.argsort(cz[keep])
    hv = handle.vertices
    r = np.linalg.norm(hv[:, :2], axis=1)
    inner_r = np.interp(hv[:, 2], cz[keep][order], cr[keep][order])
    assert (r > inner_r + 0.0003).all(), "handle pokes into the cavity"
    assert hv[:, 2].min() > g.spec.param("b")
    # Part of it is inside the wall material (attached), most of it outside (a handle).
    inside = body.contains(hv)
    assert inside.sum() >= 12 and (~inside).mean() > 0.8


# ------------------------------------------------------------------ construction labels


@pytest.mark.parametrize("oid", ALL_IDS)
def test_truth_labels(generated, oid):
    g = generated[oid]
    m, lab = g.mesh, g.truth_labels
    assert lab.dtype == np.uint8 and lab.shape == (len(m.faces),)
    assert set(np.unique(lab)) <= {1, 2}
    if g.spec.category is Category.BOX:
        assert (lab == 1).all()
        return
    area = m.area_faces
    share = area[lab == 2].sum() / area.sum()
    assert 0.25 <= share <= 0.55
    # Contain faces face the axis or up (inside of the cavity); their area exceeds the opening's disc.
    c, n = m.triangles_center[lab == 2], m.face_normals[lab == 2]
    radial = c[:, :2] / np.maximum(np.linalg.norm(c[:, :2], axis=1, keepdims=True), 1e-9)
    assert (np.einsum("ij,ij->i", n[:, :2], radial) < 0.05).all()
    rim_r = np.linalg.norm(c[:, :2], axis=1).max()
    assert area[lab == 2].sum() > np.pi * rim_r**2
    # Graspable faces include everything outside: the outermost faces at each height are graspable.
    assert lab[np.argmax(np.linalg.norm(m.triangles_center[:, :2], axis=1))] == 1
    assert (lab[m.triangles_center[:, 2] < 0.002] == 1).all(), "underside/foot is graspable"


@pytest.mark.parametrize("oid", OPEN_IDS)
def test_whole_rim_is_graspable(generated, oid):
    """The rim's top (material-outward normal within 45 degrees of +z) is graspable; contain
    starts right at its inner edge, where the surface turns down into the cavity."""
    g = generated[oid]
    m, lab = g.mesh, g.truth_labels
    t = g.spec.wall_thickness
    c, n = m.triangles_center, m.face_normals
    near_top = c[:, 2] > m.bounds[1, 2] - t
    rim = near_top & (n[:, 2] >= np.cos(np.radians(revolve.RIM_MAX_ANGLE_DEG)))
    assert rim.sum() >= 2 * revolve.SECTIONS  # the cap's two upward rings (apex on both sides)
    assert (lab[rim] == 1).all()
    top_of_contain = m.vertices[m.faces[lab == 2]][:, :, 2].max()
    assert top_of_contain > m.bounds[1, 2] - t, "contain reaches up to the rim's inner edge"


def test_determinism():
    for oid in (0, 1, 2, 29, 32):
        a, b = L.generate(oid), L.generate(oid)
        assert a.mesh.vertices.tobytes() == b.mesh.vertices.tobytes()
        assert a.mesh.faces.tobytes() == b.mesh.faces.tobytes()
        assert a.truth_labels.tobytes() == b.truth_labels.tobytes()
        assert a.material == b.material
        assert a.mesh_sha256() == b.mesh_sha256()
        if a.spec.category is Category.BOX:
            assert a.mesh.visual.uv.tobytes() == b.mesh.visual.uv.tobytes()


# ------------------------------------------------------------------------- materials


def test_materials(generated):
    kinds = [g.material["kind"] for g in generated.values()]
    patterns = {g.material["texture"]["pattern"] for g in generated.values() if "texture" in g.material}
    assert patterns <= set(catalogue.TEXTURE_PATTERNS)
    # grocery packages carry a print (every cereal, tea, juice and milk box); shoe boxes are plain or striped card
    for g in generated.values():
        if g.spec.kind in ("cereal box", "tea box", "juice carton", "milk carton"):
            assert g.material["texture"]["pattern"] == "package", g.spec.name
    assert 14 <= kinds.count("glass") <= 20, "about a third clear glass: tumblers, wine glasses, flutes, goblets"
    mugs = [g for g in generated.values() if g.spec.kind == "mug"]
    assert sum(min(g.material["base_color"]) > 0.9 for g in mugs) >= 3, "white and cream ceramic mugs"
    assert len({tuple(g.material["base_color"]) for g in generated.values()}) >= 30
    for g in generated.values():
        mat = g.material
        assert set(mat) >= {"kind", "base_color", "opacity", "roughness", "metallic", "ior"}
        assert mat["kind"] in ("glass", "ceramic", "cardboard", "plastic", "metal")
        assert len(mat["base_color"]) == 3 and all(0 <= x <= 1 for x in mat["base_color"])
        assert 0 <= mat["roughness"] <= 1 and 0 <= mat["metallic"] <= 1
        json.dumps(mat, allow_nan=False)
        if mat["kind"] == "glass":
            assert 0.1 <= mat["opacity"] <= 0.3 and mat["ior"] == 1.5
        else:
            assert mat["opacity"] == 1.0
        if g.spec.category is Category.BOX:
            tex = mat["texture"]
            assert mat["kind"] == "cardboard" and tex["pattern"] in catalogue.TEXTURE_PATTERNS
            assert isinstance(tex["seed"], int) and len(tex["colors"]) == 3
            assert tex["colors"][0] == mat["base_color"], "first texture colour is the base (rgb_renderer)"
            uv = g.mesh.visual.uv
            assert uv.shape == (len(g.mesh.vertices), 2) and uv.min() >= 0 and uv.max() <= 1
        else:
            assert "texture" not in mat


def test_box_uvs_follow_the_faces(generated):
    """Each face's UVs are a similarity of its 3D shape (one scale for the whole box): no stretched prints."""
    for oid in BOX_IDS:
        m = generated[oid].mesh
        uv = m.visual.uv[m.faces]
        e3 = np.linalg.norm(m.vertices[m.faces[:, 1]] - m.vertices[m.faces[:, 0]], axis=1)
        e2 = np.linalg.norm(uv[:, 1] - uv[:, 0], axis=1)
        ratio = e2 / e3
        assert ratio.std() / ratio.mean() < 1e-4


# -------------------------------------------------------------- labeller vs construction


#: README: the labeller agrees with the construction truth on 100.00% of surface area for all 48 objects.
LIBRARY_AGREEMENT = 0.99995


@pytest.fixture(scope="module")
def labeller():
    from chocaff.mesh import labeller

    return labeller


@pytest.fixture(scope="module")
def labelled(generated, labeller):
    return {i: labeller.label_faces(g.mesh, g.spec.category) for i, g in generated.items()}


@pytest.mark.parametrize("oid", ALL_IDS)
def test_labeller_agrees_with_construction(generated, labelled, oid):
    g, res = generated[oid], labelled[oid]
    assert res.labels.shape == g.truth_labels.shape
    assert cmd.area_agreement(g.mesh, res.labels, g.truth_labels) >= LIBRARY_AGREEMENT


# ------------------------------------------------------------------------ bundled files


@pytest.fixture(scope="module")
def full_index():
    path = BUNDLED / cmd.INDEX_FILE
    assert path.is_file(), "cad_labels/object_datastructure.json missing: run `chocaff build-library`"
    return json.loads(path.read_text())["objects"]


@pytest.fixture(scope="module")
def bundled_index(full_index):
    """The 48 procedural rows (the real models from 1000: tests/test_real_models.py)."""
    return [r for r in full_index if r["id"] < len(catalogue.SPECS)]


def test_bundled_index_matches_generator(generated, bundled_index, full_index):
    from chocaff.mesh.real_models import MODELS, file_name

    assert [r["id"] for r in bundled_index] == ALL_IDS
    assert [r["id"] for r in full_index] == ALL_IDS + [m.object_id for m in MODELS]
    for row in bundled_index:
        g = generated[row["id"]]
        assert row == json.loads(json.dumps(cmd.index_entry(g)))
        assert (BUNDLED / row["file"]).is_file()
    usd = sorted(p.name for p in BUNDLED.glob("*.usd*"))
    assert usd == sorted(r["file"] for r in full_index), "stray or missing USD files in cad_labels/"
    assert [r["file"] for r in full_index if r["id"] >= 1000] == [file_name(m) for m in MODELS]


def test_bundled_files_match_generator(generated, bundled_index):
    from chocaff.mesh.usd_io import read_labelled_usd

    for row in bundled_index:
        g = generated[row["id"]]
        lm = read_labelled_usd(BUNDLED / row["file"])
        assert lm.object_id == g.spec.object_id and lm.category is g.spec.category and lm.name == g.spec.name
        assert np.array_equal(lm.mesh.faces, g.mesh.faces)
        assert np.allclose(lm.mesh.vertices, g.mesh.vertices, atol=1e-6)
        assert lm.meta["source_sha256"] == g.mesh_sha256(), "generator changed: rerun chocaff build-library"
        assert lm.meta["source_file"] == f"chocaff.library:{g.spec.name}"
        assert lm.meta["material"] == g.material
        assert cmd.area_agreement(g.mesh, lm.labels, g.truth_labels) >= LIBRARY_AGREEMENT
        assert lm.meta["method"]["name"] != "construction", "bundled files must come from the labeller"


def test_bundled_labels_are_the_labellers(generated, labelled, bundled_index):
    from chocaff.mesh.usd_io import read_labelled_usd

    for oid in (0, 1, 23, 29, 46):
        lm = read_labelled_usd(BUNDLED / bundled_index[oid]["file"])
        assert np.array_equal(lm.labels, labelled[oid].labels)
        assert lm.meta["method"] == json.loads(json.dumps(dict(labelled[oid].method)))


# ---------------------------------------------------------------------- build-library


def test_build_library_rebuilds_bundled_bytes(tmp_path, labeller):
    rows = cmd.build_library(tmp_path, [29, 32])
    assert [r["id"] for r in rows] == [29, 32]
    for r in rows:
        assert (tmp_path / r["file"]).read_bytes() == (BUNDLED / r["file"]).read_bytes()
    index = json.loads((tmp_path / cmd.INDEX_FILE).read_text())["objects"]
    assert [r["id"] for r in index] == [29, 32]


def test_build_library_cli_construction_labels(tmp_path):
    from typer.testing import CliRunner

    from chocaff.cli import app
    from chocaff.mesh.usd_io import read_labelled_usd

    res = CliRunner().invoke(app, ["build-library", "--out", str(tmp_path), "--ids", "1,4", "--labels", "construction"])
    assert res.exit_code == 0, res.output
    assert "wrote 2 containers" in res.output
    lm = read_labelled_usd(tmp_path / catalogue.file_name(catalogue.SPECS[1]))
    assert lm.meta["method"]["name"] == "construction"
    assert np.array_equal(lm.labels, L.generate(1).truth_labels)
    # A partial rebuild keeps the other rows of the index.
    res = CliRunner().invoke(app, ["build-library", "--out", str(tmp_path), "--ids", "29", "--labels", "construction"])
    assert res.exit_code == 0, res.output
    index = json.loads((tmp_path / cmd.INDEX_FILE).read_text())["objects"]
    assert [r["id"] for r in index] == [1, 4, 29]


def test_build_library_bad_input(tmp_path):
    for bad in ("48", "5-2", "x", "", "1,,2"):
        with pytest.raises(ChocaffError, match="object id range"):
            cmd.parse_ids(bad)
    assert cmd.parse_ids("0-2,29,1") == [0, 1, 2, 29]
    (tmp_path / cmd.INDEX_FILE).write_text("not json")
    with pytest.raises(ChocaffError, match="object_datastructure.json: malformed library index"):
        cmd.build_library(tmp_path, [1], labels="construction")
    assert not list(tmp_path.glob("*.usdc")), "nothing written when the index is unreadable"
    with pytest.raises(ChocaffError, match="unknown label source"):
        cmd.label_container(L.generate(1), "magic")


def test_object_29_matches_the_real_choc_sample(generated):
    """Posed with the real CHOC frame 000251 (object 29), the stand-in cup covers CHOC's visible cup."""
    import cv2

    from chocaff.core.camera import CHOC_INTRINSICS
    from chocaff.core.images import read_image
    from chocaff.choc.poses import camera_from_object, project_points, read_annotation

    sample = ROOT / "tests" / "data" / "choc-sample" / "mixed-reality"
    ann = read_annotation(sample / "annotations" / "b_000001_001000" / "000251.json")
    mask = read_image(sample / "mask" / "b_000001_001000" / "000251.png", mode="grey")
    assert ann.object_id == 29
    m = generated[29].mesh
    cam = camera_from_object(ann)
    pts = m.vertices @ cam[:3, :3].T + cam[:3, 3]
    uv = project_points(pts, CHOC_INTRINSICS.matrix())
    sil = np.zeros(mask.shape, np.uint8)
    cv2.fillPoly(sil, [np.round(t * 16).astype(np.int32) for t in uv[m.faces]], 1, lineType=cv2.LINE_8, shift=4)
    sil = sil.astype(bool)
    cup, hand = mask == 100, mask == 200
    assert cup.sum() > 1000
    assert (cup & sil).sum() / cup.sum() >= 0.95  # measured 0.974; other cups give 0.69-0.74
    assert (sil & (cup | hand)).sum() / sil.sum() >= 0.95  # measured 0.976
