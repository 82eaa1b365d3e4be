"""`chocaff build-library`: regenerate the bundled labelled containers in cad_labels/.

The bundled files are labelled by the same labeller users run on their own
meshes (chocaff.mesh.labeller), not by the generator's construction labels: those
serve as the ground truth the labeller is measured against, and each file
records that agreement. `--labels construction` writes the ground truth itself
instead, and says so in the file's method record.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, Sequence

import typer

from chocaff.core.errors import ChocaffError
from chocaff.core.jsonio import read_json
from chocaff.core.paths import relative_parts

INDEX_FILE = "object_datastructure.json"
LABEL_SOURCES = ("labeller", "construction")


def parse_ids(text: str) -> list[int]:
    """'0-47' or '1,4,29-31' -> sorted unique ids, each in 0..47."""
    from chocaff.mesh.catalogue import SPECS

    out: set[int] = set()
    for part in (text or "").split(","):
        m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", part)
        if not m:
            raise ChocaffError(f"bad object id range {part.strip()!r} (expected e.g. 0-47 or 1,4,29)")
        lo, hi = int(m.group(1)), int(m.group(2) if m.group(2) is not None else m.group(1))
        if hi < lo or hi >= len(SPECS):
            raise ChocaffError(f"bad object id range {part.strip()!r} (ids are 0..{len(SPECS) - 1})")
        out.update(range(lo, hi + 1))
    return sorted(out)


def area_agreement(mesh, a, b) -> float:
    """Fraction of the surface area where two per-face labellings agree."""
    import numpy as np

    area = mesh.area_faces
    return float(area[np.asarray(a) == np.asarray(b)].sum() / area.sum())


def label_container(gen, labels: str = "labeller"):
    """(per-face labels, method record) for a generated container."""
    if labels == "construction":
        return gen.truth_labels, {"name": "construction", "library_version": _library_version()}
    if labels != "labeller":
        raise ChocaffError(f"unknown label source {labels!r} (expected {' or '.join(LABEL_SOURCES)})")
    from chocaff.mesh.labeller import label_faces

    result = label_faces(gen.mesh, gen.spec.category)
    return result.labels, dict(result.method)


def _library_version() -> int:
    from chocaff.mesh.library import LIBRARY_VERSION

    return LIBRARY_VERSION


def index_entry(gen) -> dict[str, Any]:
    """The object_datastructure.json row of a container (CHOC fields + file, material, kind)."""
    w, d, h = gen.extents()
    return {
        "id": gen.spec.object_id,
        "category": int(gen.spec.category),
        "name": gen.spec.name,
        "kind": gen.spec.kind,
        "width": round(w, 6),
        "height": round(h, 6),
        "depth": round(d, 6),
        "file": gen.file_name,
        "material": gen.material,
        "faces": int(len(gen.mesh.faces)),
    }


def _read_index(path: Path) -> dict[int, dict[str, Any]]:
    if not path.is_file():
        return {}
    try:
        rows = read_json(path, "library index")["objects"]
        index = {int(r["id"]): r for r in rows}
    except (ValueError, KeyError, TypeError) as exc:
        raise ChocaffError(f"not a library index ({exc}); remove it or choose another --out", path) from None
    for oid, r in index.items():  # a row's file is replaced (and its old file removed): it must lie in the folder
        if "file" in r:
            relative_parts(r["file"], source=path, row=f"object {oid}", root=path.parent)
    return index


def build_library(out: Path, ids: Sequence[int], *, labels: str = "labeller", progress=None) -> list[dict[str, Any]]:
    """Generate, label and write containers `ids` into `out`, and update its index.

    Rows of ids not rebuilt are kept from an existing index, so a partial rebuild
    (`--ids 29`) leaves the rest of the library described.
    """
    from chocaff.mesh import usd_io
    from chocaff.core.atomic import write_json
    from chocaff.mesh.labelled import LabelledMesh
    from chocaff.mesh.library import LIBRARY_VERSION, generate

    from chocaff.core.paths import inside, make_output_dir

    out = make_output_dir(out)  # and no folder linked elsewhere in it
    index = _read_index(out / INDEX_FILE)
    built = []
    for oid in ids:
        gen = generate(oid)
        face_labels, method = label_container(gen, labels)
        agreement = area_agreement(gen.mesh, face_labels, gen.truth_labels)
        lm = LabelledMesh(
            mesh=gen.mesh,
            labels=face_labels,
            category=gen.spec.category,
            object_id=oid,
            name=gen.spec.name,
            meta={
                "material": gen.material,
                "library": {"version": LIBRARY_VERSION, "kind": gen.spec.kind, "agreement_with_construction": round(agreement, 6)},
            },
        )
        usd_io.write_labelled_usd(
            out / gen.file_name,
            lm,
            source_name=f"chocaff.library:{gen.spec.name}",  # provenance string of the bundled files: kept stable
            source_sha256=gen.mesh_sha256(),
            method=method,
        )
        row = index_entry(gen)
        stale = index.get(oid)
        if stale is not None and stale.get("file") != row["file"]:
            inside(out, stale["file"], source=out / INDEX_FILE, row=f"object {oid}").unlink(missing_ok=True)
        index[oid] = row
        built.append({**row, "agreement": agreement, "method": method.get("name", "")})
        if progress is not None:
            progress(built[-1])
    write_json(out / INDEX_FILE, {"objects": [index[k] for k in sorted(index)]})
    return built


def register(app: typer.Typer) -> None:
    @app.command("build-library")
    def build_library_cmd(
        out: Path = typer.Option(None, "--out", help="Output folder (default: the bundled cad_labels/ folder)."),
        ids: str = typer.Option("0-47", "--ids", help="Object ids to rebuild, e.g. 0-47 or 1,4,29."),
        labels: str = typer.Option(
            "labeller", "--labels", help="labeller (default: chocaff's labeller, as users run it) or construction (ground truth)."
        ),
    ) -> None:
        """Regenerate the 48 bundled labelled containers (USD) and object_datastructure.json."""
        from chocaff.core.assets import cad_labels_dir

        folder = out if out is not None else cad_labels_dir()
        if labels not in LABEL_SOURCES:
            raise ChocaffError(f"unknown --labels {labels!r} (expected {' or '.join(LABEL_SOURCES)})")

        def report(row: dict[str, Any]) -> None:
            typer.echo(
                f"{row['id']:4d}  {row['file']:32s} {row['faces']:6d} faces  "
                f"agreement with construction {100 * row['agreement']:6.2f}%"
            )

        rows = build_library(folder, parse_ids(ids), labels=labels, progress=report)
        worst = min(r["agreement"] for r in rows)
        typer.echo(f"wrote {len(rows)} containers to {folder} (lowest agreement {100 * worst:.2f}%)")
