"""`mixed-reality/extra/` of a generated CHOC root, laid out as the CHOC release ships it.

CHOC's tools and renderer read more than the frames: the CHOC toolkit looks up
an object's width/height/depth by list position in
`extra/object_models/object_datastructure.json` (`objects[object_id]`), CHOC's
renderer loads `object_models/meshes/<shapenet_name>.glb` and the grasp meshes
named by `grasps/grasp_datastructure.json` (`meshes/NNNN.glb`), NOCS users take
the category's average training scale factor from the table's top-level
`categories`. This module writes all of it for the objects and grasps a run
used, from the same meshes the frames were rendered with, so every name in a
table points at a file in the root:

    extra/object_models/object_datastructure.json
    extra/object_models/meshes/<shapenet_name>.glb     object frame: origin bottom centre, z up, metres
    extra/grasps/grasp_datastructure.json              the rows of the grasps of those objects
    extra/grasps/meshes/NNNN.glb                       hand + forearm in the object's frame
    extra/grasps/graspId_2_objectId.json               {"<grasp id>": object id}
    extra/grasps/mapping_graspID_2_changeAngle.json    {"<grasp id>": alignment angle, radians}

Meshes are stored exactly as the grasp meshes are (`chocaff.hands.glb.encode_glb`:
positions in the object frame, z up), so object and hand line up when both are
loaded the same way. The tables' dimensions are measured on the mesh, the same
numbers the NOCS maps are normalised with (`object_dims`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from chocaff.core import atomic
from chocaff.core.classes import Category

OBJECT_MODELS = "object_models"
GRASPS = "grasps"


def object_dims(mesh) -> tuple[float, float, float]:
    """(width, height, depth) in metres as CHOC's object table has them: x, z (vertical) and y extents."""
    ext = np.asarray(mesh.bounds[1], dtype=np.float64) - np.asarray(mesh.bounds[0], dtype=np.float64)
    return float(ext[0]), float(ext[2]), float(ext[1])


def mesh_file_stem(object_id: int, name: str) -> str:
    """The object's `shapenet_name`: the stem of its mesh file (CHOC names meshes after their ShapeNet source;
    chocaff's objects have none, so the stem is the id and name)."""
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in str(name)) or "object"
    return f"{int(object_id):04d}_{safe}"


def object_row(object_id: int, lm) -> dict[str, Any]:
    """One `objects[]` row: CHOC's fields plus chocaff's `file`, `material`, `faces`, `source`."""
    w, h, d = object_dims(lm.mesh)
    stem = mesh_file_stem(object_id, lm.name)
    return {
        "id": int(object_id),
        "category": int(lm.category),
        "name": lm.name or stem,
        "shapenet_name": stem,
        "width": round(w, 6),
        "height": round(h, 6),
        "depth": round(d, 6),
        # Blender's automatic texture space is the bounding box: half-size per object axis (x, y, z).
        "texture_space_variable": [round(w / 2, 6), round(d / 2, 6), round(h / 2, 6)],
        # The scale the mesh was rendered at, per axis: chocaff renders every object at its true size.
        "scales": [1.0, 1.0, 1.0],
        "file": f"meshes/{stem}.glb",
        "faces": int(len(lm.mesh.faces)),
        "material": lm.meta.get("material"),
    }


def category_rows(rows: Iterable[Mapping[str, Any]], training_ids: Iterable[int]) -> list[dict[str, Any]]:
    """Top-level `categories`: per category (0 box, 1 nonstem, 2 stem, in that order) the mean space diagonal
    of its training objects in millimetres (`average_train_scale_factor`: CHOC's NOCS code multiplies predicted
    NOCS by it to get millimetres, as the toolkit does with `get_space_dag(..., scale=1000)`); None when the
    run has no training object of that category."""
    training = set(int(i) for i in training_ids)
    out = []
    for cat in Category:
        diags = [1000.0 * math.sqrt(r["width"] ** 2 + r["height"] ** 2 + r["depth"] ** 2)
                 for r in rows if r["category"] == int(cat) and r["id"] in training]
        out.append({"id": int(cat), "name": cat.label,
                    "average_train_scale_factor": round(float(np.mean(diags)), 4) if diags else None,
                    "n_train_objects": len(diags)})
    return out


def object_table(rows: list[dict[str, Any]], training_ids: Iterable[int]) -> dict[str, Any]:
    """The object table: `objects[i]` is object i (the toolkit indexes by list position), null where a
    run's objects skip an id."""
    by_id = {r["id"]: r for r in rows}
    n = max(by_id) + 1 if by_id else 0
    return {"categories": category_rows(rows, training_ids), "objects": [by_id.get(i) for i in range(n)],
            "generator": "chocaff render"}


def write_extra(out: Path, meshes: Mapping[int, Any], grasp_dir: Path, grasps: Mapping[int, Any],
                training_ids: Iterable[int], grasp_dirs: "Mapping[int, Path] | None" = None,
                assigned_ids: "Mapping[str, int] | None" = None) -> dict[str, str]:
    """Write `out/mixed-reality/extra/` for the objects `meshes` (id -> LabelledMesh) and the grasps of those
    objects (`grasps`: id -> chocaff.choc.tables.Grasp, rows and meshes read from `grasp_dir`, or from
    `grasp_dirs[grasp id]` for grasps fitted to the user's own containers and cached beside them).
    `assigned_ids` (file name -> id, for files that recorded none) goes into the object table, so the root says
    which of the user's files each id is.

    Returns path relative to `out` -> sha256 of every file written. Grasp meshes are hard-linked where possible.
    """
    from chocaff.choc.tables import ANGLE_TABLE, GRASP_TABLE, OBJECT_MAP, OBJECT_TABLE
    from chocaff.core.images import sha256_bytes, sha256_file
    from chocaff.core.jsonio import read_json
    from chocaff.hands.glb import encode_glb

    extra = Path(out) / "mixed-reality" / "extra"
    written: dict[str, str] = {}

    def put(path: Path, data: bytes, link_from: Path | None = None) -> None:
        if link_from is None:
            atomic.write_bytes(path, data)
        else:
            atomic.link_or_write(link_from, data, path)
        written[path.relative_to(out).as_posix()] = sha256_bytes(data)

    def put_json(path: Path, doc: Any) -> None:
        atomic.write_json(path, doc)
        written[path.relative_to(out).as_posix()] = sha256_file(path)

    rows = []
    for oid in sorted(meshes):
        lm = meshes[oid]
        row = object_row(oid, lm)
        rows.append(row)
        colour = ((row["material"] or {}).get("base_color") or (0.8, 0.8, 0.8))[:3]
        glb = encode_glb(np.asarray(lm.mesh.vertices), np.asarray(lm.mesh.faces), colour, name=row["shapenet_name"],
                         extras={"object_id": oid, "category": Category(row["category"]).label,
                                 "frame": "origin bottom centre, z up, metres"})
        put(extra / OBJECT_MODELS / row["file"], glb)
    table_doc = object_table(rows, training_ids)
    if assigned_ids:
        table_doc["assigned_object_ids"] = dict(assigned_ids)
    put_json(extra / OBJECT_MODELS / OBJECT_TABLE, table_doc)

    used = {gid: g for gid, g in sorted(grasps.items()) if g.object_id in meshes}
    folder_of = {gid: Path((grasp_dirs or {}).get(gid, grasp_dir)) for gid in used}
    raw = read_json(Path(grasp_dir) / GRASP_TABLE, "grasp table")
    table = {k: v for k, v in raw.items() if k != "grasps"} if isinstance(raw, dict) else {}
    raw_rows = []
    for folder in sorted(set(folder_of.values()) | {Path(grasp_dir)}):
        doc = raw if folder == Path(grasp_dir) else read_json(folder / GRASP_TABLE, "grasp table")
        raw_rows += [r for r in (doc.get("grasps", []) if isinstance(doc, dict) else doc)
                     if folder_of.get(int(r.get("id", r.get("grasp_id")))) == folder]
    table["grasps"] = sorted(raw_rows, key=lambda r: int(r.get("id", r.get("grasp_id"))))
    for r in table["grasps"]:
        r.setdefault("file", f"meshes/{int(r.get('id', r.get('grasp_id'))):04d}.glb")
    for gid in used:
        src = folder_of[gid] / "meshes" / f"{gid:04d}.glb"
        put(extra / GRASPS / "meshes" / f"{gid:04d}.glb", src.read_bytes(), link_from=src)
    for name, doc in ((GRASP_TABLE, table),
                      (OBJECT_MAP, {str(gid): int(g.object_id) for gid, g in used.items()}),
                      (ANGLE_TABLE, {str(gid): float(g.alignment_angle) for gid, g in used.items()})):
        put_json(extra / GRASPS / name, doc)
    return written

