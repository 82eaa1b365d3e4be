"""Seconds per frame and peak memory of the RGB backends: raster against Cycles at 16/32/64 spp, denoised or not.

    .venv/bin/python benchmarks/bench_cycles.py                          # 320x240, 4 frames per row
    .venv/bin/python benchmarks/bench_cycles.py --size 640 480 --frames 2 --json cycles.json
    .venv/bin/python benchmarks/bench_cycles.py --device OPTIX           # on a machine with an NVIDIA GPU
    .venv/bin/python benchmarks/bench_cycles.py --sheet docs/cycles_sheet.png   # README's picture, no timing

Every row renders the same frames (the bundled glass cup 29 and cereal box 0, held and standing, over the
bundled photos) through `chocaff.render.job.NewFrameJob`, the job the runner drives, in this process (one
worker). The first frame of each row is a warm-up (Blender start, mesh loading) and is not counted. Per frame:
wall seconds, and CPU seconds of this process plus its Blender worker (less sensitive to a loaded machine than
wall time). Peak memory is the kernel's high-water mark (VmHWM) of the chocaff worker (reset per row) and of
its Blender process (a new one per row). The Cycles environment must exist (`chocaff setup-cycles` or CHOCAFF_BLENDER_PYTHON).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from chocaff.core.camera import CHOC_INTRINSICS
from chocaff.render.cycles import CyclesOptions
from chocaff.render.config import RenderConfig
from chocaff.render.inputs import resolve_inputs
from chocaff.render.job import NewFrameJob


def _hwm_mib(pid: int) -> float:
    """Peak resident set size of a process (Linux /proc VmHWM), MiB."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def _cpu_s(pid: int) -> float:
    import psutil

    t = psutil.Process(pid).cpu_times()
    return t.user + t.system


def run_row(base: RenderConfig, renderer: str, opts: CyclesOptions | None, frames: int, out: Path,
            threads: int = 0) -> dict:
    cfg = replace(base, renderer=renderer, cycles=opts)
    inputs = resolve_inputs(cfg)
    job = NewFrameJob(cfg, out, inputs, cycles_threads=threads)
    job.setup()
    me = os.getpid()
    Path(f"/proc/{me}/clear_refs").write_text("5")  # reset this process's peak RSS: each row measures its own
    blender = job.cycles_backend().pid if renderer != "raster" else None
    pids = [me] + ([blender] if blender else [])
    try:
        job.process(inputs.frames[0].index)  # warm-up: not counted
        wall, cpu = [], []
        for spec in inputs.frames[1: frames + 1]:
            c0, t0 = sum(_cpu_s(p) for p in pids), time.perf_counter()
            outcome = job.process(spec.index)
            wall.append(time.perf_counter() - t0)
            cpu.append(sum(_cpu_s(p) for p in pids) - c0)
            if outcome.failure is not None:
                raise SystemExit(f"frame {spec.index} failed: {outcome.failure.reason}")
        row = {"renderer": renderer, "samples": opts.samples if opts else None,
               "denoise": opts.denoise if opts else None, "frames": len(wall),
               "s_per_frame": sum(wall) / len(wall), "cpu_s_per_frame": sum(cpu) / len(cpu),
               "peak_rss_worker_mib": _hwm_mib(me),
               "peak_rss_blender_mib": _hwm_mib(blender) if blender else None}
    finally:
        job.teardown()
    return row


def sheet(base: RenderConfig, path: Path, frames: int, opts: CyclesOptions, threads: int = 0) -> None:
    """Rows of (raster | Cycles) for the same frames (`frames` of the glass cup, then of the box), and CHOC's own
    frame 000251 (tests/data) beside them."""
    import cv2
    import numpy as np

    from chocaff.core.images import read_image, write_png

    tiles: dict[str, list] = {}
    with tempfile.TemporaryDirectory(prefix="chocaff-sheet-") as tmp:
        for renderer, o in (("raster", None), ("cycles", opts)):
            cfg = replace(base, renderer=renderer, cycles=o, randomise=False)
            inputs = resolve_inputs(cfg)
            out = Path(tmp) / renderer
            job = NewFrameJob(cfg, out, inputs, cycles_threads=threads)
            job.setup()
            try:
                picked = [f for oid in (29, 0) for f in [g for g in inputs.frames if g.object_id == oid][:frames]]
                for spec in picked:  # glass first: what the raster path cannot draw
                    rec = job.process(spec.index).record
                    tiles.setdefault(spec.index, []).append(read_image(out / rec.files["rgb"], mode="rgb"))
            finally:
                job.teardown()
    h, w = base.intrinsics.height, base.intrinsics.width
    choc = read_image(HERE.parent / "tests/data/choc-sample/mixed-reality/rgb/b_000001_001000/000251.png", mode="rgb")
    choc = cv2.resize(choc, (w, h), interpolation=cv2.INTER_AREA)
    blank = np.full_like(choc, 255)
    rows = [np.concatenate([*pair, choc if n == 0 else blank], axis=1) for n, pair in enumerate(tiles.values())]
    write_png(path, np.concatenate(rows, axis=0))
    print(f"wrote {path}: columns raster | Cycles ({opts.samples} spp, denoise {opts.denoise}) | CHOC 000251")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", type=int, nargs=2, default=(320, 240), metavar=("W", "H"))
    ap.add_argument("--frames", type=int, default=4, help="timed frames per row (after one warm-up frame)")
    ap.add_argument("--samples", type=int, nargs="+", default=(16, 32, 64))
    ap.add_argument("--device", default="CPU")
    ap.add_argument("--threads", type=int, default=0, help="Blender threads (0: all cores)")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--sheet", type=Path, default=None, help="write the raster/Cycles/CHOC picture instead")
    args = ap.parse_args()

    k = CHOC_INTRINSICS.with_size(*args.size)
    base = RenderConfig(intrinsics=k, object_ids=(0, 29), frames_per_pair=1, table_top_fraction=0.25)
    if args.sheet:
        sheet(base, args.sheet, args.frames, CyclesOptions(samples=max(args.samples), denoise=True, device=args.device),
              args.threads)
        return
    print(f"machine: {os.cpu_count()} cores; load average before: {os.getloadavg()}; {args.size[0]}x{args.size[1]}; "
          f"device {args.device}", flush=True)
    rows = []
    with tempfile.TemporaryDirectory(prefix="chocaff-bench-cycles-") as tmp:
        plan = [("raster", None)] + [("cycles", CyclesOptions(samples=s, denoise=d, device=args.device))
                                     for s in args.samples for d in (False, True)]
        for n, (renderer, opts) in enumerate(plan):
            row = run_row(base, renderer, opts, args.frames, Path(tmp) / f"row{n}", args.threads)
            rows.append(row)
            print(json.dumps(row), flush=True)
    ref = rows[0]["s_per_frame"]
    print(f"\nload average after: {os.getloadavg()}\n")
    print("| renderer | spp | denoise | s/frame | CPU-s/frame | x raster | peak RSS worker | peak RSS Blender |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        blender = f"{r['peak_rss_blender_mib']:.0f} MiB" if r["peak_rss_blender_mib"] else "-"
        print(f"| {r['renderer']} | {r['samples'] or '-'} | {'' if r['denoise'] is None else ('on' if r['denoise'] else 'off')} "
              f"| {r['s_per_frame']:.2f} | {r['cpu_s_per_frame']:.2f} | {r['s_per_frame'] / ref:.0f} "
              f"| {r['peak_rss_worker_mib']:.0f} MiB | {blender} |")
    if args.json:
        args.json.write_text(json.dumps({"size": list(args.size), "device": args.device, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
