"""Training loop with the thesis settings: SGD, lr halving on a validation-mIoU plateau, early stopping.

A run folder holds `config.json`, `log.jsonl` (one row per epoch), `last.pt`
(every epoch, for --resume) and `best.pt` (best validation mean IoU). Both
checkpoints carry the full config, so `evaluate` and `predict` need only the
run folder. Repeatability: the model is initialised from the seed, batches are
shuffled by a generator seeded per (seed, epoch) and augmentation is drawn per
(seed, epoch, frame), so a CPU run gives the same losses whatever --workers is,
and a resumed run continues as the uninterrupted one would.
"""

from __future__ import annotations

from chocaff._compat import renamed

import dataclasses
import json
import math
import os
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from torch.utils.data import DataLoader

from chocaff.core import atomic
from chocaff.acanet.data import THESIS_CROP, AffordanceDataset
from chocaff.acanet.loss import LossWeights, acanet_loss
from chocaff.acanet.metrics import ConfusionMatrix
from chocaff.acanet.models import ENCODER_NAMES, MODEL_NAMES, STRIDE, build_model, count_parameters
from chocaff.core.classes import CLASS_NAMES
from chocaff.core.errors import ChocaffError
from chocaff.core.paths import check_output_dir, make_output_dir

CHECKPOINT_VERSION = 1
ENCODER_STAGES = 5  # l0..l4
#: Options that may change when a run is resumed; everything else comes from the checkpoint.
RUNTIME_FIELDS = ("epochs", "max_steps", "workers", "device", "threads", "progress")


@dataclass(frozen=True)
class TrainConfig:
    data: str
    out: str
    model: str = "acanet"
    encoder: str = "resnet18"  # one of ENCODER_NAMES
    size: int = 480
    crop: int = THESIS_CROP
    epochs: int = 100
    batch_size: int = 2
    lr: float = 1e-3
    momentum: float = 0.9
    weight_decay: float = 1e-4
    lr_factor: float = 0.5
    lr_patience: int = 3  # epochs without a better validation mIoU before the lr is multiplied by lr_factor
    early_stop: int = 10  # epochs without a better validation mIoU before training stops
    w_dice: float = 1.0
    w_object: float = 1.0
    w_arm: float = 1.0
    pretrained: bool = False
    freeze_encoder: int = 0  # first encoder stages (of 5) kept at their ImageNet weights
    encoder_sha256: str = ""  # sha256 of the ImageNet weights file the encoder started from ("" = random); set by train()
    seed: int = 0
    device: str = "auto"
    workers: int = 2
    threads: int = 0  # torch intra-op threads; 0 = $OMP_NUM_THREADS, else min(cores, 8)
    max_steps: int = 0  # 0 = no limit; else stop after this many optimiser steps in total
    progress: bool = True

    def check_names(self, source: "str | Path | None" = None) -> None:
        """The model and encoder are ones chocaff builds (before anything is built from a config)."""
        for name, known in (("model", MODEL_NAMES), ("encoder", ENCODER_NAMES)):
            if getattr(self, name) not in known:
                raise ChocaffError(f"unknown {name} {getattr(self, name)!r} (expected {', '.join(known)})", source)

    def validate(self) -> None:
        self.check_names()
        if not 0 <= self.freeze_encoder <= ENCODER_STAGES:
            raise ChocaffError(f"--freeze-encoder must be 0 to {ENCODER_STAGES} (encoder stages), got {self.freeze_encoder}")
        if self.freeze_encoder and not self.pretrained:
            raise ChocaffError("--freeze-encoder keeps ImageNet weights: it needs --pretrained")
        from chocaff.core.limits import check_batch, check_side, check_workers

        check_side(self.size, "--size", lo=STRIDE)
        check_batch(self.batch_size)
        if self.workers:
            check_workers(self.workers)
        if self.size % STRIDE:
            raise ChocaffError(f"--size must be a positive multiple of {STRIDE}, got {self.size}")
        check_side(self.crop, "--crop")
        for name in ("epochs", "batch_size"):
            if getattr(self, name) < 1:
                raise ChocaffError(f"--{name.replace('_', '-')} must be at least 1")
        for name in ("max_steps", "workers", "threads"):
            if getattr(self, name) < 0:
                raise ChocaffError(f"--{name.replace('_', '-')} must be 0 or more, got {getattr(self, name)}")
        if self.lr <= 0:
            raise ChocaffError("--lr must be positive")
        check_device_name(self.device)

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, d: dict[str, Any], source: "str | Path | None" = None) -> "TrainConfig":
        """A saved config (a checkpoint's, which travels with run folders): every field type-checked."""
        from chocaff.core.jsonio import dataclass_fields

        return cls(**dataclass_fields(cls, d, source, "checkpoint config field"))


@dataclass(frozen=True)
class TrainResult:
    out: Path
    epochs: int  # epochs completed in total
    steps: int
    best_miou: float
    best_epoch: int
    stopped: str  # "epochs" | "early_stop" | "max_steps"
    log: list


def check_device_name(name: str) -> None:
    """auto, cpu, cuda or cuda:N, else one line (torch's own message for a bad name is a long traceback)."""
    if name not in ("auto", "cpu", "cuda") and not re.fullmatch(r"cuda:\d+", name):
        raise ChocaffError(f"--device must be auto, cpu, cuda or cuda:N, got {name!r}")


def resolve_device(name: str) -> torch.device:
    check_device_name(name)
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ChocaffError("--device cuda asked for, but torch sees no CUDA device")
    return torch.device(name)


def thread_count(threads: int, environ=os.environ) -> int:
    """Torch intra-op threads: `threads` if > 0, else $OMP_NUM_THREADS when it is a positive integer (so two
    runs sharing a machine, each told OMP_NUM_THREADS=1, do not each take every core), else min(cores, 8)."""
    if threads > 0:
        return threads
    env = str(environ.get("OMP_NUM_THREADS", "")).strip()
    if env.isdigit() and int(env) > 0:
        return int(env)
    return max(1, min(os.cpu_count() or 1, 8))


def set_threads(threads: int) -> None:
    torch.set_num_threads(thread_count(threads))


def _worker_init(_: int) -> None:
    # Loader workers only decode and resize: keep them from spawning thread pools of their own.
    torch.set_num_threads(1)
    import cv2

    cv2.setNumThreads(1)


def make_loader(ds: AffordanceDataset, cfg: TrainConfig, *, shuffle: bool, epoch: int, device: torch.device) -> DataLoader:
    gen = torch.Generator()
    gen.manual_seed(int(np.random.SeedSequence([cfg.seed, epoch]).generate_state(1)[0]))
    return DataLoader(
        ds, batch_size=cfg.batch_size, shuffle=shuffle, generator=gen, num_workers=cfg.workers,
        worker_init_fn=_worker_init if cfg.workers > 0 else None, pin_memory=device.type == "cuda",
        prefetch_factor=2 if cfg.workers > 0 else None,
    )


@torch.inference_mode()
def validate(model: torch.nn.Module, loader: DataLoader, device: torch.device) -> ConfusionMatrix:
    model.eval()
    cm = ConfusionMatrix()
    for batch in loader:
        logits = model(batch["image"].to(device, non_blocking=True))["affordance"]
        cm.update(logits.argmax(1).cpu().numpy(), batch["label"].numpy())
    return cm


def write_checkpoint(path: Path, payload: dict[str, Any]) -> None:
    with atomic.atomic_path(path) as tmp:
        torch.save(payload, tmp)


def read_checkpoint(path: "str | Path", map_location: "str | torch.device" = "cpu") -> dict[str, Any]:
    """Read a checkpoint as tensors and plain data only (`weights_only=True`).

    Why: run folders are passed around (that is what `predict` is for), and a full pickle
    would run whatever code a crafted `best.pt` carries. chocaff's checkpoints hold only
    state dicts, numbers, strings and lists (the config is plain JSON data, also written
    beside them as config.json), so anything else is refused, never unpickled.
    """
    import pickle

    path = Path(path)
    if not path.is_file():
        raise ChocaffError("checkpoint not found", path)
    try:
        ck = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError:
        raise ChocaffError("refused: the checkpoint holds Python objects other than tensors and plain data "
                           "(loading it could run code); chocaff checkpoints never do", path) from None
    except Exception as exc:  # noqa: BLE001 - torch raises many types for broken files
        raise ChocaffError(f"cannot read checkpoint ({exc.__class__.__name__})", path) from None
    if not isinstance(ck, dict) or "model" not in ck or not isinstance(ck.get("config"), dict):
        raise ChocaffError("not a chocaff checkpoint (no model/config)", path)
    return ck


def apply_weights(model: torch.nn.Module, state_dict: Any, cfg: TrainConfig, path: Path) -> None:
    """A checkpoint's weights into the model its config names; weights of another model or encoder are one line."""
    try:
        model.load_state_dict(state_dict)
    except (RuntimeError, TypeError, AttributeError):
        raise ChocaffError(f"the weights do not fit the model the config names ({cfg.model} on {cfg.encoder})",
                           path) from None


class _Progress:
    """A rich progress bar with the running loss and images per second (no-op when disabled)."""

    def __init__(self, enabled: bool) -> None:
        self.bar = None
        if enabled:
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

            console = Console(stderr=True)
            if not console.is_terminal:  # logs and pipes get the one-line epoch summaries only
                return
            self.bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                                TextColumn("loss {task.fields[loss]:.4f}"), TextColumn("{task.fields[speed]:.1f} img/s"),
                                TimeElapsedColumn(), console=console, transient=False)

    def __enter__(self) -> "_Progress":
        if self.bar is not None:
            self.bar.__enter__()
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.bar is not None:
            self.bar.__exit__(*exc)

    def task(self, description: str, total: int) -> Any:
        return self.bar.add_task(description, total=total, loss=float("nan"), speed=0.0) if self.bar is not None else None

    def update(self, task: Any, **kw: Any) -> None:
        if self.bar is not None:
            self.bar.update(task, **kw)

    def log(self, msg: str) -> None:
        if self.bar is not None:
            self.bar.console.print(msg)


def train(cfg: TrainConfig, *, resume: bool = False, echo: Callable[[str], None] = print) -> TrainResult:
    """Train a model on `cfg.data` into `cfg.out`; see the module docstring for what is written."""
    out = Path(cfg.out)
    cfg.validate()  # the options as given, before anything is read (a resumed run validates the merge again)
    check_output_dir(out, "--out")
    start = None
    if resume:
        last = out / "last.pt"
        if not last.is_file():
            raise ChocaffError("nothing to resume: no last.pt in the run folder", out)
        start = read_checkpoint(last)
        saved = TrainConfig.from_json(start["config"], last)
        cfg = dataclasses.replace(saved, **{k: getattr(cfg, k) for k in RUNTIME_FIELDS}, data=cfg.data, out=cfg.out)
    elif (out / "last.pt").exists():
        raise ChocaffError("run folder already holds a run (last.pt); use --resume or another --out", out)
    cfg.validate()
    set_threads(cfg.threads)
    device = resolve_device(cfg.device)
    torch.manual_seed(cfg.seed)

    train_ds = AffordanceDataset(cfg.data, "training", size=cfg.size, crop=cfg.crop, train=True, seed=cfg.seed)
    val_ds = AffordanceDataset(cfg.data, "validation", size=cfg.size, crop=cfg.crop, train=False)
    if len(train_ds) == 0:
        raise ChocaffError("the training split is empty", Path(cfg.data) / "training")
    if len(val_ds) == 0:
        raise ChocaffError("the validation split is empty (needed for lr schedule, early stopping, best.pt)",
                           Path(cfg.data) / "validation")

    model = build_model(cfg.model, pretrained=cfg.pretrained and start is None, encoder=cfg.encoder)
    if start is None:
        if cfg.freeze_encoder and not model.encoder.pretrained_loaded:
            raise ChocaffError(f"--freeze-encoder {cfg.freeze_encoder} would freeze random weights: "
                               f"no ImageNet weights for {cfg.encoder}")
        cfg = dataclasses.replace(cfg, encoder_sha256=model.encoder.weights_sha256)
    model.encoder.freeze(cfg.freeze_encoder)
    model = model.to(device)
    trainable = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.SGD(trainable, lr=cfg.lr, momentum=cfg.momentum, weight_decay=cfg.weight_decay)
    state: dict[str, Any] = {"epoch": 0, "step": 0, "best_miou": -math.inf, "best_epoch": -1, "bad_lr": 0, "bad_stop": 0,
             "lr": cfg.lr, "log": []}
    if start is not None:
        apply_weights(model, start["model"], cfg, out / "last.pt")
        try:
            opt.load_state_dict(start["optimizer"])
        except (KeyError, ValueError, TypeError):
            raise ChocaffError("optimizer state does not fit the model", out / "last.pt") from None
        state = start["state"]
    weights = LossWeights(cfg.w_dice, cfg.w_object, cfg.w_arm)
    make_output_dir(out, "--out")
    atomic.write_json(out / "config.json", {**cfg.to_json(), "parameters": count_parameters(model)})
    origin = ("ImageNet weights sha256 " + cfg.encoder_sha256[:12]) if cfg.encoder_sha256 else "random weights"
    frozen = f", first {cfg.freeze_encoder} stages frozen" if cfg.freeze_encoder else ""
    echo(f"{cfg.model} on {cfg.encoder} ({origin}{frozen}): {count_parameters(model) / 1e6:.2f} M parameters "
         f"({sum(p.numel() for p in trainable) / 1e6:.2f} M trained) on {device}; "
         f"{len(train_ds)} training / {len(val_ds)} validation frames at {cfg.size}px")

    stopped = "epochs"
    if state["bad_stop"] >= cfg.early_stop:
        stopped = "early_stop"
    elif cfg.max_steps and state["step"] >= cfg.max_steps:
        stopped = "max_steps"
    with _Progress(cfg.progress) as bar:
        while state["epoch"] < cfg.epochs and stopped == "epochs":
            epoch = state["epoch"]
            for g in opt.param_groups:
                g["lr"] = state["lr"]
            train_ds.set_epoch(epoch)
            loader = make_loader(train_ds, cfg, shuffle=True, epoch=epoch, device=device)
            task = bar.task(f"epoch {epoch + 1}/{cfg.epochs}", len(loader))
            model.train()
            t0 = time.perf_counter()
            losses, seen = [], 0
            for batch in loader:
                x = batch["image"].to(device, non_blocking=True)
                y = batch["label"].to(device, non_blocking=True)
                loss, _ = acanet_loss(model(x), y, weights)
                if not torch.isfinite(loss):
                    raise ChocaffError(f"loss became {float(loss)} at step {state['step']}; lower --lr", out)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                state["step"] += 1
                losses.append(float(loss.detach()))
                seen += x.shape[0]
                bar.update(task, advance=1, loss=float(np.mean(losses[-20:])), speed=seen / (time.perf_counter() - t0))
                if cfg.max_steps and state["step"] >= cfg.max_steps:
                    stopped = "max_steps"
                    break
            train_time = time.perf_counter() - t0
            cm = validate(model, make_loader(val_ds, cfg, shuffle=False, epoch=epoch, device=device), device)
            iou = cm.iou()
            miou = cm.mean_iou()
            improved = not math.isnan(miou) and miou > state["best_miou"]
            if improved:
                state.update(best_miou=miou, best_epoch=epoch, bad_lr=0, bad_stop=0)
            else:
                state["bad_lr"] += 1
                state["bad_stop"] += 1
            row = {
                "epoch": epoch + 1, "steps": state["step"], "lr": state["lr"],
                "train_loss": float(np.mean(losses)) if losses else None,
                "train_loss_per_step": [round(v, 6) for v in losses],
                "val_iou": {CLASS_NAMES[c]: (None if math.isnan(v) else round(float(v), 4)) for c, v in enumerate(iou)},
                "val_miou": None if math.isnan(miou) else round(miou, 4),
                "improved": improved, "seconds": round(time.perf_counter() - t0, 2),
                "train_seconds": round(train_time, 2), "images_per_second": round(seen / max(train_time, 1e-9), 2),
            }
            state["log"].append(row)
            if state["bad_lr"] >= cfg.lr_patience:
                state["lr"] *= cfg.lr_factor
                state["bad_lr"] = 0
            state["epoch"] = epoch + 1
            payload = {"version": CHECKPOINT_VERSION, "config": cfg.to_json(), "model": model.state_dict(),
                       "optimizer": opt.state_dict(), "state": state, "epoch": epoch + 1,
                       "val_miou": row["val_miou"], "classes": list(CLASS_NAMES)}
            if improved:  # best.pt is for evaluation: no optimiser state (half the size)
                write_checkpoint(out / "best.pt", {k: v for k, v in payload.items() if k != "optimizer"})
            write_checkpoint(out / "last.pt", payload)
            atomic.write_jsonl(out / "log.jsonl", state["log"])
            msg = (f"epoch {epoch + 1}: loss {row['train_loss']:.4f}, val mIoU {miou:.2f} "
                   + " ".join(f"{k} {v:.1f}" for k, v in zip(CLASS_NAMES, iou) if not math.isnan(v))
                   + f", lr {row['lr']:g}, {row['seconds']:.0f}s" + (" (best)" if improved else ""))
            bar.log(msg) if bar.bar is not None else echo(msg)
            if state["bad_stop"] >= cfg.early_stop and stopped == "epochs":
                stopped = "early_stop"
    return TrainResult(out, state["epoch"], state["step"], float(state["best_miou"]), state["best_epoch"] + 1,
                       stopped, list(state["log"]))


def read_log(run: "str | Path") -> list[dict[str, Any]]:
    path = Path(run) / "log.jsonl"
    if not path.is_file():
        raise ChocaffError("training log not found", path)
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


__getattr__ = renamed(__name__, {"load_checkpoint": "read_checkpoint", "save_checkpoint": "write_checkpoint"})  # 0.1's verbs, for one release
