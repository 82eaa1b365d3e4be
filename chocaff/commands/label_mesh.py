"""`chocaff label-mesh`: label a container mesh's faces (graspable / contain) and write OpenUSD.

A scan keeps its texture: the maps its file names (chocaff.mesh.textures) are written beside the USD and named by
its material (chocaff.mesh.usd_io); a map that is missing or unreadable is one warning line naming the file.

All-or-nothing: every input is read, labelled and rendered in memory first, and
files are written only when all of them succeeded, each atomically; if a write
fails, the files this run already wrote are removed again.

Every file records a CHOC object id (`render --objects` places objects by id and
numbers their grasps 6 x id + 0..5). Without `--object-id` the id is, in order:
the one a chocaff USD input records, the one the output file it replaces records
(relabelling keeps an id), else the next free id at or above
`chocaff.mesh.label_library.OWN_ID_BASE` (1000) not recorded by another USD file
in the output folder, given in sorted file-name order (`assign_object_ids`, the
rule `render --objects` applies to files without an id). So a re-run gives the
same ids, and two files of one folder never share one.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

import typer

from chocaff.core.errors import ChocaffError

USD_SUFFIXES = (".usda", ".usdc", ".usd")


@dataclass(frozen=True)
class _Job:
    source: Path
    usd: Path
    preview: Path | None
    coloured: Path | None


def plan_outputs(inputs: list[Path], output: Path, preview: Path | None, coloured: Path | None,
                 fmt: str) -> list[_Job]:
    """Where each input's files go: one input may name files; several inputs need folders."""
    if not inputs:
        raise ChocaffError("no input mesh given")
    single = len(inputs) == 1
    if single and output.suffix.lower() in USD_SUFFIXES:
        return [_Job(inputs[0], output, preview, coloured)]
    if output.suffix.lower() in USD_SUFFIXES:
        raise ChocaffError(f"{len(inputs)} inputs need an output folder, not a file", output)
    if output.exists() and not output.is_dir():
        raise ChocaffError("output must end in .usda, .usdc or .usd, or be a folder", output)
    if output.suffix and not output.is_dir():
        raise ChocaffError(f"output must end in .usda, .usdc or .usd, or be a folder (got {output.suffix!r})", output)
    stems: dict[str, Path] = {}
    for p in inputs:
        if p.stem in stems:
            raise ChocaffError(f"two inputs would write {p.stem}.{fmt} ({stems[p.stem]} and {p})", p)
        stems[p.stem] = p
    for opt, path in (("--preview", preview), ("--export-colored", coloured)):
        if path is not None and not single and path.suffix:
            raise ChocaffError(f"{opt} must be a folder when several inputs are given", path)
    jobs = []
    for p in inputs:
        pv = preview if single and preview is not None and preview.suffix else (preview / f"{p.stem}.png" if preview else None)
        cl = coloured if single and coloured is not None and coloured.suffix else (
            coloured / f"{p.stem}.glb" if coloured else None)
        jobs.append(_Job(p, output / f"{p.stem}.{fmt}", pv, cl))
    return jobs


def plan_ids(usds: list[Path], recorded: list[int | None], *, recursive: bool = True) -> list[tuple[int, bool]]:
    """(object id, assigned?) for each output file `usds[i]`, whose input gave `recorded[i]` (from
    --object-id or a chocaff USD input; None: none). See the module docstring for the rule; an id claimed by
    two files (of this run, or one of them already in the output folder) is a one-line error naming both.
    `recursive`: the folder is scanned as `render --objects` reads it; a single output file (`-o cup.usdc`,
    perhaps in a home folder) is checked against its folder's own files only."""
    from chocaff.mesh.label_library import assign_object_ids, claim, recorded_id, usd_files
    from chocaff.mesh.usd_io import read_usd_info

    def file_id(path: Path) -> int | None:
        try:
            return recorded_id(path, read_usd_info(path))
        except ChocaffError:
            return None  # not a chocaff USD (or unreadable): it records no id, and is replaced or ignored

    folder = usds[0].parent.resolve()
    mine = {u.resolve() for u in usds}
    claimed: dict[int, Path] = {}
    if folder.is_dir():
        for other in usd_files(folder, recursive=recursive):
            oid = None if other.resolve() in mine else file_id(other)
            if oid is not None:
                claim(claimed, oid, other.resolve(), other)
    ids: list[int | None] = []
    for usd, given in zip(usds, recorded):
        oid = given if given is not None else (file_id(usd) if usd.is_file() else None)
        if oid is not None:
            claim(claimed, oid, usd.resolve(), usd)
        ids.append(oid)
    free = assign_object_ids([u.resolve().relative_to(folder).as_posix() for u, i in zip(usds, ids) if i is None],
                             taken=claimed)
    return [(i, False) if i is not None else (free[u.resolve().relative_to(folder).as_posix()], True)
            for u, i in zip(usds, ids)]


def label_one(source: Path, *, category: str, object_id: int | None, up: str, unit: str,
              overrides_path: Path | None, thicken_mm: float = 0.0, params: dict[str, Any] | None = None,
              scale_to_height: float | None = None):
    """(LabelledMesh, method, loaded) for one input file; raises ChocaffError naming it. `scale_to_height`:
    scale the converted mesh uniformly to this height in metres (a model whose catalogue gives its size)."""
    import numpy as np

    from chocaff.mesh.labelled import LabelledMesh
    from chocaff.mesh.labeller import label_faces, plausibility_problem
    from chocaff.mesh.meshio import read_mesh, parse_category

    from chocaff.mesh.labeller import MAX_FACES, too_many_faces
    from chocaff.mesh.meshio import quick_face_count

    cat = parse_category(category, source)
    n_faces = quick_face_count(source)  # a header read: an oversized scan is refused before it is loaded
    if n_faces is not None and n_faces > MAX_FACES:
        raise ChocaffError(too_many_faces(n_faces), source)
    loaded = read_mesh(source, category=cat, up=up, unit=unit)
    if len(loaded.mesh.faces) > MAX_FACES:  # formats without a usable header count (USD, odd files)
        raise ChocaffError(too_many_faces(len(loaded.mesh.faces)), source)
    if scale_to_height is not None:
        from dataclasses import replace

        scaled = loaded.mesh.copy()
        factor = float(scale_to_height) / max(float(scaled.extents[2]), 1e-12)
        scaled.apply_scale(factor)
        loaded = replace(loaded, mesh=scaled, conversion={**loaded.conversion, "scale_to_height_m": float(scale_to_height),
                                                          "height_scale": factor, "changed": True})
    result = label_faces(loaded.mesh, cat, **(params or {}))
    labels = result.labels
    mesh = loaded.mesh
    meta: dict[str, Any] = {"conversion": loaded.conversion}
    if loaded.composed:  # a USD wrapper that references other files: they are part of the source
        meta["source_composed_sha256"] = dict(loaded.composed)
    if thicken_mm > 0:
        from chocaff.mesh.labeller import thicken_single_sheet

        mesh, labels, added = thicken_single_sheet(mesh, result, thicken_mm / 1000.0)
        meta["thicken"] = {"mm": float(thicken_mm), "faces_added": added, "input_faces": int(len(loaded.mesh.faces))}
    if loaded.material is not None:
        meta["material"] = loaded.material
    if overrides_path is not None:
        from chocaff.mesh.overrides import apply_overrides, read_overrides

        ov = read_overrides(overrides_path)
        labels, record = apply_overrides(labels, mesh, ov, overrides_path)
        meta["overrides"] = record
    # checked on the final labels, so overrides can rescue a mesh the labeller misreads
    from chocaff.mesh.labeller import LabelResult

    problem = plausibility_problem(mesh, cat, LabelResult(np.asarray(labels), result.method, result.stats))
    if problem:
        raise ChocaffError(problem, source)
    meta["automatic_labels"] = {
        "contain_faces": int((result.labels == 2).sum()),
        "unresolved_faces": int(result.stats.get("unresolved", 0)),
    }
    if object_id is None and isinstance(loaded.meta.get("object_id"), int):
        object_id = loaded.meta["object_id"]  # relabelling a chocaff USD keeps its CHOC id
    lm = LabelledMesh(mesh=mesh, labels=np.asarray(labels, np.uint8), category=cat,
                      object_id=object_id, name=source.stem, meta=meta)
    return lm, result.method, loaded


def _maps(lm) -> list[str]:
    """The texture roles a labelled mesh carries (written beside its USD)."""
    from chocaff.mesh.textures import maps_of

    return sorted(maps_of(lm.mesh))


def register(app: typer.Typer) -> None:
    @app.command("label-mesh")
    def label_mesh(
        inputs: list[Path] = typer.Argument(..., help="Mesh files: OBJ, PLY, STL, OFF, GLB/GLTF or USD.", show_default=False),
        category: str = typer.Option(..., "--category", "-c", help="box, nonstem or stem.", show_default=False),
        output: Path = typer.Option(..., "--output", "-o", help="OUTPUT.usda|.usdc (one input) or a folder.", show_default=False),
        object_id: Optional[int] = typer.Option(None, "--object-id", help="CHOC object id to record (one input only). Default: a chocaff USD input's id, else the replaced output's, else the next free id >= 1000 in the output folder (sorted file names)."),
        preview: Optional[Path] = typer.Option(None, "--preview", help="Four-view PNG in class colours (a folder for several inputs)."),
        export_colored: Optional[Path] = typer.Option(None, "--export-colored", help="Colour-per-face .glb or .ply (a folder for several inputs: GLB)."),
        up: str = typer.Option("z", "--up", help="Input up axis: x, y, z, -x, -y, -z or auto (z: keep the frame)."),
        unit: str = typer.Option("m", "--unit", help="Input unit: m, cm, mm or auto (m: keep the vertices)."),
        overrides: Optional[Path] = typer.Option(None, "--overrides", help="TOML/JSON file of label corrections (face ranges, boxes, planes)."),
        thicken: float = typer.Option(0.0, "--thicken", help="For single-sheet (zero-thickness) walls: add a contain skin this many mm inside.", metavar="MM"),
        fmt: str = typer.Option("usdc", "--format", help="File format inside an output folder: usdc or usda."),
        gl: str = typer.Option("auto", "--gl", help="OpenGL platform for --preview: auto, egl or osmesa."),
        quiet: bool = typer.Option(False, "--quiet", "-q", help="No per-file summary."),
    ) -> None:
        """Label every face of container meshes as graspable or contain and write labelled OpenUSD (with the scan's
        texture maps beside it)."""
        from chocaff.mesh.meshio import parse_category, size_warning

        fmt_l = fmt.lower().lstrip(".")
        if fmt_l not in ("usdc", "usda"):
            raise ChocaffError(f"unknown --format {fmt!r} (expected usdc or usda)")
        parse_category(category, inputs[0] if inputs else None)
        if object_id is not None and len(inputs) != 1:
            raise ChocaffError("--object-id needs exactly one input")
        if thicken < 0:
            raise ChocaffError(f"--thicken must be >= 0 mm (got {thicken})")
        if object_id is not None:
            from chocaff.core.limits import check_object_id

            check_object_id(object_id, "--object-id")
        for opt, path, ok in (("--preview", preview, (".png",)), ("--export-colored", export_colored, (".glb", ".ply"))):
            if path is not None and path.suffix and path.suffix.lower() not in ok:
                raise ChocaffError(f"{opt} must end in {' or '.join(ok)} (or be a folder)", path)
        jobs = plan_outputs(list(inputs), output, preview, export_colored, fmt_l)
        from chocaff.core.paths import check_output_file

        for job in jobs:  # every output path checked before any mesh is read (a path under a file: one line)
            for opt, path in (("--output", job.usd), ("--preview", job.preview), ("--export-colored", job.coloured)):
                if path is not None:
                    check_output_file(path, opt)

        prepared = []
        for job in jobs:
            t0 = time.perf_counter()
            lm, method, loaded = label_one(job.source, category=category, object_id=object_id, up=up,
                                           unit=unit, overrides_path=overrides, thicken_mm=thicken)
            for warn in [*loaded.conversion.get("warnings", []), size_warning(lm.mesh)]:
                if warn:
                    typer.echo(f"warning: {job.source}: {warn}", err=True)
            png = None
            if job.preview is not None:
                from chocaff.mesh.preview import preview_image

                png = preview_image(lm, platform=gl)
            prepared.append((job, lm, method, loaded, png, time.perf_counter() - t0))
        from dataclasses import replace

        ids = plan_ids([job.usd for job, *_ in prepared], [lm.object_id for _, lm, *_ in prepared],
                       recursive=output.suffix.lower() not in USD_SUFFIXES)
        numbered = [(job, replace(lm, object_id=oid), method, loaded, png, seconds, assigned)
                    for (job, lm, method, loaded, png, seconds), (oid, assigned) in zip(prepared, ids)]

        written: list[Path] = []
        try:
            for job, lm, method, loaded, png, seconds, assigned in numbered:
                from chocaff.mesh.usd_io import write_labelled_usd

                written.extend(write_labelled_usd(job.usd, lm, source_name=job.source.name,
                                                  source_sha256=loaded.sha256, method=method))
                if png is not None and job.preview is not None:
                    from chocaff.core.images import write_png

                    write_png(job.preview, png)
                    written.append(job.preview)
                if job.coloured is not None:
                    from chocaff.mesh.preview import export_coloured

                    export_coloured(job.coloured, lm)
                    written.append(job.coloured)
                if not quiet:
                    areas = lm.area_by_label()
                    share = 100 * areas[2] / max(areas[1] + areas[2], 1e-30)
                    conv = "" if not loaded.conversion.get("changed") else (
                        f", converted (up {loaded.conversion['up']}, scale {loaded.conversion['scale']:g})")
                    maps = _maps(lm)
                    tex = f", texture {'+'.join(maps)}" if maps else ""
                    typer.echo(f"{job.source} -> {job.usd}: {len(lm.mesh.faces)} faces, contain {share:.1f}% of area"
                               f"{conv}{tex}, object id {lm.object_id}{' (assigned)' if assigned else ''} ({seconds:.1f} s)")
        except BaseException:
            for p in written:
                p.unlink(missing_ok=True)
            raise
