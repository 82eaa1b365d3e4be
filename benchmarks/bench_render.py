"""Throughput and memory of `chocaff render` at 640x480, through the real runner.

    .venv/bin/python benchmarks/bench_render.py                 # label-only + full new data, 1 and 2 workers
    .venv/bin/python benchmarks/bench_render.py --frames 1920 --only label
    .venv/bin/python benchmarks/bench_render.py --flat 1000 10000 --only label   # memory flatness

What it measures (each row is a fresh output folder, so no run resumes another):
- label  : `render --choc` (chocaff.render.choc: read annotation + CHOC mask, render the
           labelled object, write affordance + label PNGs, hard-link rgb/mask, QC) over a
           generated CHOC root (benchmarks/choc_input.py);
- new    : full new-data rendering (chocaff.render.new: sampler, label + PBR RGB renders,
           compositing, CHOC root + split files);
- floor  : the same frames' file work alone, through the same runner: decode the inputs,
           encode and write the outputs, with no rendering -- what no renderer can beat.
fps (end-to-end) counts worker start-up and mesh loading; fps (steady) is the rate after the
first 10% of frames (timed as outcomes reach the driver), i.e. what a 138k-frame run sees.
Peak RSS is sampled (psutil, every 50 ms) on every worker process (the driver itself when
workers=1, which runs in-process). Machine load matters on a shared box: `uptime` is printed.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

import choc_input


# --------------------------------------------------------------------------- memory sampling


class RssSampler:
    """Peak resident memory per process: the driver and its worker processes."""

    def __init__(self, interval: float = 0.05) -> None:
        import psutil

        self._psutil = psutil
        self.me = psutil.Process()
        self.peak: dict[int, int] = {}
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._loop, daemon=True)

    def _procs(self):
        out = [self.me]
        for c in self.me.children(recursive=True):
            try:
                cmd = " ".join(c.cmdline())
            except self._psutil.Error:
                continue
            if "resource_tracker" not in cmd and "semaphore_tracker" not in cmd:
                out.append(c)
        return out

    def _loop(self) -> None:
        while not self._stop.is_set():
            for p in self._procs():
                try:
                    rss = p.memory_info().rss
                except self._psutil.Error:
                    continue
                self.peak[p.pid] = max(self.peak.get(p.pid, 0), rss)
            self._stop.wait(0.05)

    def __enter__(self) -> "RssSampler":
        self._t.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._t.join()

    def worker_peak(self, workers: int) -> int:
        """Peak RSS of the busiest worker (the driver when it renders in-process)."""
        others = {pid: v for pid, v in self.peak.items() if pid != self.me.pid}
        if workers == 1 or not others:
            return self.peak.get(self.me.pid, 0)
        return max(others.values())


# --------------------------------------------------------------------------- floor jobs


def _check_png(data: bytes, path: Path) -> None:
    if not (data.startswith(b"\x89PNG\r\n\x1a\n") and data.endswith(b"IEND\xaeB`\x82")):
        raise RuntimeError(f"{path}: not a complete PNG")


class LabelFloorJob:
    """`render --choc`'s file work without the renderer: read annotation, decode the mask, read and check
    rgb/mask bytes, encode the two label PNGs (a stand-in label from the mask) and write / hard-link."""

    def __init__(self, root: Path, out: Path) -> None:
        self.root, self.out = Path(root), Path(out)

    def setup(self) -> None:
        from chocaff.core.classes import MASK_HAND

        self._lut = np.zeros(256, np.uint8)
        self._lut[[50, 100, 150]] = 1
        self._lut[MASK_HAND] = 3

    def teardown(self) -> None:
        pass

    def process(self, index: str):
        from chocaff.core import atomic
        from chocaff.choc.layout import frame_path
        from chocaff.core.images import read_image, sha256_bytes, write_label_png
        from chocaff.dataset.manifest import FrameRecord
        from chocaff.choc.poses import read_annotation
        from chocaff.runner.records import FrameOutcome

        a = read_annotation(frame_path(self.root, "annotations", index))
        mask = read_image(frame_path(self.root, "mask", index), mode="grey")
        files, sha = {}, {}
        for kind in ("rgb", "mask"):
            src = frame_path(self.root, kind, index)
            data = src.read_bytes()
            _check_png(data, src)
            rel = f"training/{kind}/{index}.png"
            atomic.link_or_write(src, data, self.out / rel)
            files[kind], sha[kind] = rel, sha256_bytes(data)
        label = self._lut[mask]
        affordance = np.where(label == 3, 0, label).astype(np.uint8)
        for kind, img in (("affordance", affordance), ("label", label)):
            rel = f"training/{kind}/{index}.png"
            files[kind], sha[kind] = rel, sha256_bytes(write_label_png(self.out / rel, img))
        rec = FrameRecord(index, "training", files, sha, a.object_id, "stem", a.grasp_id, None, None,
                          a.background_id, {}, {}, None, 0.0)
        return FrameOutcome(index, rec, None)


class NewFloorJob:
    """New data's file work without rendering: a background photo decoded, then every output a new frame
    has (CHOC rgb/mask/depth/amodal/annotation, split affordance/label, hard links) encoded and written."""

    def __init__(self, out: Path, photos: list[Path]) -> None:
        self.out, self.photos = Path(out), [Path(p) for p in photos]

    def setup(self) -> None:
        pass

    def teardown(self) -> None:
        pass

    def process(self, index: str):
        from chocaff.core import atomic
        from chocaff.choc.layout import frame_path
        from chocaff.core.images import encode_label_png, encode_png, read_image, sha256_bytes
        from chocaff.dataset.manifest import FrameRecord
        from chocaff.runner.records import FrameOutcome

        rgb = read_image(self.photos[int(index) % len(self.photos)], mode="rgb")
        mask = np.zeros(rgb.shape[:2], np.uint8)
        mask[180:300, 260:380] = 100
        mask[260:480, 330:420] = 200
        depth = np.repeat(np.where(mask > 0, 600, 0).astype(np.uint16)[:, :, None], 3, axis=2)  # CHOC: 3 channels
        label = np.select([mask == 100, mask == 200], [1, 3], 0).astype(np.uint8)
        shared = {"rgb": encode_png(rgb), "mask": encode_png(mask), "depth": encode_png(depth),
                  "amodal": encode_png(np.where(mask == 100, 100, 0).astype(np.uint8))}
        extra, files, sha = {}, {}, {}
        for kind, data in shared.items():
            p = frame_path(self.out, kind, index)
            atomic.write_bytes(p, data)
            extra[p.relative_to(self.out).as_posix()] = sha256_bytes(data)
            rel = f"training/{kind}/{index}.png"
            atomic.link_or_write(p, data, self.out / rel)
            files[kind], sha[kind] = rel, sha256_bytes(data)
        atomic.write_json(frame_path(self.out, "annotations", index), {"object_id": 1, "index": index})
        for kind, img in (("affordance", np.where(label == 3, 0, label).astype(np.uint8)), ("label", label)):
            rel = f"training/{kind}/{index}.png"
            data = encode_label_png(img)
            atomic.write_bytes(self.out / rel, data)
            files[kind], sha[kind] = rel, sha256_bytes(data)
        rec = FrameRecord(index, "training", files, sha, 1, "nonstem", None, None, None, "x", {}, {}, None, 0.0)
        return FrameOutcome(index, rec, None, extra)


# --------------------------------------------------------------------------- runs


@dataclass
class Row:
    path: str
    workers: int
    frames: int
    seconds: float
    fps: float
    steady_fps: float | None
    peak_rss_mib: float
    failures: int


def _fresh(p: Path) -> Path:
    shutil.rmtree(p, ignore_errors=True)
    p.mkdir(parents=True)
    return p


class FrameClock:
    """Arrival time of every frame outcome in the driver (via run_frames(on_frame=...)).

    run_choc / run_new look chocaff.runner.driver.run_frames up at call time, so wrapping the
    module attribute reaches them without changing their signatures.
    """

    def __init__(self) -> None:
        self.times: list[float] = []

    def __enter__(self) -> "FrameClock":
        import chocaff.runner.driver as runner

        self._runner, self._orig = runner, runner.run_frames

        def wrapped(*a, **kw):
            kw["on_frame"] = lambda _o: self.times.append(time.perf_counter())
            return self._orig(*a, **kw)

        runner.run_frames = wrapped
        return self

    def __exit__(self, *exc) -> None:
        self._runner.run_frames = self._orig

    def steady_fps(self, skip: float = 0.1) -> float | None:
        """Frames per second after the first `skip` share of frames (start-up and mesh loading excluded)."""
        n = len(self.times)
        k = max(1, int(n * skip))
        if n - k < 2 or self.times[-1] <= self.times[k - 1]:
            return None
        return (n - k) / (self.times[-1] - self.times[k - 1])


def _pair(name: str, make, n: int, workers: int) -> Row:
    run = make(n)
    with RssSampler() as rss, FrameClock() as clock:
        t = time.perf_counter()
        res = run()
        dt = time.perf_counter() - t
    done = len(res.records) + res.empty
    return Row(name, workers, done, dt, done / dt, clock.steady_fps(), rss.worker_peak(workers) / 2**20,
               len(res.failures))


def bench_label(work: Path, root: Path, labels: Path, n: int, workers: int, gl: str) -> tuple[Row, Row]:
    import chocaff.runner.driver as runner
    from chocaff.render.choc import build_config, run_choc

    def job_run(frames: int):
        out = _fresh(work / f"out-label-{workers}-{frames}")
        cfg = build_config(root, labels, out, platform=gl)
        return lambda: run_choc(cfg, list(range(1, frames + 1)), workers=workers, progress=False).result

    def floor_run(frames: int):
        out = _fresh(work / f"out-floor-{workers}-{frames}")
        names = [f"{i:06d}" for i in range(1, frames + 1)]
        return lambda: runner.run_frames(LabelFloorJob(root, out), names, out, workers=workers, progress=False)

    return _pair("label", job_run, n, workers), _pair("label floor", floor_run, n, workers)


def bench_new(work: Path, labels: Path, n: int, workers: int, gl: str) -> tuple[Row, Row] | None:
    try:
        from chocaff.render.config import RenderConfig, RunOptions
        from chocaff.render.new import run_new
    except ImportError:  # not built yet
        return None
    import chocaff.runner.driver as runner
    from chocaff.core.assets import backgrounds_dir

    def job_run(frames: int):
        out = _fresh(work / f"out-new-{workers}-{frames}")
        cfg = RenderConfig(objects=labels, frames_per_pair=max(2, frames // 200 + 1), gl=gl, limit=frames)
        return lambda: run_new(cfg, RunOptions(out=out, workers=workers, progress=False, contact_sheet=False))

    from chocaff.scene.backgrounds import read_backgrounds

    photos = [b.file for b in read_backgrounds(backgrounds_dir())]  # the bundled reader: .png and .jpg alike

    def floor_run(frames: int):
        out = _fresh(work / f"out-newfloor-{workers}-{frames}")
        names = [f"{i:06d}" for i in range(1, frames + 1)]
        return lambda: runner.run_frames(NewFloorJob(out, photos), names, out, workers=workers, progress=False)

    return _pair("new (full RGB)", job_run, n, workers), _pair("new floor", floor_run, n, workers)


def flatness(work: Path, root: Path, labels: Path, n_inputs: int, n1: int, n2: int, gl: str, path: str) -> dict:
    """RSS of one worker after n1 and after n2 frames (the job's own loop, inputs cycled)."""
    import psutil

    me = psutil.Process()
    if path == "label":
        from chocaff.render.choc import ChocFrameJob, build_config

        job = ChocFrameJob(build_config(root, labels, _fresh(work / "out-flat-label"), platform=gl))
        names = [f"{i:06d}" for i in range(1, n_inputs + 1)]
    else:
        from chocaff.render.config import RenderConfig
        from chocaff.render.inputs import resolve_inputs
        from chocaff.render.job import NewFrameJob

        cfg = RenderConfig(objects=labels, frames_per_pair=max(2, n_inputs // 200 + 1), gl=gl, limit=n_inputs)
        inp = resolve_inputs(cfg)
        job = NewFrameJob(cfg, _fresh(work / "out-flat-new"), inp)
        names = [f.index for f in inp.frames]
    job.setup()
    marks = {}
    t = time.perf_counter()
    for k in range(1, n2 + 1):
        job.process(names[(k - 1) % len(names)])
        if k in (n1, n2):
            marks[k] = me.memory_info().rss
    job.teardown()
    return {"path": path, "frames": [n1, n2], "rss_mib": [marks[n1] / 2**20, marks[n2] / 2**20],
            "growth_pct": 100.0 * (marks[n2] - marks[n1]) / marks[n1], "seconds": time.perf_counter() - t}


# --------------------------------------------------------------------------- main


def _table(rows: list[Row], floors: dict[tuple[str, int], Row]) -> str:
    head = ("| path | workers | frames | s | fps (end-to-end) | fps (steady) | floor fps (steady) | job / floor "
            "| peak RSS / worker (MiB) | failures |")
    lines = [head, "|" + "---|" * 10]
    for r in rows:
        f = floors.get((r.path, r.workers))
        fs = f.steady_fps if f and f.steady_fps else (f.fps if f else None)
        rs = r.steady_fps or r.fps
        lines.append(
            f"| {r.path} | {r.workers} | {r.frames} | {r.seconds:.1f} | {r.fps:.1f} | "
            f"{'-' if r.steady_fps is None else f'{r.steady_fps:.1f}'} | {'-' if fs is None else f'{fs:.1f}'} | "
            f"{'-' if fs is None else f'{rs / fs:.2f}'} | {r.peak_rss_mib:.0f} | {r.failures} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1920, help="frames per label-only run (default 1920)")
    ap.add_argument("--new-frames", type=int, default=240, help="frames per new-data run (default 240)")
    ap.add_argument("--workers", default="1,2", help="worker counts to compare (default 1,2)")
    ap.add_argument("--only", choices=("label", "new"), help="run one path only")
    ap.add_argument("--gl", default="auto", help="egl | osmesa | auto")
    ap.add_argument("--work", type=Path, default=Path(os.environ.get("TMPDIR", "/tmp")) / "chocaff-bench",
                    help="scratch folder (inputs are generated once and kept here)")
    ap.add_argument("--flat", nargs=2, type=int, metavar=("N1", "N2"),
                    help="memory-flatness mode: RSS of one worker after N1 and N2 frames")
    ap.add_argument("--json", type=Path, help="also write the results as JSON here")
    args = ap.parse_args(argv)

    from chocaff.core.errors import ChocaffError
    from renderers.platform import select

    gl = select(args.gl)
    work = args.work
    work.mkdir(parents=True, exist_ok=True)
    print(f"chocaff benchmark: {os.cpu_count()} cores, GL {gl}, load before: {os.getloadavg()}", flush=True)
    labels = choc_input.labelled_library(work / "labels")
    n_inputs = args.frames if not args.flat else min(args.flat[0], 960)
    root = work / "choc-root"
    t = time.perf_counter()
    choc_input.make_choc_root(root, labels, max(n_inputs, args.frames), platform=gl)
    print(f"inputs ready ({time.perf_counter() - t:.1f} s): {root}", flush=True)

    results: dict = {"load_before": os.getloadavg(), "gl": gl, "cores": os.cpu_count()}
    if args.flat:
        n1, n2 = args.flat
        paths = [args.only] if args.only else ["label", "new"]
        results["flatness"] = []
        for path in paths:
            r = flatness(work, root, labels, n_inputs if path == "label" else min(n_inputs, 240), n1, n2, gl, path)
            results["flatness"].append(r)
            print(f"{path}: RSS {r['rss_mib'][0]:.0f} MiB after {n1} frames, {r['rss_mib'][1]:.0f} MiB after {n2} "
                  f"({r['growth_pct']:+.1f}%), {n2 / r['seconds']:.1f} frames/s", flush=True)
    else:
        rows, floors = [], {}
        for w in [int(x) for x in args.workers.split(",")]:
            if args.only in (None, "label"):
                job, floor = bench_label(work, root, labels, args.frames, w, gl)
                rows.append(job)
                floors[(job.path, w)] = floor
                print(f"  {job}\n  {floor}", flush=True)
            if args.only in (None, "new"):
                try:
                    got = bench_new(work, labels, args.new_frames, w, gl)
                except (OSError, ChocaffError) as exc:  # e.g. bundled grasps or backgrounds missing
                    print(f"  new-data rendering not possible here: {exc}", flush=True)
                    got = None
                if got is None:
                    print("  new-data rendering (chocaff.render.new) skipped", flush=True)
                else:
                    rows.append(got[0])
                    floors[(got[0].path, w)] = got[1]
                    print(f"  {got[0]}\n  {got[1]}", flush=True)
        print()
        for f in floors.values():
            if f.failures:
                print(f"WARNING: {f.path} with {f.workers} worker(s) had {f.failures} failed frames: its fps is not a floor")
        print(_table(rows, floors))
        results["rows"] = [r.__dict__ for r in rows] + [f.__dict__ for f in floors.values()]
    results["load_after"] = os.getloadavg()
    print(f"\nload average (1, 5, 15 min) before: {results['load_before']}, after: {results['load_after']}")
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
