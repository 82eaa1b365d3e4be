"""`chocaff train`: train ACANet (or the RN18-U baseline) on a chocaff dataset, on a ResNet-18 or EfficientNet-Lite0 encoder."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer


def register(app: typer.Typer) -> None:
    @app.command("train")
    def train(
        dataset: Path = typer.Argument(..., help="Dataset root (holds dataset.json and the split manifests)."),
        out: Path = typer.Option(..., "--out", help="Run folder: checkpoints, config.json, log.jsonl."),
        size: int = typer.Option(480, "--size", help="Network input side in pixels (multiple of 32; 480 in the thesis)."),
        crop: int = typer.Option(480, "--crop", help="Thesis crop window side in frame pixels, resized to --size."),
        epochs: int = typer.Option(100, "--epochs", help="Maximum number of epochs."),
        batch_size: int = typer.Option(2, "--batch-size"),
        lr: float = typer.Option(0.001, "--lr", help="Initial SGD learning rate (halved on validation-mIoU plateaus)."),
        workers: int = typer.Option(2, "--workers", help="DataLoader worker processes (0: load in the main process)."),
        threads: int = typer.Option(0, "--threads", help="Torch CPU threads (0: $OMP_NUM_THREADS if set, else min(cores, 8))."),
        model: str = typer.Option("acanet", "--model", help="acanet | rn18u (the single-branch baseline)"),
        encoder: str = typer.Option("resnet18", "--encoder",
                                    help="resnet18 (the thesis) | efficientnet-lite0 (ImageNet weights from its wheel; "
                                         "the CPU recipe)."),
        pretrained: Optional[bool] = typer.Option(
            None, "--pretrained/--no-pretrained", show_default=False,
            help="Start the encoder from ImageNet weights (default: on for efficientnet-lite0, from the installed "
                 "wheel, sha256-checked; off for resnet18, whose weights come only from the local torch cache). "
                 "Nothing is downloaded."),
        freeze_encoder: int = typer.Option(0, "--freeze-encoder",
                                           help="Keep the first N of the encoder's 5 stages at their ImageNet weights "
                                                "(0: train all)."),
        resume: bool = typer.Option(False, "--resume", help="Continue the run in --out from last.pt."),
        seed: int = typer.Option(0, "--seed"),
        device: str = typer.Option("auto", "--device", help="auto | cpu | cuda"),
        max_steps: int = typer.Option(0, "--max-steps", help="Stop after this many optimiser steps (0: no limit)."),
        w_object: float = typer.Option(1.0, "--w-object", help="Weight of the object BCE term."),
        w_arm: float = typer.Option(1.0, "--w-arm", help="Weight of the arm BCE term."),
        lr_patience: int = typer.Option(3, "--lr-patience", help="Epochs without better val mIoU before halving lr."),
        early_stop: int = typer.Option(10, "--early-stop", help="Epochs without better val mIoU before stopping."),
        progress: bool = typer.Option(True, "--progress/--no-progress"),
    ) -> None:
        """Train on the training split, select on validation mIoU; writes best.pt, last.pt and log.jsonl."""
        from chocaff.commands._torch import require_torch

        from chocaff.core.paths import check_output_dir

        check_output_dir(out, "--out")
        require_torch()
        import warnings

        from chocaff.acanet.trainer import TrainConfig, train as run_training

        if pretrained is None:
            pretrained = encoder == "efficientnet-lite0"
        cfg = TrainConfig(data=str(dataset), out=str(out), model=model, encoder=encoder, size=size, crop=crop,
                          epochs=epochs, batch_size=batch_size, lr=lr, workers=workers, threads=threads,
                          pretrained=pretrained, freeze_encoder=freeze_encoder,
                          seed=seed, device=device, max_steps=max_steps, w_object=w_object, w_arm=w_arm,
                          lr_patience=lr_patience, early_stop=early_stop, progress=progress)
        with warnings.catch_warnings():
            warnings.simplefilter("always")
            warnings.showwarning = lambda msg, *a, **k: typer.echo(f"warning: {msg}", err=True)
            result = run_training(cfg, resume=resume, echo=typer.echo)
        typer.echo(f"done: {result.epochs} epochs, {result.steps} steps, stopped by {result.stopped}; "
                   f"best val mIoU {result.best_miou:.2f} (epoch {result.best_epoch}) -> {result.out / 'best.pt'}")
