"""Cost per frame of the arm's per-frame look (chocaff.scene.skin), before/after in one run.

    .venv/bin/python benchmarks/bench_arm.py                     # 24 hand-held frames per row, one worker
    .venv/bin/python benchmarks/bench_arm.py --frames 48 --grasps DIR --objects 0,1

Rows (same objects, seed and frame plan; every frame hand-held, so every frame pays for the arm; each a fresh
output folder, full RGB new data at 640x480, the default look otherwise):
- flat tone : arm_look=False, the grasp table's one skin tone (before);
- skin, no sleeves : per-frame tone and texture (--no-sleeves);
- skin + sleeves : the default (half the arms in a sleeve, some with a cuff);
- flat tone, again : the first row repeated, to show how far the shared machine drifted during the run.
Then the look's own CPU cost, without GL: median milliseconds of draw_skin + arm_look over 60 frames, per grasp
mesh geometry cached as the frame job caches it.
A short warm-up run (not reported) pays imports, GL start-up and mesh loading first. Prints seconds per
frame, the rate relative to the first row and the machine load before and after (compare ratios from one run).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

from bench_content import _run as run_rows  # one timed run of new data, same settings


def _run(out: Path, frames: int, objects: tuple[int, ...], grasps: Path | None, **kw) -> float:
    """Seconds per frame of one fresh run; every frame hand-held."""
    return run_rows(out, frames, 1, objects, grasps=grasps, table_top_fraction=0.0, **kw)



def _look_ms(objects: tuple[int, ...], grasps: Path | None) -> float:
    import time

    import numpy as np

    from chocaff.hands.grasps import grasp_extras, read_grasp_mesh
    from chocaff.scene.skin import arm_geometry, arm_look, draw_skin, skin_rng, wrist_distance

    rows = grasp_extras(grasps)
    gid = next(g for g, r in sorted(rows.items()) if r["object_id"] in objects)
    mesh = read_grasp_mesh(gid, grasps)
    geom = arm_geometry(mesh.vertices, mesh.faces, wrist_distance(mesh.vertices, rows[gid]["forearm_direction"], 0.3))
    times = []
    for i in range(60):
        t = time.perf_counter()
        arm_look(geom, draw_skin(skin_rng(0, i)))
        times.append(time.perf_counter() - t)
    return 1000.0 * float(np.median(times))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--objects", default="0,1,2,3,4,5", help="object ids, comma separated")
    ap.add_argument("--grasps", type=Path, default=None, help="grasp folder (default: the bundled grasps)")
    args = ap.parse_args()
    objects = tuple(int(i) for i in args.objects.split(","))
    work = Path(tempfile.mkdtemp(prefix="chocaff-bench-arm-"))
    print(f"load before: {os.getloadavg()}")
    _run(work / "warm", max(4, args.frames // 4), objects, args.grasps)  # imports, GL, mesh caches
    rows = [("flat tone (before)", {"arm_look": False}), ("skin, no sleeves", {"sleeves": False}),
            ("skin + sleeves (default)", {}), ("flat tone, again", {"arm_look": False})]
    base = None
    for i, (name, kw) in enumerate(rows):
        s = _run(work / f"row{i}", args.frames, objects, args.grasps, **kw)
        base = base or s
        print(f"{name:28s} {s:6.3f} s/frame   rate x{base / s:5.2f}")
    print(f"load after: {os.getloadavg()}")
    print(f"look alone: {_look_ms(objects, args.grasps):.1f} ms/frame (median, sleeves on)")
    shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
