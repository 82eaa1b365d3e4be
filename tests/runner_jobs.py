"""A small real FrameJob for the runner tests: seeded noise written as PNGs through chocaff.core.images.

It lives in its own module (not a test file) so spawned workers, Ray actors and
the subprocess in the kill test can all import it by name.
"""

from __future__ import annotations

import os
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from chocaff.core.errors import ChocaffError
from chocaff.core.images import encode_label_png, encode_png, sha256_bytes
from chocaff.core import atomic
from chocaff.dataset.manifest import FrameRecord
from chocaff.runner.records import FrameOutcome
from chocaff.runner.seeds import frame_rng


@dataclass
class NoiseJob:
    out: str
    seed: int = 7
    width: int = 64
    height: int = 48
    sleep: float = 0.0  # seconds per frame, so a test can kill a run midway
    fail: tuple[str, ...] = ()  # frames whose "input" is bad (ChocaffError)
    crash: tuple[str, ...] = ()  # frames on which the worker process dies
    setup_dir: str | None = None  # each setup() leaves a file here, so tests can count them
    fail_setup: bool = False
    variant: str = "a"  # part of the fingerprint

    def fingerprint(self) -> str:
        return f"noise:{self.seed}:{self.width}x{self.height}:{self.variant}"

    def setup(self) -> None:
        if self.fail_setup:
            raise ChocaffError("no GL context for this test", "/dev/null")
        if self.setup_dir:
            Path(self.setup_dir).mkdir(parents=True, exist_ok=True)
            (Path(self.setup_dir) / f"setup-{os.getpid()}-{uuid.uuid4().hex}").write_text("")
        self._scratch = np.zeros((self.height, self.width), np.uint8)  # per-worker state, like a renderer

    def teardown(self) -> None:
        self._scratch = None

    def process(self, index: str) -> FrameOutcome:
        if index in self.fail:
            raise ChocaffError("malformed annotation (test)", f"annotations/{index}.json")
        if index in self.crash:
            os._exit(3)
        if self.sleep:
            time.sleep(self.sleep)
        rng = frame_rng(self.seed, index)
        rgb = rng.integers(0, 256, (self.height, self.width, 3), dtype=np.uint8)
        label = rng.integers(0, 4, (self.height, self.width), dtype=np.uint8)
        files, digests = {}, {}
        for kind, data in (("rgb", encode_png(rgb)), ("label", encode_label_png(label))):
            rel = f"training/{kind}/{index}.png"
            atomic.write_bytes(Path(self.out) / rel, data)
            files[kind], digests[kind] = rel, sha256_bytes(data)
        counts = np.bincount(label.ravel(), minlength=4)
        record = FrameRecord(
            index=index,
            split="training",
            files=files,
            sha256=digests,
            object_id=int(index) % 48,
            category="stem",
            grasp_id=None,
            hand_side=None,
            grasp_type=None,
            background="000000.png",
            pose={"u": float(rng.random())},
            class_pixels={k: int(v) for k, v in zip(("background", "graspable", "contain", "arm"), counts)},
            bbox_xywh=None,
            occlusion_ratio=0.0,
        )
        return FrameOutcome(index, record, None)


def tree_hashes(root: "str | Path") -> dict[str, str]:
    """rel path -> sha256 of every file under root, the runner's journal excluded."""
    root = Path(root)
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file() and ".chocaff-journal" not in p.parts:
            out[p.relative_to(root).as_posix()] = sha256_bytes(p.read_bytes())
    return out


def names(lo: int, hi: int) -> list[str]:
    return [f"{i:06d}" for i in range(lo, hi + 1)]
