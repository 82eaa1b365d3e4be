"""`chocaff evaluate`: the thesis metrics of a trained run on dataset splits, a Table 4.4 and a contact sheet.

Frames are cropped as in training (the thesis window) and compared at the
window's resolution: the network sees the window resized to --size, and its
logits are resized back (bilinear) before the argmax, so the metrics count the
annotation's own pixels whatever input size the model was trained at.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch.nn.functional as F

from chocaff.core import atomic
from chocaff.acanet.augment import resize
from chocaff.acanet.data import AffordanceDataset
from chocaff.acanet.metrics import SplitMetrics
from chocaff.acanet.predict import read_model, overlay, predict_logits
from chocaff.core.classes import CLASS_NAMES, colour_lut
from chocaff.core.errors import ChocaffError
from chocaff.core.images import write_png

#: ACANet in the thesis (Table 4.4): class -> (P, R, J), for the two CHOC test sets.
THESIS_TABLE_4_4: dict[str, dict[str, tuple[float, float, float]]] = {
    "test_background": {"graspable": (97.09, 96.60, 93.88), "contain": (89.46, 94.67, 85.17), "arm": (96.48, 96.52, 93.24)},
    "test_instances": {"graspable": (96.36, 96.51, 93.11), "contain": (88.72, 76.68, 69.86), "arm": (96.94, 96.77, 93.90)},
}
TABLE_CLASSES = ("graspable", "contain", "arm")


def _sheet_indices(n_frames: int, n: int) -> list[int]:
    """n frames spread evenly over the split (deterministic)."""
    if n_frames == 0 or n <= 0:
        return []
    return sorted(set(np.linspace(0, n_frames - 1, min(n, n_frames)).round().astype(int).tolist()))


def evaluate_split(lm: Any, data: "str | Path", split: str, *, batch_size: int = 4, sheet_n: int = 12,
                   progress: bool = False) -> tuple[dict[str, Any], list[np.ndarray]]:
    """Metrics dict (see SplitMetrics.result) and contact-sheet tiles for one split."""
    cfg = lm.config
    ds = AffordanceDataset(data, split, size=cfg.size, crop=cfg.crop, train=False)
    if len(ds) == 0:
        raise ChocaffError(f"split {split!r} has no frames", Path(data) / split)
    metrics = SplitMetrics()
    want = set(_sheet_indices(len(ds), sheet_n))
    tiles: list[np.ndarray] = []
    bar = None
    if progress:
        from rich.console import Console
        from rich.progress import Progress

        console = Console(stderr=True)
        if console.is_terminal:
            bar = Progress(console=console, transient=True)
            bar.start()
            task = bar.add_task(f"evaluating {split}", total=len(ds))
    try:
        for start in range(0, len(ds), batch_size):
            idx = range(start, min(start + batch_size, len(ds)))
            views = [ds.view(i) for i in idx]
            small = np.stack([resize(v.rgb, (cfg.size, cfg.size), nearest=False) for v in views])
            logits = predict_logits(lm, small)
            crop_hw = views[0].label.shape
            if logits.shape[-2:] != crop_hw:
                logits = F.interpolate(logits, size=crop_hw, mode="bilinear", align_corners=False)
            preds = logits.argmax(1).numpy().astype(np.uint8)
            for i, v, p in zip(idx, views, preds):
                metrics.update(p, v.label)
                if i in want:
                    tiles.append(_tile(v.rgb, v.label, p))
            if bar is not None:
                bar.update(task, advance=len(views))
    finally:
        if bar is not None:
            bar.stop()
    return metrics.result(), tiles


def _tile(rgb: np.ndarray, gt: np.ndarray, pred: np.ndarray, side: int = 160) -> np.ndarray:
    """photo | ground truth | prediction, each `side` pixels square, 2 px white gaps."""
    parts = [resize(rgb, (side, side), nearest=False),
             resize(colour_lut()[gt], (side, side), nearest=True),
             resize(overlay(rgb, pred, alpha=0.6), (side, side), nearest=False)]
    gap = np.full((side, 2, 3), 255, np.uint8)
    return np.concatenate([parts[0], gap, parts[1], gap, parts[2]], axis=1)


def contact_sheet(tiles: "list[np.ndarray]", columns: int = 2) -> np.ndarray:
    """Tiles in a grid, white 6 px gutters; one tile = photo, ground truth, prediction."""
    th, tw = tiles[0].shape[:2]
    rows = math.ceil(len(tiles) / columns)
    g = 6
    sheet = np.full((rows * th + (rows + 1) * g, columns * tw + (columns + 1) * g, 3), 255, np.uint8)
    for k, t in enumerate(tiles):
        r, c = divmod(k, columns)
        y, x = g + r * (th + g), g + c * (tw + g)
        sheet[y : y + th, x : x + tw] = t
    return sheet


def _fmt(v: "float | None") -> str:
    return "-" if v is None else f"{v:.2f}"


def markdown_table(results: dict[str, dict[str, Any]], *, model: str = "", reference: bool = True) -> str:
    """The thesis Table 4.4 layout (rows: test sets; graspable/contain/arm P/R/J), then all classes with F^w."""
    lines = [f"### Affordance segmentation{f' ({model})' if model else ''}: P / R / J (%)", "",
             "| test set | " + " | ".join(f"{c} P/R/J" for c in TABLE_CLASSES) + " |",
             "|---|" + "---|" * len(TABLE_CLASSES)]
    for split, res in results.items():
        cells = [" / ".join(_fmt(res["classes"][c][k]) for k in ("precision", "recall", "iou")) for c in TABLE_CLASSES]
        lines.append(f"| {split} | " + " | ".join(cells) + " |")
        if reference and split in THESIS_TABLE_4_4:
            ref = THESIS_TABLE_4_4[split]
            lines.append(f"| {split} (thesis ACANet, CHOC) | "
                         + " | ".join(" / ".join(f"{v:.2f}" for v in ref[c]) for c in TABLE_CLASSES) + " |")
    cols = list(CLASS_NAMES) + ["mean"]
    lines += ["", "### All classes: P / R / J / F^w_beta (%)", "",
              "| test set | frames | " + " | ".join(cols) + " |", "|---|---|" + "---|" * len(cols)]
    for split, res in results.items():
        cells = []
        for c in cols:
            row = res["mean"] if c == "mean" else res["classes"][c]
            cells.append(" / ".join(_fmt(row[k]) for k in ("precision", "recall", "iou", "fw")))
        lines.append(f"| {split} | {res['frames']} | " + " | ".join(cells) + " |")
    lines += ["", "Pixel counts summed over each split before the ratios (thesis eq. 2.4-2.6); "
              "'-' = undefined (class absent and never predicted). F^w_beta: Margolin et al. 2014, beta^2 = 1."]
    return "\n".join(lines) + "\n"


def evaluate_run(run: "str | Path", data: "str | Path", splits: "list[str]", out: "str | Path | None" = None, *,
                 which: str = "best", device: str = "auto", batch_size: int = 4, sheet_n: int = 12,
                 progress: bool = True, echo: Callable[[str], None] = print) -> dict[str, Any]:
    """Evaluate `splits`; write out/metrics.json, out/metrics.md, out/contact_sheet_<split>.png."""
    if not splits:
        raise ChocaffError("name at least one --split")
    lm = read_model(run, which, device)
    out = Path(out) if out is not None else Path(run) / "eval"
    results: dict[str, dict[str, Any]] = {}
    for split in splits:
        res, tiles = evaluate_split(lm, data, split, batch_size=batch_size, sheet_n=sheet_n, progress=progress)
        results[split] = res
        if tiles:
            write_png(out / f"contact_sheet_{split}.png", contact_sheet(tiles))
        c = res["classes"]
        echo(f"{split}: {res['frames']} frames, IoU " + ", ".join(f"{k} {_fmt(c[k]['iou'])}" for k in CLASS_NAMES)
             + f", mean {_fmt(res['mean']['iou'])}")
    doc = {"run": str(run), "data": str(data), "checkpoint": str(lm.checkpoint), "epoch": lm.epoch,
           "model": lm.config.model, "encoder": lm.config.encoder,
           "encoder_sha256": lm.config.encoder_sha256, "size": lm.config.size, "crop": lm.config.crop, "splits": results}
    atomic.write_json(out / "metrics.json", doc)
    atomic.write_text(out / "metrics.md", markdown_table(results, model=f"{lm.config.model} on {lm.config.encoder}"))
    return doc
