"""Does what a model learns from chocaff's data transfer to a real CHOC frame? Train each model with the
README's CPU recipe on one dataset, then score it on a frame that no one here rendered.

The frame: the real CHOC mixed-reality frame in tests/data (000251: a hand-held glass before a real
background, CHOC dataset toolkit, MIT), scored in the 240x240 window centred on its object (the recipe's
`--crop 240` rule, chocaff.dataset.crop) against CHOC's own mask (50/100/150 the object, 200 the hand).
Object = predicted graspable or contain; arm = predicted arm. The oracle is CHOC's mask, not anything
chocaff rendered.

    bash .ci/setup train && .venv/bin/python benchmarks/transfer_choc.py --data chocaff-data --render
    .venv/bin/python benchmarks/transfer_choc.py --data DATA --models resnet18:scratch efficientnet-lite0:freeze=0
    .venv/bin/python benchmarks/transfer_choc.py --score runs/a runs/b        # score existing run folders only

Each model trains with the same recipe (RECIPE: same data, crops, augmentation, steps, so the same images
seen) one after the other with every core, in --work/<model>; a run folder that already holds a finished
run is scored, not retrained (delete it to retrain). Writes --json (per model: object and arm IoU, precision,
recall, training images/s, wall and CPU time, the load average seen while it trained, the exact command) and
--picture (crop | CHOC's mask | each model's prediction). Model specs: ENCODER[:scratch][:freeze=N];
`efficientnet-lite0` alone is the README recipe (ImageNet weights, RECIPE_FREEZE stages frozen),
`resnet18:scratch` the thesis network from random weights (0.2's recipe).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Callable

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FRAME = ROOT / "tests" / "data" / "choc-sample" / "mixed-reality"
INDEX = ("b_000001_001000", "000251")
WINDOW = 240
#: The README's CPU recipe (section 5), shared by every model here.
RECIPE = ["--size", "160", "--crop", "240", "--lr", "0.01", "--max-steps", "1000", "--workers", "1", "--seed", "0"]
RECIPE_FREEZE = 3  # efficientnet-lite0: first encoder stages kept at their ImageNet weights
DEFAULT_MODELS = ["resnet18:scratch", "efficientnet-lite0"]


def _pct(v: float) -> float:
    """A thesis-metric percentage; an undefined one (NaN: nothing predicted or nothing there) prints as 0."""
    return 0.0 if np.isnan(v) else round(float(v), 2)


def train_args(spec: str) -> list[str]:
    """`chocaff train` options for a model spec ENCODER[:scratch][:freeze=N] (on top of RECIPE)."""
    encoder, *flags = spec.split(":")
    pretrained = encoder == "efficientnet-lite0"
    freeze = RECIPE_FREEZE if pretrained else 0
    for f in flags:
        if f == "scratch":
            pretrained, freeze = False, 0
        elif f.startswith("freeze="):
            freeze = int(f.split("=", 1)[1])
        else:
            raise SystemExit(f"unknown flag {f!r} in model spec {spec!r} (ENCODER[:scratch][:freeze=N])")
    args = ["--encoder", encoder, "--pretrained" if pretrained else "--no-pretrained"]
    return args + (["--freeze-encoder", str(freeze)] if freeze else [])


class LoadSampler:
    """The 1-minute load average every 15 s while a training runs (others share the machine)."""

    def __init__(self) -> None:
        self.samples: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            self.samples.append(os.getloadavg()[0])
            self._stop.wait(15)

    def __enter__(self) -> "LoadSampler":
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def summary(self) -> dict:
        s = self.samples or [float("nan")]
        return {"mean": round(float(np.mean(s)), 2), "min": round(min(s), 2), "max": round(max(s), 2)}


def chocaff_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "chocaff", *args]


def train(data: Path, run: Path, spec: str, threads: int) -> "Callable[[], dict]":
    """Start training one model with the recipe (unless `run` already finished); returns a wait() giving its
    command, wall time, load seen and speed (as log.jsonl records it)."""
    cmd = chocaff_cmd("train", str(data), "--out", str(run), *RECIPE, *train_args(spec), "--no-progress")
    if threads:
        cmd += ["--threads", str(threads)]
    info: dict = {"command": " ".join(["chocaff", *cmd[3:]])}
    if (run / "last.pt").is_file():
        print(f"{run}: finished run found, scoring it (delete the folder to retrain)", flush=True)
        return lambda: _speed(run, info)
    print("$ " + info["command"], flush=True)
    run.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    load = LoadSampler().__enter__()
    with (run.parent / f"{run.name}.log").open("w") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT)

    end: dict = {}

    def reap() -> None:  # at the training's own end, whenever wait() is called
        _, status, usage = os.wait4(proc.pid, 0)  # its CPU time, loader workers included
        load.__exit__()
        proc.returncode = end["rc"] = os.waitstatus_to_exitcode(status)
        end.update(wall_seconds=round(time.perf_counter() - t0, 1), load_average=load.summary(),
                   cpu_seconds=round(usage.ru_utime + usage.ru_stime, 1))

    reaper = threading.Thread(target=reap, daemon=True)
    reaper.start()

    def wait() -> dict:
        reaper.join()
        if end.pop("rc"):
            raise SystemExit(f"training {spec} failed (exit {proc.returncode}); see {run.parent / f'{run.name}.log'}")
        info.update(end)
        return _speed(run, info)

    return wait


def _speed(run: Path, info: dict) -> dict:
    log = [json.loads(s) for s in (run / "log.jsonl").read_text().splitlines() if s.strip()]
    cfg = json.loads((run / "config.json").read_text())
    images = log[-1]["steps"] * cfg["batch_size"]
    train_s = sum(r["train_seconds"] for r in log)
    best = max(log, key=lambda r: -1 if r["val_miou"] is None else r["val_miou"])
    info.update(steps=log[-1]["steps"], images_seen=images, train_seconds=round(train_s, 1),
                images_per_second=round(images / train_s, 2), best_val_miou=best["val_miou"],
                best_step=best["steps"], threads=cfg["threads"] or "auto", parameters=cfg["parameters"])
    return info


def real_frame() -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple]:
    """The 240x240 window of CHOC frame 000251 around its object: crop, object truth, arm truth, window."""
    from chocaff.core.classes import MASK_HAND
    from chocaff.core.images import read_image
    from chocaff.dataset.crop import apply_crop, crop_window
    from chocaff.dataset.manifest import visible_bbox

    rgb = read_image(FRAME / "rgb" / INDEX[0] / f"{INDEX[1]}.png", mode="rgb")
    mask = read_image(FRAME / "mask" / INDEX[0] / f"{INDEX[1]}.png", mode="grey")
    obj = (mask > 0) & (mask < MASK_HAND)
    win = crop_window(visible_bbox(obj.astype(np.uint8)), (rgb.shape[1], rgb.shape[0]), WINDOW)
    crop = apply_crop(rgb, win, WINDOW, nearest=False)
    m = apply_crop(mask, win, WINDOW, nearest=True)
    return crop, (m > 0) & (m < MASK_HAND), m == MASK_HAND, win.xywh


def score(run: Path, crop: np.ndarray, truth_obj: np.ndarray, truth_arm: np.ndarray) -> tuple[dict, np.ndarray]:
    """Object and arm IoU / precision / recall (thesis metrics) of the run's best.pt on the crop."""
    from chocaff.acanet.metrics import ConfusionMatrix
    from chocaff.acanet.predict import predict_image, read_model

    lm = read_model(run, "best", "cpu")
    labels = predict_image(lm, crop)
    cm = ConfusionMatrix(3)  # 0 background, 1 object (graspable or contain), 2 arm
    cm.update(np.where(labels == 3, 2, (labels == 1) | (labels == 2)).astype(np.int64),
              np.where(truth_arm, 2, truth_obj).astype(np.int64))
    _, o, a = ({k: _pct(r[k]) for k in ("iou", "precision", "recall")} for r in cm.per_class())
    res = {"object": o, "arm": a, "encoder": lm.config.encoder, "pretrained": bool(lm.config.encoder_sha256),
           "encoder_sha256": lm.config.encoder_sha256, "freeze_encoder": lm.config.freeze_encoder,
           "checkpoint_epoch": lm.epoch}
    return res, labels


def main() -> None:
    from chocaff.acanet.predict import overlay
    from chocaff.core import atomic
    from chocaff.core.images import write_png

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, help="dataset folder to train on (see --render)")
    ap.add_argument("--render", action="store_true", help="render the default dataset into --data first "
                    "(`chocaff render --out DATA`) unless it already holds one")
    ap.add_argument("--models", nargs="+", default=DEFAULT_MODELS, help="model specs ENCODER[:scratch][:freeze=N] "
                    f"(default: {' '.join(DEFAULT_MODELS)})")
    ap.add_argument("--threads", type=int, default=0, help="torch threads per training (0: chocaff's default); "
                    "on a machine others share, 1 thread each is far faster than oversubscribed pools")
    ap.add_argument("--jobs", type=int, default=1, help="trainings at once (e.g. 2 with --threads 1 on 2 cores: "
                    "both models see the same load)")
    ap.add_argument("--work", type=Path, default=Path("runs/transfer"), help="run folders go here, one per model")
    ap.add_argument("--score", nargs="+", type=Path, default=None, metavar="RUN",
                    help="only score these finished run folders (no training)")
    ap.add_argument("--json", type=Path, default=None, help="results JSON (default: WORK/transfer_choc.json)")
    ap.add_argument("--picture", type=Path, default=None,
                    help="crop | CHOC's mask | predictions PNG (default: WORK/transfer_choc.png)")
    args = ap.parse_args()
    if args.score is None and args.data is None:
        ap.error("give --data (with --render to make it) or --score RUN ...")

    runs: list[tuple[str, Path, dict]] = []
    if args.score is not None:
        runs = [(str(r), r, {}) for r in args.score]
    else:
        if args.render and not (args.data / "dataset.json").is_file():
            print(f"$ chocaff render --out {args.data}", flush=True)
            subprocess.run(chocaff_cmd("render", "--out", str(args.data)), check=True)
        waits: list = []  # one wait() per model, in order; at most --jobs trainings run at once
        for spec in args.models:
            if len(waits) >= args.jobs:
                oldest = waits[-args.jobs]
                oldest[2] = oldest[2]()
            run = args.work / spec.replace(":", "_").replace("=", "")
            waits.append([spec, run, train(args.data, run, spec, args.threads)])
        runs = [(spec, run, w if isinstance(w, dict) else w()) for spec, run, w in waits]

    crop, truth_obj, truth_arm, win = real_frame()
    truth = np.where(truth_arm, 3, np.where(truth_obj, 1, 0)).astype(np.uint8)
    print(f"CHOC frame {INDEX[1]}: window {win}, object {int(truth_obj.sum())} px, arm {int(truth_arm.sum())} px")
    print(f"{'model':<34} {'object IoU':>10} {'P':>6} {'R':>6} {'arm IoU':>8} {'P':>6} {'R':>6} {'img/s':>6}")
    tiles, results = [crop, overlay(crop, truth)], []
    for name, run, info in runs:
        res, labels = score(run, crop, truth_obj, truth_arm)
        res = {"model": name, "run": str(run), **res, **info}
        results.append(res)
        o, a = res["object"], res["arm"]
        print(f"{name[-34:]:<34} {o['iou']:9.1f}% {o['precision']:5.1f}% {o['recall']:5.1f}% {a['iou']:7.1f}% "
              f"{a['precision']:5.1f}% {a['recall']:5.1f}% {info.get('images_per_second', float('nan')):6.2f}")
        tiles.append(overlay(crop, labels))
    doc = {"frame": f"{INDEX[0]}/{INDEX[1]}", "window_xywh": list(win), "recipe": RECIPE,
           "data": None if args.data is None else str(args.data), "cores": os.cpu_count(), "models": results}
    base = args.work if args.score is None else Path(".")
    out_json = args.json or base / "transfer_choc.json"
    picture = args.picture or base / "transfer_choc.png"
    atomic.write_json(out_json, doc)
    gap = np.full((WINDOW, 4, 3), 255, np.uint8)
    write_png(picture, np.concatenate([t for tile in tiles for t in (tile, gap)][:-1], axis=1))
    print(f"wrote {out_json} and {picture} (crop | CHOC's mask | " + " | ".join(n for n, _, _ in runs) + ")")


if __name__ == "__main__":
    main()
