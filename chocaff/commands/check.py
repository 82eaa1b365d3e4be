"""`chocaff check`: verify every file, value range, sha256 and split of a dataset."""

from __future__ import annotations

from pathlib import Path

import typer


def register(app: typer.Typer) -> None:
    @app.command("check")
    def check(
        dataset: Path = typer.Argument(..., help="Dataset root (the folder holding dataset.json)."),
        workers: int = typer.Option(1, "--workers", "-j", min=1, help="Worker processes for decoding and hashing."),
        json_out: Path = typer.Option(None, "--json", help="Also write the full report (all errors and flags) as JSON."),
        max_lines: int = typer.Option(50, "--max-lines", min=0, help="Errors and flags printed at most."),
        progress: bool = typer.Option(True, "--progress/--no-progress", help="Show a progress bar."),
    ) -> None:
        """Check files exist, decode, sizes, value ranges, sha256s, protocol splits; list suspicious frames.

        Exits 1 when any error is found.
        """
        from chocaff.core import atomic
        from chocaff.core.limits import check_workers
        from chocaff.dataset.check import check_dataset, print_report

        check_workers(workers)

        if json_out is not None:
            from chocaff.core.paths import check_output_file

            check_output_file(json_out, "--json")
        report = check_dataset(dataset, workers=workers, progress=progress)
        print_report(report, max_lines=max_lines)
        if json_out is not None:
            atomic.write_json(json_out, report.to_json())
        if not report.ok:
            raise typer.Exit(1)
