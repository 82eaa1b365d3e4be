"""A new-data run's inputs, resolved once in the driver: objects, backgrounds, grasps, protocol, frame plan.

Why once: every worker needs the same objects, photos, grasps and frames; reading and checking them
in the driver turns bad input into one line before any frame is rendered, and the workers read no
table again (`RunInputs` carries what the grasp tables say of each arm). Containers without a grasp
in the table get grasps fitted and cached beside their USD (`chocaff.hands.own`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Mapping

from chocaff.core.classes import Category
from chocaff.core.errors import ChocaffError
from chocaff.core.vectors import vec3
from chocaff.render.assets import ArmInfo, ObjectRef, SceneAssets

if TYPE_CHECKING:
    from chocaff.choc.tables import Grasp
    from chocaff.dataset.protocol import Protocol
    from chocaff.render.config import RenderConfig
    from chocaff.scene.backgrounds import Background
    from chocaff.scene.sampler import FrameSpec


@dataclass(frozen=True)
class RunInputs:
    """Everything resolved before rendering, once, in the driver (workers get it pickled; tests and the CLI
    inspect it)."""

    objects: dict[int, ObjectRef]
    backgrounds: dict[str, "Background"]
    grasps: dict[int, "Grasp"]
    grasp_root: Path | None
    protocol: "Protocol"
    frames: tuple["FrameSpec", ...]
    dropped_pairs: int = 0
    notes: tuple[str, ...] = field(default_factory=tuple)
    grasp_roots: dict[int, Path] = field(default_factory=dict)  # grasps fitted to a user's container
    assigned_ids: dict[str, int] = field(default_factory=dict)  # file (relative to --objects) -> id given by this run
    arms: dict[int, ArmInfo] = field(default_factory=dict)  # what the grasp tables say of each grasp's arm

    def assets(self) -> SceneAssets:
        """A process's cache of these inputs' meshes."""
        return SceneAssets(self.objects, self.grasp_root, self.grasp_roots, self.arms)


def resolve_inputs(config: "RenderConfig") -> RunInputs:
    from chocaff.core.assets import cad_labels_dir
    from chocaff.scene.backgrounds import read_backgrounds
    from chocaff.hands.grasps import read_grasp_table
    from chocaff.mesh.label_library import read_label_library
    from chocaff.dataset.protocol import read_protocol
    from chocaff.scene.sampler import plan_frames
    from chocaff.mesh.usd_io import read_usd_info
    from chocaff.core.assets import backgrounds_dir

    k = config.intrinsics
    bgs = read_backgrounds(config.backgrounds or backgrounds_dir(), size=(k.width, k.height))
    if config.background_names is not None:
        missing = sorted(set(config.background_names) - {b.name for b in bgs})
        if missing:
            raise ChocaffError(f"background(s) {', '.join(missing)} not in the folder", config.backgrounds or backgrounds_dir())
        bgs = tuple(b for b in bgs if b.name in set(config.background_names))
    grasp_root = None if config.grasps is None else Path(config.grasps)
    grasps = read_grasp_table(grasp_root)
    found = read_label_library(config.objects or cad_labels_dir(), unnumbered_ok=True)
    if grasp_root is None:
        grasps = bundled_grasps_for(found.paths, grasps)
    # files that record no object id get one clear of the folder's other ids and of the grasp table's objects
    # and grasp ids (their fitted grasps are numbered 6 x id + 0..5): chocaff.mesh.label_library.assign_object_ids
    library = found.numbered(taken={g.object_id for g in grasps.values()}, grasp_ids=grasps)
    ids = sorted(library.paths)
    if config.object_ids is not None:
        library.require(config.object_ids)
        ids = sorted(set(int(i) for i in config.object_ids))
    if not ids:
        raise ChocaffError("no labelled objects (USD with an object_id) found", config.objects or cad_labels_dir())
    objects: dict[int, ObjectRef] = {}
    texture_notes: list[str] = []
    for oid in ids:
        path = library.path_for(oid)
        info = read_usd_info(path)
        try:
            cat = Category.parse(info.get("category"))
        except ValueError as exc:
            raise ChocaffError(str(exc), path) from None
        objects[oid] = ObjectRef(oid, Path(path).resolve(), cat)
        if isinstance((info.get("material") or {}).get("textures"), dict) and config.materials != "random":
            from chocaff.mesh.usd_io import texture_problems

            for problem in texture_problems(path):  # one line each, naming the file; never a silent grey
                if config.materials == "scan":
                    raise ChocaffError(f"{problem} (--materials scan draws every scan with its own texture)", path)
                texture_notes.append(f"object {oid}: {problem} ({Path(path).name})")
    by_object: dict[int, list[int]] = {}
    for g in grasps.values():
        if g.object_id in objects:
            by_object.setdefault(g.object_id, []).append(g.id)
    assigned = {name: oid for name, oid in library.assigned.items() if oid in objects}
    grasps, grasp_roots, fit_notes = _own_grasps(objects, ids, by_object, dict(grasps), set(assigned.values()))
    protocol = read_protocol(config.protocol)
    cats = {oid: objects[oid].category for oid in ids}
    dropped = sum(protocol.assign(oid, b.name, cats[oid]) is None for oid in ids for b in bgs)
    pairs = protocol.pairs(cats, [b.name for b in bgs])
    frames = plan_frames(pairs, by_object, frames_per_pair=config.frames_per_pair,
                         table_top_fraction=config.table_top_fraction, limit=config.limit)
    notes = (tuple(f"{name} records no object id: rendered as object {oid}" for name, oid in assigned.items())
             + fit_notes + tuple(texture_notes)
             + tuple(f"object {oid} has no grasps: table-top frames only" for oid in ids if oid not in by_object))
    arms = arm_infos(grasp_root, grasp_roots, {g.id for g in grasps.values() if g.object_id in objects})
    return RunInputs(objects, {b.name: b for b in bgs}, {g.id: g for g in grasps.values()}, grasp_root, protocol,
                     tuple(frames), dropped, notes, grasp_roots, assigned, arms)


def bundled_grasps_for(paths: "Mapping[int, Path]", grasps: "Mapping[int, Grasp]") -> "dict[int, Grasp]":
    """The bundled grasp rows that hold this run's containers: CHOC's ids (0..47) mean CHOC's objects whatever
    file carries them, but a real model's rows (ids from 1000, chocaff.mesh.real_models) were fitted to that
    bundled file only; a user's own container that records one of those ids gets grasps of its own."""
    from chocaff.core.assets import cad_labels_dir
    from chocaff.mesh.label_library import OWN_ID_BASE

    library = cad_labels_dir().resolve()
    mine = {oid for oid, p in paths.items() if oid >= OWN_ID_BASE and Path(p).resolve().parent == library}
    return {gid: g for gid, g in grasps.items() if g.object_id < OWN_ID_BASE or g.object_id in mine}


def _own_grasps(objects, ids, by_object, grasps, assigned=frozenset()):
    """Grasps for every container the grasp table does not cover, fitted once and cached beside its USD
    (chocaff.hands.own; `assigned`: ids this run gave, which the file's bytes do not record); `by_object`
    gains their ids. Returns (grasps, grasp id -> folder, notes)."""
    from chocaff.choc.tables import read_grasp_table as load_table
    from chocaff.hands.own import own_grasps, unfitted

    roots: dict[int, Path] = {}
    notes: list[str] = []
    for oid in ids:
        if oid in by_object:
            continue
        try:
            folder = own_grasps(objects[oid].path, oid, assigned=oid in assigned)
        except ValueError as exc:
            notes.append(f"object {oid}: no grasp fits ({exc})")
            continue
        table = load_table(folder)
        clash = sorted(set(table) & set(grasps))
        if clash:
            raise ChocaffError(f"grasps fitted to object {oid} reuse grasp ids {clash} of the grasp table; give the "
                               f"object an id whose grasps (6 x id + 0..5) are free", objects[oid].path)
        grasps.update(table)
        roots.update({gid: folder for gid in table})
        by_object[oid] = sorted(table)
        missing = unfitted(folder)
        why = "".join(f"; no {t} grasp ({reason.split(' (best')[0]})" for t, reason in missing.items())
        notes.append(f"object {oid}: {len(table)} grasps fitted{why}, cached in {folder}")
    return grasps, roots, tuple(notes)


def write_extra_tables(out: Path, inputs: RunInputs) -> dict[str, str]:
    """CHOC's `mixed-reality/extra/` (object meshes and table, grasp meshes and tables) for this run's objects.
    Returns path relative to OUT -> sha256 of what it wrote (listed in files.sha256 for `check`)."""
    from chocaff.hands.grasps import grasps_dir
    from chocaff.mesh.usd_io import read_labelled_usd
    from chocaff.render.choc_root import write_extra

    meshes = {oid: read_labelled_usd(ref.path) for oid, ref in sorted(inputs.objects.items())}
    training = {oid for oid, ref in inputs.objects.items()
                if any(inputs.protocol.assign(oid, b, ref.category) == "training" for b in inputs.backgrounds)}
    # grasps fitted to the user's containers (cached beside them) join the table, so `render --choc OUT` knows them
    return write_extra(out, meshes, grasps_dir(inputs.grasp_root), inputs.grasps, training, inputs.grasp_roots,
                       assigned_ids=inputs.assigned_ids)


def arm_infos(grasp_root: Path | None, grasp_roots: dict[int, Path], grasp_ids: set[int]) -> dict[int, ArmInfo]:
    """For each grasp, what its table says of the arm: the forearm direction (a row's `forearm_direction`) and
    the wrist-to-end length (the table's `hand` record); each table read once."""
    from chocaff.core.jsonio import read_json
    from chocaff.hands.grasps import TABLE_NAME, grasp_extras, grasps_dir
    from chocaff.scene.skin import wrist_to_end

    tables: dict[Path, tuple[float | None, dict]] = {}
    out: dict[int, ArmInfo] = {}
    for gid in sorted(grasp_ids):
        folder = grasps_dir(grasp_roots.get(gid, grasp_root))
        if folder not in tables:
            path = folder / TABLE_NAME
            raw = read_json(path, "grasp table") if path.is_file() else {}
            hand = raw.get("hand") if isinstance(raw, dict) else None
            tables[folder] = (wrist_to_end(hand if isinstance(hand, dict) else {}), grasp_extras(folder) if raw else {})
        end, rows = tables[folder]
        direction = (rows.get(int(gid)) or {}).get("forearm_direction")
        out[gid] = ArmInfo(None if direction is None else vec3(direction), end)
    return out
