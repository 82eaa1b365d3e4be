"""Writing the bundled grasp folder (cad_labels/grasps/) from the container library.

For each of the 48 containers and each grasp type the fitter finds one right-hand
grasp; the left-hand grasp is its mirror image across the object's xz plane (the
library's containers are symmetric about it: mug handles point along +x). The
folder mirrors CHOC's release layout so that `chocaff.hands.grasps` reads bundled and
CHOC grasps alike:

    grasps/meshes/NNNN.glb                 hand + arm, object frame, metres
    grasps/grasp_datastructure.json        {"grasps": [...]}: CHOC fields + extras
    grasps/graspId_2_objectId.json         {"<grasp id>": object id}
    grasps/mapping_graspID_2_changeAngle.json  {"<grasp id>": alignment angle}
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from chocaff._compat import moved
from chocaff.core.atomic import write_bytes, write_json
from chocaff.core.classes import GRASP_TYPES, HAND_SIDES
from chocaff.hands.alignment import forearm_alignment
from chocaff.hands.arms import hand_model
from chocaff.hands.contact import grasp_metrics
from chocaff.hands.fit import FittedGrasp, fit_grasp
from chocaff.hands.glb import encode_glb
from chocaff.hands.grasps import ANGLE_TABLE_NAME, OBJECT_MAP_NAME, TABLE_NAME, bundled_id
from chocaff.hands.model import DIGITS, HandModel, mirror_y

#: Realistic skin tones (sRGB, 0..1), light to dark; a grasp takes one by its object and type.
SKIN_TONES: tuple[tuple[float, float, float], ...] = (
    (0.953, 0.808, 0.706),
    (0.918, 0.741, 0.616),
    (0.863, 0.667, 0.525),
    (0.776, 0.573, 0.431),
    (0.663, 0.463, 0.329),
    (0.553, 0.373, 0.255),
    (0.431, 0.282, 0.188),
    (0.322, 0.204, 0.137),
)

NUMBERING = "id = 6 * object_id + 3 * hand_side + grasp_type (hand_side 0 right, 1 left; grasp_type 0 bottom, 1 natural, 2 top)"


def skin_tone(object_id: int, grasp_type: int) -> tuple[float, float, float]:
    """Deterministic tone shared by the right and left grasp of one (object, type)."""
    return SKIN_TONES[(5 * int(object_id) + 3 * int(grasp_type)) % len(SKIN_TONES)]


def target_offset(object_id: int, grasp_type: int) -> float:
    """A deterministic -15..15 degree spread of the arm's direction around RIGHT_ARM_TARGET, so
    that grasps do not all present the hand to the camera from the same side."""
    return math.radians(5.0 * (((5 * int(object_id) + 3 * int(grasp_type)) % 7) - 3))


@dataclass(frozen=True)
class BuiltGrasp:
    """One table row's worth of data for a written grasp."""

    grasp_id: int
    row: dict
    glb: bytes


def _r(x: float, nd: int = 6) -> float:
    return float(round(float(x), nd)) + 0.0


def grasp_rows(object_id: int, container, category, *, model: HandModel | None = None,
               symmetric: bool = True, unfitted: dict[str, str] | None = None,
               types: Iterable[str] = GRASP_TYPES) -> list[BuiltGrasp]:
    """The six grasps of one container (3 types x right/left), fitted and encoded.

    `symmetric`: the container is its own mirror image across the xz plane (the library's are), so a left
    hand is the right one mirrored. Otherwise the right grasp's mirror image is the left hand when it meets the
    contact rule on the container itself, else the right hand is fitted to the mirrored container and that
    grasp mirrored back: a left hand on the container itself, meeting the same contact rule.
    `unfitted`: each grasp type is fitted on its own; a type no placement holds is left out and its reason
    recorded here (grasp type -> reason, e.g. "left: no bottom grasp meets ..."); without it, the first such
    type raises ValueError (naming the object). `types`: only these grasp types (the others are not tried)."""
    model = model or hand_model()
    mirrored = None
    if not symmetric:
        mirrored = container.copy()
        mirrored.vertices, mirrored.faces = mirror_y(container.vertices, container.faces)
    out: list[BuiltGrasp] = []
    wanted = set(types)
    for t, gtype in enumerate(GRASP_TYPES):
        if gtype not in wanted:
            continue
        try:
            right: FittedGrasp = fit_grasp(container, category, gtype, model)
        except ValueError as exc:
            if unfitted is None:
                raise ValueError(f"object {object_id}: {exc}") from None
            unfitted[gtype] = f"right and left: {exc}"
            continue
        try:
            left = right if mirrored is None or _mirror_holds(container, right, model) else fit_grasp(
                mirrored, category, gtype, model)
        except ValueError as exc:
            if unfitted is None:
                raise ValueError(f"object {object_id}: {exc}") from None
            unfitted[gtype] = f"left: {exc}"
            left = None
        for side, side_name in enumerate(HAND_SIDES):
            fit = right if side == 0 else left
            if fit is None:  # the right hand holds it, the left (fitted on the mirror image) does not
                continue
            if side == 0:
                verts, faces = fit.vertices, fit.faces
                arm = fit.arm_direction
                metrics = fit.metrics
            else:
                verts, faces = mirror_y(fit.vertices, fit.faces)
                arm = fit.arm_direction * np.array([1.0, -1.0, 1.0])
                metrics = grasp_metrics(container, verts, fit.fingertips, rule=model.contact_rule)
            gid = bundled_id(object_id, side, t)
            tone = skin_tone(object_id, t)
            angle = forearm_alignment(arm, side_name, target_offset(object_id, t))
            verts32 = np.asarray(verts, dtype=np.float32)
            glb = encode_glb(verts32, faces, tone, name=f"grasp_{gid:04d}")
            row = {
                "id": gid,
                "object_id": int(object_id),
                "hand_side": side,
                "grasp_type": t,
                "hand_side_name": side_name,
                "grasp_type_name": gtype,
                "alignment_angle": _r(angle, 7),
                "skin_tone": [_r(c, 4) for c in tone],
                "file": f"meshes/{gid:04d}.glb",
                "n_vertices": len(verts32),
                "n_faces": len(faces),
                "fingertip_vertices": {name: int(i) for name, i in zip(DIGITS, fit.fingertips)},
                "forearm_direction": [_r(c) for c in arm],
                "placement": fit.placement,
                "thumb_variant": int(fit.pose.thumb_variant),
                "joint_angles_deg": {name: [_r(math.degrees(a), 2) for a in ang] for name, ang in zip(DIGITS, fit.pose.angles)},
                "contact": {
                    "share_within_2mm": _r(metrics.share_ok, 5),
                    "max_penetration_mm": _r(metrics.max_penetration * 1000, 3),
                    "fingertip_distance_mm": {name: _r(d * 1000, 3) for name, d in zip(DIGITS, metrics.tip_distances)},
                },
            }
            out.append(BuiltGrasp(gid, row, glb))
    return out


def _mirror_holds(container, right: FittedGrasp, model: HandModel) -> bool:
    """The right grasp's mirror image (a left hand) meets the contact rule on the container itself: a container
    (nearly) symmetric about its xz plane needs no left-hand fit of its own."""
    verts, _ = mirror_y(right.vertices, right.faces)
    return grasp_metrics(container, verts, right.fingertips, rule=model.contact_rule).valid


def write_tables(out: Path, rows: list[dict], model: HandModel, extra: dict | None = None) -> None:
    """The three CHOC-layout tables of a grasp folder (written after its meshes, so an interrupted build keeps
    the previous tables)."""
    rows.sort(key=lambda r: r["id"])
    hand: dict[str, Any] = {"hand_length_m": _r(model.hand_length, 4), "forearm_length_m": _r(model.elbow_at, 3),
            "arm_length_m": _r(model.arm_length, 3)}
    if model.description is not None:
        hand["model"] = model.description
    write_json(out / OBJECT_MAP_NAME, {str(r["id"]): r["object_id"] for r in rows})
    write_json(out / ANGLE_TABLE_NAME, {str(r["id"]): r["alignment_angle"] for r in rows})
    write_json(out / TABLE_NAME, {"generator": "chocaff build-grasps", "numbering": NUMBERING, "hand": hand,
                                  **(extra or {}), "grasps": rows})


def build_grasp_folder(
    out: str | Path,
    object_ids: Iterable[int] | None = None,
    *,
    progress: Callable[[int, str], None] | None = None,
    model: HandModel | None = None,
    keep_others: bool = False,
    library_dir: str | Path | None = None,
) -> list[dict]:
    """Fit and write all grasps of the bundled library into `out` (e.g. cad_labels/grasps).

    Ids 0..47 are the procedural containers (`chocaff.mesh.library`, symmetric: a left hand is the right one
    mirrored; every type must fit). Ids from 1000 are the library's real models (`chocaff.mesh.real_models`,
    read from `library_dir`, default the bundled cad_labels/): each grasp type is fitted on its own, for each
    hand on the model itself, and a type that does not fit is left out and recorded under the table's
    `unfitted` ({"<object id>": {grasp type: reason}}). `keep_others`: the rows (and meshes) of objects not
    rebuilt stay in the tables, so adding objects leaves every other grasp as it was.
    Every file is written atomically; the tables are written last, so an interrupted build leaves the
    previous tables in place.
    """
    from chocaff.core.assets import cad_labels_dir
    from chocaff.core.jsonio import read_json
    from chocaff.core.paths import make_output_dir
    from chocaff.mesh import catalogue, library
    from chocaff.mesh.label_library import read_label_library
    from chocaff.mesh.usd_io import read_labelled_usd

    out = make_output_dir(out)  # out/meshes: never through a link planted there
    ids = list(range(len(catalogue.SPECS))) if object_ids is None else [int(i) for i in object_ids]
    model = model or hand_model()
    rows: list[dict] = []
    unfitted: dict[str, dict[str, str]] = {}
    if keep_others and (out / TABLE_NAME).is_file():
        raw = read_json(out / TABLE_NAME, "grasp table")
        rebuilt = set(ids)
        rows = [r for r in raw.get("grasps", []) if int(r["object_id"]) not in rebuilt]
        unfitted = {k: v for k, v in (raw.get("unfitted") or {}).items() if int(k) not in rebuilt}
    real = None
    for oid in ids:
        if oid < len(catalogue.SPECS):
            gen = library.generate(oid)
            built, name = grasp_rows(oid, gen.mesh, gen.spec.category, model=model), gen.name
        else:
            if real is None:
                real = read_label_library(library_dir or cad_labels_dir())
            lm = read_labelled_usd(real.path_for(oid))
            missing: dict[str, str] = {}
            built = grasp_rows(oid, lm.mesh, lm.category, model=model, symmetric=False, unfitted=missing)
            name = lm.name
            if missing:
                unfitted[str(oid)] = dict(sorted(missing.items()))
        for b in built:
            write_bytes(out / b.row["file"], b.glb)
            rows.append(b.row)
        if progress is not None:
            progress(oid, name)
    write_tables(out, rows, model, extra={"unfitted": dict(sorted(unfitted.items(), key=lambda kv: int(kv[0])))}
                 if unfitted else None)
    return rows


# 0.2 chose the arm here: `hand_model`, HANDS and DEFAULT_HAND are chocaff.hands.arms' now (answering for one
# release, with a warning).
__getattr__ = moved(__name__, "chocaff.hands.arms")
