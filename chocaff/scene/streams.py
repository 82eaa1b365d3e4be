"""One random stream per concern of a frame: pose, cloth, clutter, light, shadow, camera, colour, skin, Cycles,
material.

Why: a frame's draws used to come from one generator in one fixed order, so switching one effect off
(`--no-shadows`, `--camera-effects none`, `--no-distractors`) shifted every draw after it and changed
things that had nothing to do with the switch; code had to keep "unused" draws in step. Each concern
now has its own generator, a function of (run seed, frame index, concern) only: turning one effect
off, or a backend that does not use a draw, moves nothing else.

The pose stream is `SeedSequence([seed, index])`, the one generator of 0.2, so frames whose pose
draws did not change (no tablecloth drawn before them) keep their poses, labels and depth; the
skin stream is the one `chocaff.scene.skin` always had.
"""

from __future__ import annotations

import numpy as np

#: The concerns and the third word of their seed sequence (pose: none, 0.2's frame generator).
STREAMS: dict[str, int | None] = {
    "pose": None,
    "cloth": 0xC107,
    "clutter": 0xC1A7,
    "light": 0x1167,
    "shadow": 0x5AD0,
    "camera": 0xCA3E,
    "colour": 0xC010,
    "skin": 0x5C1A,
    "cycles": 0xC9C1,
    "material": 0x3A7E,  # `render --materials random` (chocaff.scene.random_material)
}


def stream(seed: int, index: "str | int", concern: str) -> np.random.Generator:
    """The frame's generator for `concern` (one of STREAMS): a function of (run seed, frame index) only."""
    s, i = int(seed), int(index)
    if s < 0 or i < 0:
        raise ValueError(f"seed and frame index must be non-negative, got {s}, {i}")
    if concern not in STREAMS:
        raise ValueError(f"unknown random stream {concern!r} (one of {', '.join(STREAMS)})")
    word = STREAMS[concern]
    return np.random.default_rng(np.random.SeedSequence([s, i] if word is None else [s, i, word]))


class FrameStreams:
    """The streams of one frame, each made on first use (a frame that draws no clutter makes no clutter stream)."""

    def __init__(self, seed: int, index: "str | int") -> None:
        self.seed, self.index = int(seed), int(index)
        self._made: dict[str, np.random.Generator] = {}

    def __getitem__(self, concern: str) -> np.random.Generator:
        got = self._made.get(concern)
        if got is None:
            got = self._made[concern] = stream(self.seed, self.index, concern)
        return got
