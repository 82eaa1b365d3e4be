"""Omniverse / Isaac Sim semantics of labelled USD files, read the way Isaac Sim reads them.

The readers below follow the documented attribute conventions, not chocaff's reader:
* legacy SemanticsAPI (Isaac Sim < 5, `isaacsim.core.utils.semantics`): a multiple-apply schema listed in
  `apiSchemas` as `SemanticsAPI:<instance>`, with string attributes `semantic:<instance>:params:semanticType`
  and `semantic:<instance>:params:semanticData`;
* UsdSemantics LabelsAPI (Isaac Sim 5+, Replicator): `SemanticsLabelsAPI:<taxonomy>` with the token array
  `semantics:labels:<taxonomy>`.
Replicator's writers default to the `class` type: the mesh carries the object class (its CHOC category) and
each affordance GeomSubset its part, so both show without settings.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from chocaff.core.assets import cad_labels_dir
from chocaff.core.classes import Category
from chocaff.mesh.labelled import LabelledMesh
from chocaff.mesh.usd_io import write_labelled_usd

PARTS = {1: "graspable", 2: "contain"}


def applied_schemas(prim) -> list[str]:
    """The prim's authored apiSchemas. usd-core ships no Semantics schema plugin, so its GetAppliedSchemas()
    leaves SemanticsAPI out; in Isaac Sim the plugin is registered and the composed list is this one."""
    op = prim.GetMetadata("apiSchemas")
    return list(op.ApplyOperations([])) if op is not None else []


def legacy_semantics(prim) -> dict[str, list[str]]:
    """{semanticType: [semanticData, ...]} of a prim, as Isaac Sim 4 reads SemanticsAPI."""
    out: dict[str, list[str]] = {}
    for schema in applied_schemas(prim):
        if schema.startswith("SemanticsAPI:"):
            inst = schema.split(":", 1)[1]
            typ = prim.GetAttribute(f"semantic:{inst}:params:semanticType").Get()
            data = prim.GetAttribute(f"semantic:{inst}:params:semanticData").Get()
            out.setdefault(str(typ), []).append(str(data))
    return out


def labels_api_semantics(prim) -> dict[str, list[str]]:
    """{taxonomy: [label, ...]} of a prim, as Isaac Sim 5 and Replicator read UsdSemantics labels."""
    out: dict[str, list[str]] = {}
    for schema in applied_schemas(prim):
        if schema.startswith("SemanticsLabelsAPI:"):
            tax = schema.split(":", 1)[1]
            out[tax] = [str(t) for t in prim.GetAttribute(f"semantics:labels:{tax}").Get()]
    return out


def isaac_view(path) -> tuple[str, dict[str, dict[str, list[str]]], dict[str, np.ndarray]]:
    """(mesh class per API, part labels per subset per API, face indices per subset)."""
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(path))
    meshes = [p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    assert len(meshes) == 1
    mesh = meshes[0]
    classes = {"legacy": legacy_semantics(mesh).get("class"), "labels": labels_api_semantics(mesh).get("class")}
    parts, faces = {}, {}
    for child in mesh.GetChildren():
        if child.GetTypeName() == "GeomSubset":
            parts[child.GetName()] = {"legacy": legacy_semantics(child), "labels": labels_api_semantics(child)}
            faces[child.GetName()] = np.asarray(child.GetAttribute("indices").Get())
    return classes, parts, faces


def _lm(category=Category.NONSTEM):
    mesh = trimesh.creation.cylinder(radius=0.04, height=0.1, sections=16)
    labels = np.where(np.arange(len(mesh.faces)) % 4 == 0, 2, 1).astype(np.uint8)
    return LabelledMesh(mesh, labels, category, 29, "cup", {})


@pytest.mark.parametrize("suffix", [".usda", ".usdc"])
def test_isaac_readers_find_object_class_and_part_labels(tmp_path, suffix):
    lm = _lm()
    path = tmp_path / f"cup{suffix}"
    write_labelled_usd(path, lm, source_name="cup.obj", source_sha256="0" * 64, method={"name": "test"})
    classes, parts, faces = isaac_view(path)
    assert classes == {"legacy": ["nonstem"], "labels": ["nonstem"]}
    assert set(parts) == {"graspable", "contain"}
    for name, sem in parts.items():
        for api in ("legacy", "labels"):
            assert sem[api] == {"class": [name], "affordance": [name]}, (name, api)
    per_face = np.zeros(len(lm.labels), np.uint8)
    for cid, name in PARTS.items():
        per_face[faces[name]] = cid
    np.testing.assert_array_equal(per_face, lm.labels)


def _validation_errors(path) -> list[str]:
    from pxr import Usd, UsdValidation

    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    errors = UsdValidation.ValidationContext(validators).Validate(Usd.Stage.Open(str(path)))
    return [f"{e.GetName()}: {e.GetMessage()}" for e in errors]


def test_usd_validation_is_clean(tmp_path):
    for category in Category:
        path = tmp_path / f"{category.label}.usda"
        write_labelled_usd(path, _lm(category), source_name="x.obj", source_sha256="0" * 64, method={"name": "test"})
        assert _validation_errors(path) == []


def test_bundled_library_carries_both_apis():
    from chocaff.mesh.usd_io import read_usd_info

    from chocaff.mesh.real_models import MODELS

    files = sorted(cad_labels_dir().glob("*.usd*"))
    assert len(files) == 48 + len(MODELS)
    for path in files:
        classes, parts, _ = isaac_view(path)
        category = read_usd_info(path)["category"]
        assert classes == {"legacy": [category], "labels": [category]}, path.name
        for name, sem in parts.items():
            assert sem["legacy"]["class"] == sem["labels"]["class"] == [name], path.name
    assert _validation_errors(files[0]) == [] and _validation_errors(files[-1]) == []
