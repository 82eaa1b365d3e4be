"""The real models of the bundled library (ids 1000-1011, chocaff.mesh.real_models): at their catalogue size,
labelled, with their licence and author and their texture maps, held by the bundled arm (natural and top grasps
for both hands at least, under the contact rule), and part of the default protocol but not of CHOC-AFF's.

Oracles: Sweet Home 3D's catalogue sizes (copied into the table), trimesh's closest-point and signed-distance
queries on the container (not chocaff.hands), the files' own sha256, README's and ATTRIBUTION.md's text."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from chocaff.core.assets import cad_labels_dir, data_dir
from chocaff.core.images import sha256_file
from chocaff.hands import grasps
from chocaff.hands.model import DIGITS
from chocaff.mesh.real_models import CC0, MODELS, file_name
from chocaff.mesh.usd_io import read_labelled_usd, read_usd_info

LIB = cad_labels_dir()


@pytest.fixture(scope="module")
def table():
    return grasps.read_grasp_table()


def test_each_real_model_is_labelled_sized_and_credited():
    attribution = (LIB / "ATTRIBUTION.md").read_text()
    readme = (LIB.parent / "README.md").read_text() if (LIB.parent / "README.md").is_file() else ""
    for m in MODELS:
        path = LIB / file_name(m)
        info = read_usd_info(path)
        assert info["object_id"] == m.object_id and info["category"] == m.category, m.name
        assert info["licence"]["licence"] == m.licence and info["licence"]["author"] == m.author
        lm = read_labelled_usd(path)
        assert lm.mesh.extents[2] == pytest.approx(m.size_cm[2] / 100.0, rel=1e-3), m.name  # its real height
        assert max(lm.mesh.extents[:2]) == pytest.approx(max(m.size_cm[:2]) / 100.0, rel=0.12), m.name
        if m.category != "box":
            assert (lm.labels == 2).any(), m.name  # open: a cavity
        for rec in (info["material"].get("textures") or {}).values():
            assert sha256_file(LIB / rec["file"]) == rec["sha256"], m.name
        assert file_name(m) in attribution and m.author in attribution
        if readme and m.licence != CC0:  # CC-BY asks for the attribution where the data is described
            assert m.author.split(" (")[0] in readme, m.author


def test_real_models_with_printed_labels_carry_their_texture():
    for name in ("milk_carton", "tea_cup_saucer", "medicine_box"):
        m = next(x for x in MODELS if x.name == name)
        maps = read_usd_info(LIB / file_name(m))["material"]["textures"]
        assert "base_color" in maps and maps["base_color"]["width"] >= 64, name


def test_every_real_model_has_natural_and_top_grasps_for_both_hands(table):
    by_object: dict[int, set[tuple[str, str]]] = {}
    for g in table.values():
        by_object.setdefault(g.object_id, set()).add((g.grasp_type, g.hand_side))
    for m in MODELS:
        have = by_object.get(m.object_id, set())
        assert {("natural", "right"), ("natural", "left"), ("top", "right"), ("top", "left")} <= have, (m.name, have)


def test_real_model_grasps_meet_the_contact_rule(table):
    """Every vertex less than 2 mm inside the container (trimesh's signed distance), >= 4 fingertips within 5 mm
    of its surface (trimesh's closest point)."""
    extras = grasps.grasp_extras()
    meshes = {m.object_id: read_labelled_usd(LIB / file_name(m)).mesh for m in MODELS}
    for gid, g in table.items():
        if g.object_id not in meshes:
            continue
        cont = trimesh.Trimesh(meshes[g.object_id].vertices, meshes[g.object_id].faces, process=False)
        v = np.asarray(grasps.read_grasp_mesh(gid).vertices, dtype=np.float64)
        tips = [extras[gid]["fingertip_vertices"][d] for d in DIGITS]
        _, tip_distance, _ = trimesh.proximity.closest_point(cont, v[tips])
        assert (tip_distance <= 0.005).sum() >= 4, (gid, tip_distance)
        near = v[np.all((v >= cont.bounds[0] - 0.01) & (v <= cont.bounds[1] + 0.01), axis=1)]
        if len(near):
            assert trimesh.proximity.signed_distance(cont, near).max() < 0.002, gid


def test_default_protocol_uses_both_and_choc_aff_keeps_chocs_48():
    from chocaff.dataset.protocol import read_protocol

    default = read_protocol(str(data_dir("manifests") / "default.toml"))
    choc = read_protocol(str(data_dir("manifests") / "choc_aff.toml"))
    ids = {m.object_id for m in MODELS}
    assert ids <= set(default.universe_objects) and set(range(48)) <= set(default.universe_objects)
    assert not ids & set(choc.universe_objects or ())


def test_a_users_container_recording_a_real_models_id_does_not_get_its_grasps(tmp_path, table):
    """The bundled rows of object 1000 were fitted to the bundled coffee cup; a user's own file that records id
    1000 (label-mesh's first free id) must be fitted its own, while CHOC's ids keep CHOC's rows."""
    from chocaff.render.inputs import bundled_grasps_for

    bundled = bundled_grasps_for({1000: LIB / file_name(MODELS[0]), 5: tmp_path / "five.usdc"}, table)
    assert {g.object_id for g in bundled.values()} >= {1000, 5}
    users = bundled_grasps_for({1000: tmp_path / "cup.usdc"}, table)
    assert 1000 not in {g.object_id for g in users.values()}
    assert {g.object_id for g in users.values()} >= set(range(48))
