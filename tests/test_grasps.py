"""The grasp table and meshes: the bundled 288 grasps (contact rule on every one, mirror
symmetry, alignment toward the camera), CHOC-root reading, caching, bad input and the
`chocaff build-grasps` command."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from chocaff.hands import contact

from chocaff.choc import tables
from chocaff.hands import grasps

from chocaff.mesh import library
from chocaff.core.classes import GRASP_TYPES, HAND_SIDES
from chocaff.core.errors import ChocaffError
from chocaff.hands.build import SKIN_TONES
from chocaff.hands.model import DIGITS

BUNDLED = grasps.bundled_grasps_dir()


@pytest.fixture(scope="module")
def full_table():
    return grasps.read_grasp_table()


@pytest.fixture(scope="module")
def table(full_table):
    """The 288 grasps of the 48 procedural containers (the real models' own: tests/test_real_models.py)."""
    return {gid: g for gid, g in full_table.items() if g.object_id < 48}


@pytest.fixture(scope="module")
def extras():
    return grasps.grasp_extras()


@pytest.fixture(scope="module")
def containers():
    return {i: library.generate(i).mesh for i in range(48)}


def test_table_is_complete_and_numbered(table, full_table, extras):
    assert sorted(table) == list(range(288))
    for gid, g in table.items():
        assert g.id == gid
        assert g.object_id == gid // 6
        assert g.hand_side == HAND_SIDES[(gid % 6) // 3]
        assert g.grasp_type == GRASP_TYPES[gid % 3]
        assert grasps.bundled_id(g.object_id, g.hand_index, g.type_index) == gid
        assert tuple(round(c, 3) for c in g.skin_tone) in {tuple(round(c, 3) for c in t) for t in SKIN_TONES}
        assert -math.pi <= g.alignment_angle <= math.pi
        assert (BUNDLED / extras[gid]["file"]).is_file()
    assert len({g.skin_tone for g in table.values()}) >= 5  # tones vary
    mapping = json.loads((BUNDLED / grasps.OBJECT_MAP_NAME).read_text())
    assert mapping == {str(g): t.object_id for g, t in full_table.items()}
    angles = json.loads((BUNDLED / grasps.ANGLE_TABLE_NAME).read_text())
    assert {int(k): v for k, v in angles.items()} == {g: t.alignment_angle for g, t in full_table.items()}


def test_bundle_is_small():
    total = sum(p.stat().st_size for p in BUNDLED.rglob("*") if p.is_file())
    assert total < 20 * 2**20  # 288 procedural grasps and the real models' (about 50 kB each)


def test_every_bundled_grasp_holds_its_container(table, extras, containers):
    """README's contact figures on all 288 grasps, every vertex, measured with trimesh's own point-in-mesh and
    signed-distance queries (not chocaff.hands.fit): 100% of hand vertices less than 2 mm inside the container,
    at least four fingertips within 5 mm of its surface; chocaff's grasp_metrics reports the same depths."""
    worst = 0.0
    # boxes carry split vertices along their edges: weld them, point-in-mesh needs a closed surface
    welded_by_object = {i: trimesh.Trimesh(c.vertices, c.faces) for i, c in containers.items()}
    assert all(w.is_watertight for w in welded_by_object.values())
    for gid, g in table.items():
        mesh = grasps.read_grasp_mesh(gid)
        cont, welded = containers[g.object_id], welded_by_object[g.object_id]
        v = np.asarray(mesh.vertices, dtype=np.float64)
        depth = np.zeros(len(v))
        inside = welded.contains(v)
        if inside.any():
            depth[inside] = trimesh.proximity.signed_distance(welded, v[inside])  # > 0 inside
        assert depth.max() < 0.002, (gid, depth.max())
        tips = [extras[gid]["fingertip_vertices"][d] for d in DIGITS]
        _, tip_distance, _ = trimesh.proximity.closest_point(welded, v[tips])
        assert (tip_distance <= 0.005).sum() >= 4, (gid, tip_distance)
        m = contact.grasp_metrics(cont, v, tips)
        assert m.max_penetration == pytest.approx(depth.max(), abs=1e-4), gid
        worst = max(worst, float(depth.max()))
        # the arm is attached to the hand and runs past the elbow (MakeHuman's arm is cut on the upper arm, 37.7 cm
        # from the wrist; the sampler keeps that cut outside the image, scene.sampler.arm_leaves_frame)
        assert np.ptp(mesh.vertices, axis=0).max() > 0.35
    print(f"deepest hand vertex over 288 grasps: {worst * 1000:.2f} mm inside")


def _edge_crossings(mesh: trimesh.Trimesh) -> int:
    """Edges of the mesh that pass through one of its own triangles (one sharing no vertex with the edge), found
    by casting a ray along every edge with trimesh's ray intersector (embree when installed), not with
    chocaff.hands.fit.self_intersections."""
    v, f = np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces)
    e = np.unique(np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1), axis=0)
    d = v[e[:, 1]] - v[e[:, 0]]
    length = np.linalg.norm(d, axis=1)
    loc, ray, tri = mesh.ray.intersects_location(v[e[:, 0]], d / length[:, None], multiple_hits=True)
    t = np.einsum("ij,ij->i", loc - v[e[ray, 0]], d[ray] / length[ray, None])
    inside = (t > 1e-6) & (t < length[ray] - 1e-6)
    apart = ~((f[tri] == e[ray, 0:1]).any(axis=1) | (f[tri] == e[ray, 1:2]).any(axis=1))
    return int((inside & apart).sum())


def test_no_bundled_arm_passes_through_itself(table):
    """The skinned arm's creases never fold through the skin, on every right-hand grasp (left ones are
    their exact mirror images, tested below), by an independent ray cast along every mesh edge."""
    bad = {}
    for gid, g in table.items():
        if g.hand_side != "right":
            continue
        mesh = grasps.read_grasp_mesh(gid)
        m = trimesh.Trimesh(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces), process=False)
        n = _edge_crossings(m)
        if n:
            bad[gid] = n
    assert not bad, bad


def test_edge_crossing_oracle_sees_a_fold():
    """The oracle above fails a mesh that passes through itself: two crossed quads of one mesh."""
    a = trimesh.creation.box((0.1, 0.1, 0.01))
    b = a.copy()
    b.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, (1, 0, 0)))
    assert _edge_crossings(a) == 0
    assert _edge_crossings(trimesh.util.concatenate([a, b])) > 0


def test_left_grasps_mirror_right_grasps(table):
    for oid in range(48):
        for t in range(3):
            r_id, l_id = grasps.bundled_id(oid, 0, t), grasps.bundled_id(oid, 1, t)
            right, left = grasps.read_grasp_mesh(r_id), grasps.read_grasp_mesh(l_id)
            assert np.array_equal(left.vertices[:, [0, 2]], right.vertices[:, [0, 2]])
            assert np.array_equal(left.vertices[:, 1], -right.vertices[:, 1])
            assert np.array_equal(left.faces, right.faces[:, ::-1])
            assert table[r_id].skin_tone == table[l_id].skin_tone
            # mirrored turn: Rz(pi - a) mirrors the aligned right arm across the world yz plane
            d = (table[l_id].alignment_angle - (math.pi - table[r_id].alignment_angle)) % (2 * math.pi)
            assert min(d, 2 * math.pi - d) < 1e-5


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def test_aligned_forearm_points_toward_the_camera(table, extras, containers):
    """After Rz(alignment_angle) the arm runs toward the camera (-y) and to the viewer's side."""
    for gid, g in table.items():
        mesh = grasps.read_grasp_mesh(gid)
        rz = _rz(g.alignment_angle)
        v = np.asarray(mesh.vertices, dtype=np.float64) @ rz.T
        arm = rz @ np.asarray(extras[gid]["forearm_direction"])
        # the table's forearm direction is the mesh's: hand (fingertips) to the arm's far end
        tips = v[list(extras[gid]["fingertip_vertices"].values())].mean(axis=0)
        far = v[np.argmax(np.linalg.norm(v - tips, axis=1))]
        along = (far - tips) / np.linalg.norm(far - tips)
        assert np.dot(along, arm) > math.cos(math.radians(15)), gid
        horiz = arm[:2] / np.linalg.norm(arm[:2])
        assert horiz[1] < -0.75, (gid, horiz)  # toward the camera, within about 40 degrees
        assert (horiz[0] > 0) == (g.hand_side == "right"), (gid, horiz)  # from the viewer's side
        if g.grasp_type == "bottom":
            assert arm[2] < -0.1  # the forearm runs down from the wrist (the upper-arm cut may rise again)
        if g.grasp_type == "top":  # hand over the rim, the forearm level or rising (MakeHuman's forearm about level)
            assert arm[2] > -0.2, (gid, arm)
            assert tips[2] > 0.6 * containers[g.object_id].vertices[:, 2].max(), gid


def test_mesh_cache_returns_read_only_shared_meshes():
    a = grasps.read_grasp_mesh(7)
    assert grasps.read_grasp_mesh(7) is a
    with pytest.raises(ValueError):
        a.vertices[0, 0] = 1.0
    moved = a.copy()
    moved.apply_translation((0.1, 0, 0))
    assert not np.allclose(moved.vertices, a.vertices)


# ----------------------------------------------------------------------------------- CHOC roots


def _choc_root(tmp: Path, layout: str = "grasps", *, with_angles: bool = True) -> Path:
    folder = tmp / layout
    (folder / "meshes").mkdir(parents=True)
    rows = []
    for gid, (oid, side, gtype) in enumerate([(29, 0, 1), (29, 1, 1), (3, 0, "top")]):
        rows.append({"id": gid, "object_id": oid, "hand_side": side, "grasp_type": gtype, "mano_pose": [0.0] * 3})
        box = trimesh.creation.box(extents=(0.05 + 0.01 * gid, 0.02, 0.1))
        box.export(folder / "meshes" / f"{gid:04d}.glb")
    (folder / grasps.TABLE_NAME).write_text(json.dumps({"grasps": rows}))
    if with_angles:
        (tmp / grasps.ANGLE_TABLE_NAME).write_text(json.dumps({"0": 0.5, "1": -0.25, "2": 3.0}))
    return tmp


def test_choc_root_grasps_read_like_bundled_ones(tmp_path):
    root = _choc_root(tmp_path)
    table = grasps.read_grasp_table(root)
    assert sorted(table) == [0, 1, 2]
    assert table[0] == grasps.Grasp(0, 29, "right", "natural", 0.5, grasps.DEFAULT_SKIN_TONE)
    assert table[1].hand_side == "left" and table[1].alignment_angle == -0.25
    assert table[2].grasp_type == "top" and table[2].object_id == 3
    mesh = grasps.read_grasp_mesh(2, root)
    assert isinstance(mesh, trimesh.Trimesh)
    assert np.allclose(mesh.extents, (0.07, 0.02, 0.1))


def test_choc_release_layout_and_toolkit_angle_table(tmp_path):
    # grasps under mixed-reality/extra/ and no angle file: the CHOC toolkit's table shipped in chocaff
    root = _choc_root(tmp_path, "mixed-reality/extra/grasps", with_angles=False)
    table = grasps.read_grasp_table(root)
    toolkit = json.loads(tables.TOOLKIT_ANGLE_TABLE.read_text())
    assert table[1].alignment_angle == pytest.approx(toolkit["1"])
    assert grasps.read_grasp_mesh(0, root).faces.shape[1] == 3


def test_bad_grasp_input_is_reported_with_the_file(tmp_path):
    with pytest.raises(ChocaffError, match="no grasp table"):
        grasps.read_grasp_table(tmp_path)
    root = _choc_root(tmp_path / "a")
    table_path = root / "grasps" / grasps.TABLE_NAME
    raw = json.loads(table_path.read_text())
    raw["grasps"][1]["hand_side"] = "middle"
    table_path.write_text(json.dumps(raw))
    with pytest.raises(ChocaffError, match="hand_side") as exc:
        grasps.read_grasp_table(root)
    assert str(table_path.resolve()) in str(exc.value)
    table_path.write_text("{not json")
    with pytest.raises(ChocaffError, match="malformed grasp table"):
        grasps.read_grasp_table(root)
    root = _choc_root(tmp_path / "b")
    (root / "grasps" / "meshes" / "0001.glb").write_bytes(b"glTF garbage")
    with pytest.raises(ChocaffError, match="0001.glb"):
        grasps.read_grasp_mesh(1, root)
    with pytest.raises(ChocaffError, match="not found"):
        grasps.read_grasp_mesh(9, root)


# ----------------------------------------------------------------------------------- the command


def test_build_grasps_command_reproduces_the_bundled_files(tmp_path):
    """`chocaff build-grasps` rebuilds byte-identical meshes (determinism) into a folder the
    loader reads."""
    from typer.testing import CliRunner

    from chocaff.cli import app

    out = tmp_path / "grasps"
    res = CliRunner().invoke(app, ["build-grasps", "--out", str(out), "--objects", "3"])
    assert res.exit_code == 0, res.output
    table = grasps.read_grasp_table(out)
    assert sorted(table) == list(range(18, 24))
    bundled = grasps.read_grasp_table()
    for gid in table:
        assert (out / "meshes" / f"{gid:04d}.glb").read_bytes() == (BUNDLED / "meshes" / f"{gid:04d}.glb").read_bytes()
        assert table[gid] == bundled[gid]
    # --add fits the new object and keeps the others' rows and meshes as they were
    first = (out / "meshes" / "0018.glb").read_bytes()
    res = CliRunner().invoke(app, ["build-grasps", "--out", str(out), "--objects", "4", "--add"])
    assert res.exit_code == 0, res.output
    added = grasps.read_grasp_table(out)
    assert sorted(added) == list(range(18, 30))
    assert all(added[gid] == table[gid] for gid in table) and (out / "meshes" / "0018.glb").read_bytes() == first
    assert all(added[gid] == bundled[gid] for gid in range(24, 30))
    res = CliRunner().invoke(app, ["build-grasps", "--out", str(out), "--objects", "50"])
    assert res.exit_code != 0
