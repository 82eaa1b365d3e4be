"""Each frame's own random generator, a function of (run seed, frame index) only.

Why: outputs must not depend on which worker draws a frame or when, so a run's
bytes are the same for any worker count (DEVELOPERS.md, Rules: determinism).
"""

from __future__ import annotations

import numpy as np


def frame_rng(run_seed: int, index: "str | int") -> np.random.Generator:
    """The frame's own random generator: a function of (run seed, frame index) only."""
    seed, idx = int(run_seed), int(index)
    if seed < 0 or idx < 0:
        raise ValueError(f"seed and frame index must be non-negative, got {seed}, {idx}")
    return np.random.default_rng(np.random.SeedSequence([seed, idx]))
