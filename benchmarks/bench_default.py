"""The default run before and after, in one run of this script.

    bash .ci/setup bench && .venv/bin/python benchmarks/bench_default.py                 # 16 + 32 frames per side
    .venv/bin/python benchmarks/bench_default.py --frames 24 --before 1a8f04c --full    # + the whole default run
    .venv/bin/python benchmarks/bench_default.py --frames 8 --before-tree B   # B: `git archive REV | tar -x -C B`

"before" is `chocaff render` of chocaff 0.2 (git revision `--before`, default 1a8f04c: procedural arm, 9 photos, no
tablecloth or distractors), checked out into a temporary git worktree; "after" is this tree's `chocaff render` with
its defaults (anatomical arm, 37 backgrounds, tablecloths, distractors, and everything else that is on by
default). Both run the same CLI command in a fresh process, full RGB, into fresh folders: once with `--limit N`
and once with `--limit 2N`; the difference of the two wall times over N is the cost per frame without process
start-up, imports and GL context (the rows alternate before/after so that drift of this shared machine hits both).
`--full` also times the whole default run of each side (every frame of its `manifests/default.toml`, all cores,
start-up and caches included: the job a user runs), with the CPU seconds per frame of each; the README promises the
after side under 5 minutes on 2 cores.
Prints wall and CPU seconds per frame (CPU: the render process and its workers, from getrusage), the after/before
rate by each, and the machine load before and after.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _render(src: Path, out: Path, workers: int, limit: int | None) -> tuple[float, float]:
    """(wall seconds, CPU seconds of the render and its workers)."""
    shutil.rmtree(out, ignore_errors=True)
    cmd = [sys.executable, "-m", "chocaff", "render", "--out", str(out), "--workers", str(workers), "--no-progress"]
    if limit is not None:
        cmd += ["--limit", str(limit)]
    env = {**os.environ, "PYTHONPATH": str(src)}
    t, c = time.perf_counter(), _cpu()
    res = subprocess.run(cmd, cwd=src, env=env, capture_output=True, text=True)
    dt, dc = time.perf_counter() - t, _cpu() - c
    if res.returncode != 0:
        raise SystemExit(f"{src}: chocaff render failed ({res.returncode}):\n{res.stdout[-2000:]}{res.stderr[-2000:]}")
    return dt, dc


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=16, help="N: each side renders N and 2N frames")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--before", default="1a8f04c", help="git revision of the 'before' tree (chocaff 0.2)")
    ap.add_argument("--before-tree", type=Path, default=None,
                    help="an extracted 'before' source tree (e.g. `git archive REV | tar -x -C DIR`) instead of --before")
    ap.add_argument("--full", action="store_true", help="also time the whole default run of each side")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="chocaff-bench-default-"))
    before = args.before_tree.resolve() if args.before_tree is not None else work / "before-src"
    if args.before_tree is None:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(before), args.before], check=True,
                       capture_output=True)
    try:
        print(f"load before: {os.getloadavg()}  (machine: {os.cpu_count()} cores)", flush=True)
        times: dict[str, dict[int, tuple[float, float]]] = {"before": {}, "after": {}}
        n = args.frames
        for limit in (n, 2 * n):
            for side, src in (("before", before), ("after", ROOT)):
                times[side][limit] = _render(src, work / f"{side}-{limit}", args.workers, limit)
                wall, cpu = times[side][limit]
                print(f"{side:<7} --limit {limit:<4} {wall:7.1f} s wall {cpu:7.1f} s CPU", flush=True)
        per = {side: [(t[2 * n][i] - t[n][i]) / n for i in (0, 1)] for side, t in times.items()}
        for side in ("before", "after"):
            print(f"{side:<7} {per[side][0] * 1000:8.1f} ms/frame wall, {per[side][1] * 1000:8.1f} ms/frame CPU "
                  f"({args.workers} worker(s))")
        print(f"after/before rate: {per['before'][0] / per['after'][0]:.2f}x by wall time, "
              f"{per['before'][1] / per['after'][1]:.2f}x by CPU time (the steadier figure on a shared machine)")
        if args.full:  # the whole default job of each side: its own frame count, all cores
            full = {}
            for side, src in (("before", before), ("after", ROOT)):
                wall, cpu = _render(src, work / f"full-{side}", os.cpu_count() or 1, None)
                frames = sum(1 for _ in (work / f"full-{side}").glob("*/rgb/*.png"))
                full[side] = cpu / max(frames, 1)
                print(f"whole default run ({side}): {frames} frames in {wall:.0f} s wall ({wall / 60:.1f} min), "
                      f"{cpu:.0f} s CPU = {full[side] * 1000:.1f} ms CPU/frame on {os.cpu_count()} workers", flush=True)
            print(f"whole default run, after/before rate by CPU per frame: {full['before'] / full['after']:.2f}x")
        print(f"load after: {os.getloadavg()}")
    finally:
        if args.before_tree is None:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(before)], capture_output=True)
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
