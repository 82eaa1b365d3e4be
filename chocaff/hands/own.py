"""Grasps for a user's own labelled container, fitted once and cached beside its USD file.

Why: `render --objects DIR` used to give a container without a row in the grasp
table table-top frames only. The fitter needs nothing CHOC-specific, so any
labelled container gets the six grasps of a bundled one (bottom, natural and
top; right and left, numbered like the bundled ones from its object id) under
the same contact rule, with the same arm (the anatomical MakeHuman arm by
default). The cache folder is keyed by the hand model and the sha256 of the USD
file's bytes (`<stem>.grasps/<hand>-<first 16 hex digits>/`, a CHOC-layout grasp
folder), so an edited mesh or another arm gets new grasps and an unchanged one
is never refitted. A file that records no object id is numbered by the run
(chocaff.mesh.label_library.assign_object_ids); its grasp ids follow that id,
which its bytes do not hold, so its folder also names the id
(`<hand>-<16 hex>-id<N>`). Left hands are the right ones mirrored where that image meets the contact rule on the
container itself, else fitted on the mirrored container and mirrored back:
a user's mesh need not be symmetric as the library's are.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from chocaff.choc.tables import GRASP_TABLE

CACHE_SUFFIX = ".grasps"


def cache_folder(usd: Path, assigned_id: "int | None" = None, hand: str | None = None) -> Path:
    """Where the grasps of this exact file, fitted with this hand model, live (content-addressed;
    `assigned_id`: the id a run gave a file that records none)."""
    from chocaff.hands.arms import DEFAULT_HAND

    usd = Path(usd)
    digest = hashlib.sha256(usd.read_bytes()).hexdigest()
    tail = "" if assigned_id is None else f"-id{int(assigned_id)}"
    return usd.parent / f"{usd.stem}{CACHE_SUFFIX}" / f"{hand or DEFAULT_HAND}-{digest[:16]}{tail}"


def own_grasps(usd: Path, object_id: int, *, assigned: bool = False, hand: str | None = None) -> Path:
    """The grasp folder of a labelled container, fitting and writing it first when not cached (`assigned`:
    the file records no id and `object_id` was given by the run). Each grasp type is fitted on its own and
    kept when it meets the contact rule; the table's `unfitted` record says why any type is missing
    (`unfitted`). Raises ValueError (naming the object) only when no grasp type fits at all."""
    from chocaff.core.atomic import write_bytes
    from chocaff.hands.arms import hand_model
    from chocaff.hands.build import grasp_rows, write_tables
    from chocaff.mesh.usd_io import read_labelled_usd

    from chocaff.core.paths import check_output_dir, refuse_linked_path

    usd = Path(usd)
    folder = cache_folder(usd, int(object_id) if assigned else None, hand)
    refuse_linked_path(usd.parent, folder / "meshes")  # chocaff's own folder in the user's: never through a link
    if (folder / GRASP_TABLE).is_file():
        return folder
    check_output_dir(folder, "the grasp cache beside the container")  # read-only: one line before fitting
    model = hand_model(hand) if hand else hand_model()
    lm = read_labelled_usd(usd)
    missing: dict[str, str] = {}
    built = grasp_rows(int(object_id), lm.mesh, lm.category, model=model, symmetric=False, unfitted=missing)
    if not built:
        raise ValueError(f"object {object_id}: " + "; ".join(f"{t}: {why}" for t, why in missing.items()))
    for b in built:
        write_bytes(folder / b.row["file"], b.glb)
    extra = {"container": {"file": usd.name, "sha256": hashlib.sha256(usd.read_bytes()).hexdigest()}}
    if missing:
        extra["unfitted"] = dict(sorted(missing.items()))
    write_tables(folder, [b.row for b in built], model, extra=extra)
    return folder


def unfitted(folder: Path) -> dict[str, str]:
    """Grasp type -> why it has no grasp in a fitted folder (empty when all six fit)."""
    from chocaff.core.jsonio import read_json

    raw = read_json(Path(folder) / GRASP_TABLE, "grasp table")
    got = raw.get("unfitted") if isinstance(raw, dict) else None
    return dict(got) if isinstance(got, dict) else {}
