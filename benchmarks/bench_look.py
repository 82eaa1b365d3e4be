"""Realistic light, shadows and camera (chocaff.scene.look) against the flat path, in one run.

    .venv/bin/python benchmarks/bench_look.py                   # 96 frames of the default run, both looks
    .venv/bin/python benchmarks/bench_look.py --frames 48 --json look.json
    .venv/bin/python benchmarks/bench_look.py --frames 24 --sheet docs/look_before_after.png

For each look -- `flat` (key + fill + ambient, no plane shadow, no camera effects: the raster path
before environments) and `full` (environment light, shadows, camera effects: the default) -- the first N
planned frames of the default `chocaff render` run are rendered into a fresh folder, one worker,
in this process, after a 2-frame warm-up run (imports, shader compilation) that neither is charged for. Reported:
- throughput: frames/s end to end (worker start-up and mesh loading included), full / flat ratio;
- memory: peak RSS (psutil, every 50 ms) of each look's run;
- compositing statistics, from the written frames and the photos:
  * brightness / colour tracking: over the frames, the correlation between the mean luminance of
    the object's visible pixels and the photo's mean luminance, and between their chromaticities
    (r / (r + g + b), b / (r + g + b));
  * shadows: share of frames with a plane shadow (> 50 px) among backgrounds whose JSON gives a
    support plane, and among a copy of the same photos without JSON (must be 0);
  * noise: residual (grey minus 1.5 px Gaussian blur) std inside the rendered object+arm (less a
    2 px border) over the photo's ring 4..24 px around it: median over frames and share within a
    factor 1.5 (CHOC's own frames: within 1.2x).
The machine's load averages are printed before and after: compare only under similar load.
`--sheet PNG` also writes the before/after sheet: the same frames (same poses: the sampler draws come
first) flat above, full below, CHOC's own frame (tests/data/choc-sample) at the end of both rows.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))

from bench_render import RssSampler


def _run(out: Path, look, frames: int, backgrounds: Path | None = None):
    from chocaff.render.new import NewDataConfig, run_new_full

    if out.exists():
        shutil.rmtree(out)
    cfg = NewDataConfig(out=out, limit=frames, workers=1, progress=False, contact_sheet=False, look=look,
                        backgrounds=backgrounds)
    with RssSampler() as sampler:
        t0 = time.perf_counter()
        run = run_new_full(cfg)
        wall = time.perf_counter() - t0
    return run, wall, max(sampler.peak.values()) / 2**20


def _records(out: Path) -> list[dict]:
    rows = []
    for m in sorted(out.glob("*/manifest.jsonl")):
        rows += [json.loads(line) for line in m.read_text().splitlines() if line.strip()]
    return sorted(rows, key=lambda r: r["index"])


def statistics(out: Path, backgrounds: dict) -> dict:
    """The compositing statistics of one output folder (see the module docstring)."""

    from chocaff.core.images import read_image
    from chocaff.scene.camera_effects import interior, residual_std, ring

    obj_l, photo_l, obj_c, photo_c, ratios = [], [], [], [], []
    shadows = {"with_plane": [0, 0]}
    for r in _records(out):
        rgb = read_image(out / r["files"]["rgb"], mode="rgb")
        mask = read_image(out / r["files"]["mask"], mode="grey")
        photo = backgrounds[r["background"]].read()
        obj = (mask > 0) & (mask != 200)
        rendered = mask > 0
        if obj.sum() < 50:
            continue
        lum = lambda x: x.astype(np.float64) @ np.array([0.299, 0.587, 0.114])
        obj_l.append(float(lum(rgb[obj]).mean()))
        photo_l.append(float(lum(photo.reshape(-1, 3)).mean()))
        s_obj = rgb[obj].astype(np.float64).sum(axis=0)
        s_ph = photo.reshape(-1, 3).astype(np.float64).sum(axis=0)
        obj_c.append(s_obj / s_obj.sum())
        photo_c.append(s_ph / s_ph.sum())
        inside, around = residual_std(rgb, interior(rendered)), residual_std(rgb, ring(rendered))
        if np.isfinite(inside) and np.isfinite(around) and around > 0:
            ratios.append(inside / around)
        ps = r["extra"].get("plane_shadow")
        shadows["with_plane"][1] += 1
        shadows["with_plane"][0] += int(bool(ps) and ps.get("pixels", 0) > 50)
    oc, pc = np.array(obj_c), np.array(photo_c)
    ratios = np.array(ratios)
    return {
        "frames": len(obj_l),
        "luminance_correlation": round(float(np.corrcoef(obj_l, photo_l)[0, 1]), 3),
        "chromaticity_correlation_r": round(float(np.corrcoef(oc[:, 0], pc[:, 0])[0, 1]), 3),
        "chromaticity_correlation_b": round(float(np.corrcoef(oc[:, 2], pc[:, 2])[0, 1]), 3),
        "noise_ratio_median": round(float(np.median(ratios)), 3),
        "noise_ratio_within_1.5x": round(float(np.mean((ratios > 1 / 1.5) & (ratios < 1.5))), 3),
        "plane_shadow_frames": shadows["with_plane"],
    }


def write_sheet(path: Path, flat: Path, full: Path, n: int = 5, tile: tuple[int, int] = (256, 192)) -> None:
    """Before (flat, top) / after (full, bottom) of the first `n` frames of each, CHOC's frame at the right."""
    import cv2

    from chocaff.core import atomic
    from chocaff.core.images import encode_png, read_image

    def tiles(out: Path) -> list[np.ndarray]:
        rows = [r for r in _records(out)][:n]
        return [cv2.resize(read_image(out / r["files"]["rgb"], mode="rgb"), tile, interpolation=cv2.INTER_AREA)
                for r in rows]

    choc = HERE.parent / "tests" / "data" / "choc-sample" / "mixed-reality" / "rgb" / "b_000001_001000" / "000251.png"
    c = cv2.resize(read_image(choc, mode="rgb"), tile, interpolation=cv2.INTER_AREA)

    def label(img: np.ndarray, text: str) -> np.ndarray:
        img = img.copy()
        cv2.putText(img, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(img, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
        return img

    before = [label(t, "before (flat)") for t in tiles(flat)] + [label(c, "CHOC (real)")]
    after = [label(t, "after (environment)") for t in tiles(full)] + [label(c, "CHOC (real)")]
    atomic.write_bytes(path, encode_png(np.concatenate([np.concatenate(before, 1), np.concatenate(after, 1)], 0)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=96)
    ap.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "chocaff-bench-look")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--sheet", type=Path, default=None, help="also write the before/after sheet PNG here")
    args = ap.parse_args(argv)

    from chocaff.core.assets import backgrounds_dir
    from chocaff.scene.backgrounds import read_backgrounds
    from chocaff.scene.look import Look

    bgs = {b.name: b for b in read_backgrounds(backgrounds_dir())}
    bare = args.work / "photos-without-json"  # the same photos, no support plane: no plane shadow allowed
    if bare.exists():
        shutil.rmtree(bare)
    bare.mkdir(parents=True)
    for b in bgs.values():
        shutil.copy(b.file, bare / b.name)
    print(f"load before: {os.getloadavg()}")
    _run(args.work / "warm-up", Look(), 2)  # imports, shader compilation: paid once, by neither look
    results = {}
    for name, look in (("flat", Look.flat()), ("full", Look())):
        run, wall, peak = _run(args.work / name, look, args.frames)
        stats = statistics(args.work / name, bgs)
        results[name] = {"wall_s": round(wall, 2), "fps": round(args.frames / wall, 3), "peak_rss_mib": round(peak, 1),
                         **stats}
        print(name, json.dumps(results[name]))
    n_bare = max(8, args.frames // 6)
    _run(args.work / "full-no-json", Look(), n_bare, backgrounds=bare)
    bare_rows = _records(args.work / "full-no-json")
    results["full_without_support_json"] = {
        "frames": len(bare_rows),
        "plane_shadow_frames": sum(1 for r in bare_rows if r["extra"].get("plane_shadow"))}
    results["throughput_ratio_full_over_flat"] = round(results["full"]["fps"] / results["flat"]["fps"], 3)
    print("without support JSON", json.dumps(results["full_without_support_json"]))
    print(f"full / flat throughput: {results['throughput_ratio_full_over_flat']}")
    print(f"load after: {os.getloadavg()}")
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    if args.sheet:
        write_sheet(args.sheet, args.work / "flat", args.work / "full")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
