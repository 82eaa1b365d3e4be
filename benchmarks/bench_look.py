"""How photographic the default frames are: grain, light and shadows, by the measures of issue 21.

    .venv/bin/python benchmarks/bench_look.py                                # 240 frames of the default run
    .venv/bin/python benchmarks/bench_look.py --frames 240 --src ../before --work /tmp/look-before --json b.json
    .venv/bin/python benchmarks/bench_look.py --sheet docs/look_before_after.jpg --before /tmp/look-before/full \
        --after /tmp/look-after/full                                          # the sheet only, from two runs
    .venv/bin/python benchmarks/bench_look.py --only light --backgrounds DIR    # the light alone, over another photo set

The first N planned frames of the default `chocaff render` run of the tree `--src` (default: this one) are rendered
twice into fresh folders, in this process (`--workers`): `full` (the default look) and `no-shadows` (the same run
with `--no-shadows`: every other draw is the same, each comes from its own stream). Then 24 frames (twice) over the
same backgrounds copied without their JSON (no support plane). The measures, computed here from the written files
(not by the code under test):

- grain: per frame, the median absolute high-frequency residual (grey minus a Gaussian blur of sigma 1.5 px) inside
  the rendered region (CHOC mask > 0: object and arms) eroded by 3 px, over the same in the ring 3-15 px outside it.
  Median ratio over the frames and the share within a factor 1.5; split by frames with and without a cloth/table.
- light: hand-held frames whose arm is bare skin (no sleeve, no second arm): the arm's mean linear colour divided
  by its drawn skin tone (`extra.skin.tone_srgb`), against the bare photo's mean linear colour: correlation over
  frames of the luminances, and of the red shares r / (r + g + b). Beside it, two diagnoses: the undivided arm
  luminance, and the luminance correlation with the tone's fitted share taken out (logs), since a shaded arm's
  brightness grows slower than its tone (the sheen does not scale with it). Beside them the photo set's spread in
  brightness: a correlation with the photo is only as strong as the photos differ.
- shadows (A/B): table-top frames: the mean luminance of the ring 3-15 px around the standing object, the part of it
  at or below the object's centre row (below and around), outside every rendered pixel, with shadows over without.
  A frame is shadowed when it is darker by 7% or more; the share over table-top frames. Over the photos without a
  JSON, the number of frames darkened at all (by more than 1%) must be 0.
- cost: wall seconds per frame of each run (the speed benchmark is bench_default.py).
Load averages are printed before and after. `--sheet` writes the before/after picture beside CHOC's own frame
(tests/data/choc-sample 000251): the first frames of each run, before above, after below.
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

import cv2
import numpy as np

HERE = Path(__file__).resolve().parent
CHOC_FRAME = HERE.parent / "tests" / "data" / "choc-sample" / "mixed-reality" / "rgb" / "b_000001_001000" / "000251.png"
LUMA = np.array([0.2126, 0.7152, 0.0722])
RING = (3, 15)
ERODE = 3


# --------------------------------------------------------------------------- measures (independent of chocaff)


def srgb_to_linear(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, np.float64)
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)


def residual(rgb: np.ndarray) -> np.ndarray:
    g = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY).astype(np.float32)
    return g - cv2.GaussianBlur(g, (0, 0), 1.5)


def ring(region: np.ndarray, px: tuple[int, int] = RING) -> np.ndarray:
    dist = cv2.distanceTransform((~region).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return (dist > px[0]) & (dist <= px[1])


def eroded(region: np.ndarray, px: int = ERODE) -> np.ndarray:
    return cv2.erode(region.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * px + 1,) * 2)) > 0


def grain_ratio(rgb: np.ndarray, region: np.ndarray) -> float:
    """Median |residual| inside the region eroded 3 px over the same in the ring 3-15 px outside (NaN if empty)."""
    inside, around = eroded(region), ring(region)
    if inside.sum() < 20 or around.sum() < 20:
        return float("nan")
    res = np.abs(residual(rgb))
    a = float(np.median(res[around]))
    return float(np.median(res[inside])) / a if a > 0 else float("nan")


def shadow_ring(obj: np.ndarray, rendered: np.ndarray) -> np.ndarray:
    """The ring 3-15 px around the object, at or below its centre row, outside every rendered pixel."""
    r = ring(obj) & ~rendered
    rows = np.nonzero(obj.any(axis=1))[0]
    centre = int(round(np.mean(np.nonzero(obj)[0]))) if len(rows) else 0
    r[:centre] = False
    return r


def luminance(rgb: np.ndarray, where: np.ndarray) -> float:
    return float((rgb[where].astype(np.float64) @ LUMA).mean()) if where.any() else float("nan")


# --------------------------------------------------------------------------- runs


def records(out: Path) -> list[dict]:
    rows = []
    for m in sorted(out.glob("*/manifest.jsonl")):
        rows += [json.loads(line) for line in m.read_text().splitlines() if line.strip()]
    return sorted(rows, key=lambda r: r["index"])


def render(out: Path, frames: int, workers: int, shadows: bool = True, backgrounds: Path | None = None) -> float:
    """Render the first `frames` planned frames of the default run; wall seconds."""
    from chocaff.render.config import RenderConfig, RunOptions
    from chocaff.render.new import run_new_full
    from chocaff.scene.look import Look

    if out.exists():
        shutil.rmtree(out)
    cfg = RenderConfig(limit=frames, look=Look(shadows=shadows), backgrounds=backgrounds)
    t0 = time.perf_counter()
    run_new_full(cfg, RunOptions(out=out, workers=workers, progress=False, contact_sheet=False))
    return time.perf_counter() - t0


def read(out: Path, r: dict, kind: str) -> np.ndarray:
    from chocaff.core.images import read_image

    return read_image(out / r["files"][kind], mode="rgb" if kind == "rgb" else "grey")


def grain_stats(out: Path) -> dict:
    ratios, cloth = [], []
    for r in records(out):
        q = grain_ratio(read(out, r, "rgb"), read(out, r, "mask") > 0)
        if np.isfinite(q):
            ratios.append(q)
            cloth.append("tablecloth" in r["extra"] or "table" in r["extra"])
    q, c = np.array(ratios), np.array(cloth, bool)

    def summary(x: np.ndarray) -> dict:
        if not len(x):
            return {"frames": 0}
        return {"frames": int(len(x)), "median_ratio": round(float(np.median(x)), 3),
                "within_1.5x": round(float(np.mean((x >= 1 / 1.5) & (x <= 1.5))), 3)}

    return {"all": summary(q), "with_table_or_cloth": summary(q[c]), "photo_surface": summary(q[~c])}


def photo_means(backgrounds: dict) -> dict[str, np.ndarray]:
    """Each photo's mean linear colour, by name (read once: the light measures compare against it)."""
    return {name: srgb_to_linear(b.read().reshape(-1, 3) / 255.0).mean(axis=0) for name, b in backgrounds.items()}


def light_stats(out: Path, photos: dict[str, np.ndarray]) -> dict:
    arm_l, photo_l, arm_r, photo_r, raw_l, tone_l = [], [], [], [], [], []
    for r in records(out):
        skin = r["extra"].get("skin")
        if r["grasp_id"] is None or not skin or skin.get("sleeve") or r["extra"].get("second_hand"):
            continue
        arm = eroded(read(out, r, "mask") == 200, 2)
        if arm.sum() < 100:
            continue
        rgb = read(out, r, "rgb")
        raw = srgb_to_linear(rgb[arm] / 255.0).mean(axis=0)
        lit = raw / np.maximum(srgb_to_linear(np.array(skin["tone_srgb"])), 1e-4)
        raw_l.append(float(raw @ LUMA))
        tone_l.append(float(srgb_to_linear(np.array(skin["tone_srgb"])) @ LUMA))
        photo = photos[r["background"]]
        arm_l.append(float(lit @ LUMA))
        photo_l.append(float(photo @ LUMA))
        arm_r.append(float(lit[0] / lit.sum()))
        photo_r.append(float(photo[0] / photo.sum()))
    if len(arm_l) < 3:
        return {"frames": len(arm_l)}
    return {"frames": len(arm_l), "luminance_correlation": round(float(np.corrcoef(arm_l, photo_l)[0, 1]), 3),
            "red_share_correlation": round(float(np.corrcoef(arm_r, photo_r)[0, 1]), 3),
            # diagnosis: the arm's own luminance, not divided by its tone (dark tones make the ratio noisy)
            "arm_luminance_correlation_undivided": round(float(np.corrcoef(raw_l, photo_l)[0, 1]), 3),
            # diagnosis: a shaded surface's brightness is not proportional to its albedo (the specular sheen does
            # not scale with the tone, so dark skin comes out relatively brighter): the tone's share is fitted
            # (log arm on log tone) and taken out of both sides before correlating with the photo (logs)
            "luminance_correlation_tone_partialled": round(partial_correlation(raw_l, photo_l, tone_l), 3),
            "arm_exponent_of_tone": round(float(np.polyfit(np.log(tone_l), np.log(raw_l), 1)[0]), 3)}


def partial_correlation(arm: list[float], photo: list[float], tone: list[float]) -> float:
    """Correlation of log arm and log photo luminance with log tone regressed out of each."""
    basis = np.column_stack([np.log(tone), np.ones(len(tone))])

    def residual_of(y: list[float]) -> np.ndarray:
        ly = np.log(np.asarray(y))
        return ly - basis @ np.linalg.lstsq(basis, ly, rcond=None)[0]

    return float(np.corrcoef(residual_of(arm), residual_of(photo))[0, 1])


def shadow_stats(a: Path, b: Path) -> dict:
    """A/B of table-top frames: ring luminance with shadows over without."""
    rows_b = {r["index"]: r for r in records(b)}
    ratios, plane, contact = [], 0, 0
    for r in records(a):
        if r["grasp_id"] is not None or r["index"] not in rows_b:
            continue
        mask_a, mask_b = read(a, r, "mask"), read(b, rows_b[r["index"]], "mask")
        obj = (mask_a > 0) & (mask_a != 200)
        if obj.sum() < 50:
            continue
        where = shadow_ring(obj, (mask_a > 0) | (mask_b > 0))
        la, lb = luminance(read(a, r, "rgb"), where), luminance(read(b, rows_b[r["index"]], "rgb"), where)
        if np.isfinite(la) and np.isfinite(lb) and lb > 0:
            ratios.append(la / lb)
            ps = r["extra"].get("plane_shadow")
            plane += int(bool(ps) and ps.get("pixels", 0) > 0)
            contact += int(r["extra"].get("contact_shadow") is not None)
    q = np.array(ratios)
    return {"table_top_frames": int(len(q)),
            "shadowed_7pct": round(float(np.mean(q <= 0.93)), 3) if len(q) else None,
            "darkened_1pct": int(np.sum(q < 0.99)), "median_ratio": round(float(np.median(q)), 3) if len(q) else None,
            "with_plane_shadow_record": plane, "with_contact_shadow_record": contact}


def measure(src: Path, work: Path, frames: int, workers: int, bare_frames: int, photos: Path | None = None,
            only: str | None = None) -> dict:
    """Every measure over the first `frames` frames of the default run, over `photos` (None: the bundled default
    set); `only="light"`: the default-look run and the light measure alone (the light over another photo set)."""
    from chocaff.core.assets import backgrounds_dir
    from chocaff.scene.backgrounds import read_backgrounds

    bgs = {b.name: b for b in read_backgrounds(photos if photos is not None else backgrounds_dir())}
    print(f"tree {src} (chocaff from {sys.modules['chocaff'].__file__}); load before: {os.getloadavg()}", flush=True)
    out: dict = {"src": str(src), "frames": frames, "workers": workers, "photos": str(photos or "default"),
                 "load_before": os.getloadavg()}
    runs = (("full", True),) if only == "light" else (("full", True), ("no-shadows", False))
    for name, shadows in runs:
        wall = render(work / name, frames, workers, shadows, backgrounds=photos)
        out[f"{name}_s_per_frame"] = round(wall / frames, 3)
        print(f"{name}: {wall:.0f} s ({wall / frames:.2f} s/frame)", flush=True)
    means = photo_means(bgs)
    out["light"] = light_stats(work / "full", means)
    out["photo_brightness"] = photo_brightness(means)
    if only == "light":
        out["load_after"] = os.getloadavg()
        return out
    out["grain"] = grain_stats(work / "full")
    out["shadows"] = shadow_stats(work / "full", work / "no-shadows")
    bare = work / "photos-without-json"
    if bare.exists():
        shutil.rmtree(bare)
    bare.mkdir(parents=True)
    for b in bgs.values():
        shutil.copy(b.file, bare / b.name)
    for name, shadows in (("bare-full", True), ("bare-no-shadows", False)):
        render(work / name, bare_frames, workers, shadows, backgrounds=bare)
    out["shadows_without_support_json"] = shadow_stats(work / "bare-full", work / "bare-no-shadows")
    out["load_after"] = os.getloadavg()
    return out


def photo_brightness(photos: dict[str, np.ndarray]) -> dict:
    """How far the photo set spreads in brightness (its mean linear luminances): a correlation with the photo can
    only be as strong as the photos differ, so the light measure is read beside this."""
    lum = np.array([float(mean @ LUMA) for mean in photos.values()])
    return {"photos": int(len(lum)), "sd_log_luminance": round(float(np.log(lum).std()), 3),
            "brightest_over_darkest": round(float(lum.max() / lum.min()), 2)}


# --------------------------------------------------------------------------- the sheet


def write_sheet(path: Path, before: Path, after: Path, n: int = 4, tile: tuple[int, int] = (320, 240)) -> None:
    """Before (top) / after (bottom) of the first frames of two runs (the same indices), CHOC's frame at the right."""
    from PIL import Image

    def label(img: np.ndarray, text: str) -> np.ndarray:
        img = img.copy()
        cv2.putText(img, text, (6, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(img, text, (6, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1, cv2.LINE_AA)
        return img

    def rows(out: Path) -> dict[str, dict]:
        return {r["index"]: r for r in records(out)}

    rb, ra = rows(before), rows(after)
    common = sorted(set(rb) & set(ra))
    # a spread of the run: hand-held and table-top frames alike
    picks = [common[int(i)] for i in np.linspace(0, len(common) - 1, n)] if len(common) >= n else common
    choc = cv2.resize(np.asarray(Image.open(CHOC_FRAME).convert("RGB")), tile, interpolation=cv2.INTER_AREA)
    lines = []
    for name, out, rr in (("before", before, rb), ("after", after, ra)):
        tiles = [label(cv2.resize(read(out, rr[i], "rgb"), tile, interpolation=cv2.INTER_AREA), f"{name} {i}")
                 for i in picks]
        lines.append(np.concatenate(tiles + [label(choc, "CHOC 000251 (real)")], axis=1))
    Image.fromarray(np.concatenate(lines, axis=0)).save(path, quality=90)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=240)
    ap.add_argument("--bare-frames", type=int, default=24, help="frames over the photos without JSON")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--src", type=Path, default=HERE.parent, help="the chocaff tree to measure")
    ap.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "chocaff-bench-look")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--sheet", type=Path, default=None, help="write the before/after sheet (needs --before, --after)")
    ap.add_argument("--before", type=Path, default=None)
    ap.add_argument("--after", type=Path, default=None)
    ap.add_argument("--backgrounds", type=Path, default=None,
                    help="the photo set every run renders over (default: the bundled default set)")
    ap.add_argument("--only", choices=("light",), default=None,
                    help="light: one run and the light measure alone (e.g. the light over another photo set)")
    args = ap.parse_args(argv)
    if args.sheet is not None:
        if args.before is None or args.after is None:
            ap.error("--sheet needs --before and --after (the `full` folders of two runs)")
        write_sheet(args.sheet, args.before, args.after)
        return 0
    sys.path.insert(0, str(args.src.resolve()))
    result = measure(args.src.resolve(), args.work, args.frames, args.workers, args.bare_frames,
                     args.backgrounds.resolve() if args.backgrounds else None, args.only)
    print(json.dumps(result, indent=2))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
