"""Does what a model learns from chocaff's data transfer to a real CHOC frame?

Predicts the real CHOC mixed-reality frame in tests/data (000251: a hand-held
container before a real background, CHOC dataset toolkit, MIT) with trained
ACANet runs and scores object and arm against CHOC's own mask (50/100/150 the
object, 200 the hand) in a 240x240 window centred on the object (the
`--crop 240` rule of the README's CPU recipe, chocaff.dataset.crop). Object =
predicted graspable or contain; arm = predicted arm. The oracle is CHOC's mask,
not anything chocaff rendered.

    bash .ci/setup train && .venv/bin/python benchmarks/transfer_choc.py runs/before runs/after --out transfer/

Prints IoU, precision and recall per run and writes, with --out, the crop, the
ground truth and each run's prediction side by side (transfer.png).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FRAME = ROOT / "tests" / "data" / "choc-sample" / "mixed-reality"
INDEX = ("b_000001_001000", "000251")
WINDOW = 240


def _pct(v: float) -> float:
    """A thesis-metric percentage; an undefined one (NaN: nothing predicted or nothing there) prints as 0."""
    return 0.0 if np.isnan(v) else v


def main() -> None:
    from chocaff.acanet.metrics import ConfusionMatrix
    from chocaff.acanet.predict import overlay, predict_image, read_model
    from chocaff.core.classes import MASK_HAND
    from chocaff.core.images import read_image, write_png
    from chocaff.dataset.crop import apply_crop, crop_window
    from chocaff.dataset.manifest import visible_bbox

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path, help="run folders of `chocaff train`")
    ap.add_argument("--out", type=Path, default=None, help="write transfer.png (crop | truth | predictions) here")
    args = ap.parse_args()

    rgb = read_image(FRAME / "rgb" / INDEX[0] / f"{INDEX[1]}.png", mode="rgb")
    mask = read_image(FRAME / "mask" / INDEX[0] / f"{INDEX[1]}.png", mode="grey")
    obj = (mask > 0) & (mask < MASK_HAND)
    win = crop_window(visible_bbox(obj.astype(np.uint8)), (rgb.shape[1], rgb.shape[0]), WINDOW)
    crop = apply_crop(rgb, win, WINDOW, nearest=False)
    m = apply_crop(mask, win, WINDOW, nearest=True)
    truth_obj, truth_arm = (m > 0) & (m < MASK_HAND), m == MASK_HAND
    truth = np.where(truth_arm, 3, np.where(truth_obj, 1, 0)).astype(np.uint8)
    print(f"CHOC frame {INDEX[1]}: window {win.xywh}, object {int(truth_obj.sum())} px, arm {int(truth_arm.sum())} px")
    print(f"{'run':<28} {'object IoU':>10} {'P':>6} {'R':>6} {'arm IoU':>8} {'P':>6} {'R':>6}")
    tiles = [crop, overlay(crop, truth)]
    for run in args.runs:
        labels = predict_image(read_model(run, "best", "cpu"), crop)
        cm = ConfusionMatrix(3)  # the thesis metrics on 0 background, 1 object (graspable or contain), 2 arm
        cm.update(np.where(labels == 3, 2, (labels == 1) | (labels == 2)).astype(np.int64),
                  np.where(truth_arm, 2, truth_obj).astype(np.int64))
        _, o, a = ({k: _pct(r[k]) for k in ("iou", "precision", "recall")} for r in cm.per_class())
        print(f"{str(run)[-28:]:<28} {o['iou']:9.1f}% {o['precision']:5.1f}% {o['recall']:5.1f}% {a['iou']:7.1f}% "
              f"{a['precision']:5.1f}% {a['recall']:5.1f}%")
        tiles.append(overlay(crop, labels))
    if args.out is not None:
        write_png(Path(args.out) / "transfer.png", np.concatenate(tiles, axis=1))
        print(f"wrote {Path(args.out) / 'transfer.png'} (crop | CHOC's mask | " + " | ".join(r.name for r in args.runs) + ")")


if __name__ == "__main__":
    main()
