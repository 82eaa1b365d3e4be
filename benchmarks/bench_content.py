"""Cost per frame of the new scene content, before/after in one run.

    .venv/bin/python benchmarks/bench_content.py               # 24 frames per row, one worker
    .venv/bin/python benchmarks/bench_content.py --frames 96

Rows (same objects, seed and frame plan size; each a fresh output folder, full RGB new data), all on the default
set's backgrounds whose support plane is "virtual" (the room views: the only ones that get cloth and clutter):
- neither : --no-tablecloth --no-distractors --no-second-hand (the base);
- cloth only : --no-distractors --no-second-hand (what the cloth costs);
- everyday only : cloth and 0-3 everyday objects (MAX_CONTAINERS patched to 0: in-process, so --workers 1 only),
  the clutter as it was before other containers and the second arm;
- no second hand : cloth, everyday objects and other containers (--no-second-hand);
- all (defaults) : cloth, everyday objects, other containers and a second arm;
- neither, again : the first row repeated, to show how much the shared machine drifted during the run.
A short warm-up run (not reported) pays imports, GL start-up and mesh loading first.
Prints seconds per frame and the rate relative to `neither`, plus the machine load before and after
(the machine is shared: compare ratios from one run, not absolute numbers across runs).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))


def _run(out: Path, frames: int, workers: int, objects: tuple[int, ...] = tuple(range(6)),
         max_containers: int | None = None, **kw) -> float:
    from chocaff.render.config import RenderConfig, RunOptions
    from chocaff.render.new import run_new_full
    from chocaff.scene import distractors

    shutil.rmtree(out, ignore_errors=True)
    cfg = RenderConfig(object_ids=objects, limit=frames, protocol="choc_aff", **kw)
    opts = RunOptions(out=out, workers=workers, progress=False, contact_sheet=False)
    keep = distractors.MAX_CONTAINERS
    distractors.MAX_CONTAINERS = keep if max_containers is None else max_containers
    try:
        t = time.perf_counter()
        run = run_new_full(cfg, opts)
        dt = time.perf_counter() - t
    finally:
        distractors.MAX_CONTAINERS = keep
    if run.result.failures:
        raise SystemExit(f"{len(run.result.failures)} frames failed in {out}")
    return dt / frames


def main() -> None:
    from chocaff.core.assets import backgrounds_dir

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args()
    if args.workers != 1:
        raise SystemExit("the 'everyday only' row patches a module constant in this process: use --workers 1")
    work = Path(tempfile.mkdtemp(prefix="chocaff-bench-content-"))
    print(f"load before: {os.getloadavg()}")
    from chocaff.core.camera import CHOC_INTRINSICS as K
    from chocaff.scene.backgrounds import read_backgrounds

    rooms = tuple(b.name for b in read_backgrounds(backgrounds_dir(), size=(K.width, K.height))
                  if b.surface == "virtual")
    _run(work / "warm", max(4, args.frames // 4), args.workers, background_names=rooms)  # imports, GL, caches
    off = {"tablecloth": False, "distractors": False, "second_hand": False}
    rows = [("neither", off), ("cloth only", {"distractors": False, "second_hand": False}),
            ("everyday only", {"second_hand": False, "max_containers": 0}),
            ("no second hand", {"second_hand": False}), ("all (defaults)", {}), ("neither, again", off)]
    base = None
    for i, (name, kw) in enumerate(rows):
        spf = _run(work / str(i), args.frames, args.workers, background_names=rooms, **kw)
        base = base or spf
        print(f"{name:<26} {spf * 1000:8.1f} ms/frame   rate {base / spf:5.2f} x neither", flush=True)
    print(f"load after: {os.getloadavg()}")
    shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
