"""`chocaff export`: a dataset in another tool's format (COCO for detectors, BOP for 6D pose estimation)."""

from __future__ import annotations

from pathlib import Path

import typer

FORMATS = ("coco", "bop")
COCO_MODES = ("class", "instance")


def register(app: typer.Typer) -> None:
    @app.command("export")
    def export(
        dataset: Path = typer.Argument(..., help="Dataset root (the folder holding dataset.json)."),
        fmt: str = typer.Option("coco", "--format", "-f", help="Output format: coco or bop."),
        split: str = typer.Option(None, "--split", "-s", help="Only this split (default: all; COCO tags each image with its split)."),
        out: Path = typer.Option(None, "--out", "-o", help="Output: the COCO JSON file (default: DATASET/coco_<split|all>.json) or the BOP dataset folder (default: DATASET_bop beside DATASET)."),
        mode: str = typer.Option("class", "--mode", "-m", help="COCO annotations: class (one per class per image: graspable, contain, arm) or instance (one per object instance, detectron2/mmdetection style: the container as box/nonstem/stem with its part masks, and the arm)."),
        objects: Path = typer.Option(None, "--objects", help="BOP: folder of the labelled USD files the dataset was rendered from (default: the one its card records, else the bundled library)."),
        workers: int = typer.Option(1, "--workers", "-j", help="BOP: worker processes for the per-frame files."),
        progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar."),
    ) -> None:
        """Write COCO JSON (RLE masks with area and bbox; file_name is the rgb path relative to DATASET; detectron2 needs INPUT.MASK_FORMAT=bitmask) or a BOP dataset (scene_gt, scene_camera, scene_gt_info, masks, depth, models in mm with models_info)."""
        from chocaff.core.errors import ChocaffError

        if fmt not in FORMATS:
            raise ChocaffError(f"unknown export format {fmt!r} (expected {', '.join(FORMATS)})")
        from chocaff.core.limits import check_workers
        from chocaff.core.paths import check_output_dir, check_output_file

        check_workers(workers)

        if fmt == "bop":
            from chocaff.dataset.bop import export_bop

            out = check_output_dir(out or Path(dataset).resolve().parent / f"{Path(dataset).resolve().name}_bop", "--out")
            res = export_bop(dataset, out, splits=[split] if split else None, objects=objects, workers=workers,
                             progress=progress)
            typer.echo(f"wrote {out}: {res['images']} images in {res['scenes']} scenes, {res['models']} models "
                       f"({', '.join(f'{k} -> {v}' for k, v in res['splits'].items())})")
            return
        from chocaff.dataset.coco import write_coco

        out = check_output_file(out or Path(dataset) / f"coco_{split or 'all'}{'_instance' if mode == 'instance' else ''}.json",
                                "--out")
        coco = write_coco(dataset, out, split=split, mode=mode, progress=progress)
        typer.echo(f"wrote {out}: {len(coco['images'])} images, {len(coco['annotations'])} {mode} annotations")
