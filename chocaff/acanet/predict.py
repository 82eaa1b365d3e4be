"""Run a trained model: shared checkpoint loading, label overlays, and `chocaff predict` on any photos.

Photos carry no object box, so they are resized whole to the network input
(no thesis crop) and the prediction is resized back with nearest-neighbour.
"""

from __future__ import annotations

from chocaff._compat import renamed

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from chocaff.acanet.augment import normalise, resize
from chocaff.acanet.models import build_model
from chocaff.acanet.trainer import TrainConfig, apply_weights, read_checkpoint, resolve_device
from chocaff.core.classes import colour_lut
from chocaff.core.errors import ChocaffError
from chocaff.core.images import read_image, write_label_png, write_png


@dataclass(frozen=True)
class LoadedModel:
    model: torch.nn.Module
    config: TrainConfig
    device: torch.device
    checkpoint: Path
    epoch: int


def checkpoint_path(run: "str | Path", which: str = "best") -> Path:
    """`which` is best, last, or a path to a .pt file."""
    if which in ("best", "last"):
        path = Path(run) / f"{which}.pt"
        if not path.is_file():
            raise ChocaffError(f"no {which}.pt in the run folder (did training run?)", run)
        return path
    return Path(which)


def read_model(run: "str | Path", which: str = "best", device: str = "auto") -> LoadedModel:
    path = checkpoint_path(run, which)
    dev = resolve_device(device)
    ck = read_checkpoint(path, map_location=dev)
    cfg = TrainConfig.from_json(ck["config"], path)
    cfg.check_names(path)
    model = build_model(cfg.model, encoder=cfg.encoder)  # the encoder's weights come from the checkpoint
    apply_weights(model, ck["model"], cfg, path)
    model.to(dev).eval()
    return LoadedModel(model, cfg, dev, path, int(ck.get("epoch", 0)))


def overlay(rgb: np.ndarray, labels: np.ndarray, alpha: float = 0.5) -> np.ndarray:
    """Blend class colours over a photo; background pixels stay untouched."""
    colours = colour_lut()[labels]
    out = rgb.astype(np.float32)
    fg = labels > 0
    out[fg] = (1 - alpha) * out[fg] + alpha * colours[fg]
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)


@torch.inference_mode()
def predict_logits(lm: LoadedModel, rgb_batch: np.ndarray) -> torch.Tensor:
    """(N,S,S,3) uint8 at the network input size -> (N,4,S,S) affordance logits on the CPU."""
    x = torch.from_numpy(np.stack([normalise(im) for im in rgb_batch])).to(lm.device)
    return lm.model(x)["affordance"].float().cpu()


def predict_image(lm: LoadedModel, rgb: np.ndarray, size: "int | None" = None) -> np.ndarray:
    """Class ids (H,W) uint8 for one photo of any size."""
    s = size or lm.config.size
    small = resize(rgb, (s, s), nearest=False)
    labels = predict_logits(lm, small[None])[0].argmax(0).numpy().astype(np.uint8)
    return resize(labels, rgb.shape[:2], nearest=True)


def predict_files(run: "str | Path", images: "list[Path]", out: "str | Path", *, which: str = "best",
                  device: str = "auto", size: "int | None" = None,
                  echo: Callable[[str], None] = print) -> list[Path]:
    """Write out/label/<stem>.png (greyscale class-id PNG) and out/overlay/<stem>.png per image."""
    images = [Path(p) for p in images]
    stems = [p.stem for p in images]
    dup = sorted({s for s in stems if stems.count(s) > 1})
    if dup:
        raise ChocaffError(f"several input images share the name {dup[0]!r}; outputs would collide", images[stems.index(dup[0])])
    if size is not None:
        from chocaff.core.limits import check_side

        check_side(size, "--size", lo=32)
        if size % 32:
            raise ChocaffError(f"--size must be a positive multiple of 32, got {size}")
    from chocaff.core.paths import make_output_dir

    lm = read_model(run, which, device)
    out = make_output_dir(out)  # out/label and out/overlay: never through a link planted there
    written = []
    for p in images:
        rgb = read_image(p, mode="rgb")
        labels = predict_image(lm, rgb, size)
        write_label_png(out / "label" / f"{p.stem}.png", labels)
        write_png(out / "overlay" / f"{p.stem}.png", overlay(rgb, labels))
        written.append(out / "label" / f"{p.stem}.png")
        counts = np.bincount(labels.ravel(), minlength=4)
        echo(f"{p}: " + ", ".join(f"{n} {100 * c / labels.size:.1f}%" for n, c in
                                  zip(("background", "graspable", "contain", "arm"), counts)))
    return written


__getattr__ = renamed(__name__, {"load_model": "read_model"})  # 0.1's verbs, for one release
