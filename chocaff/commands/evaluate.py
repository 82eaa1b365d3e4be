"""`chocaff evaluate`: thesis metrics (P/R/J, F^w_beta) of a trained run on dataset splits."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer


def register(app: typer.Typer) -> None:
    @app.command("evaluate")
    def evaluate(
        run: Path = typer.Argument(..., help="Run folder written by `chocaff train`."),
        data: Path = typer.Option(..., "--data", help="Dataset root."),
        split: List[str] = typer.Option(..., "--split", help="Split to evaluate (repeat for several)."),
        out: Optional[Path] = typer.Option(None, "-o", "--out", help="Output folder (default RUN/eval)."),
        checkpoint: str = typer.Option("best", "--checkpoint", help="best | last | path to a .pt file."),
        device: str = typer.Option("auto", "--device", help="auto | cpu | cuda"),
        batch_size: int = typer.Option(4, "--batch-size"),
        sheet: int = typer.Option(12, "--sheet", help="Frames on each contact sheet (0: none)."),
        progress: bool = typer.Option(True, "--progress/--no-progress"),
    ) -> None:
        """Write metrics.json, metrics.md (thesis Table 4.4 layout) and contact_sheet_<split>.png."""
        from chocaff.commands._torch import require_torch

        require_torch()
        from chocaff.acanet.evaluate import evaluate_run

        from chocaff.core.limits import check_batch
        from chocaff.core.paths import check_output_dir

        check_batch(batch_size)
        target = check_output_dir(out if out is not None else run / "eval", "--out")
        evaluate_run(run, data, list(split), target, which=checkpoint, device=device, batch_size=batch_size,
                     sheet_n=sheet, progress=progress, echo=typer.echo)
        typer.echo(f"wrote {target / 'metrics.json'} and {target / 'metrics.md'}")
