"""Judge what the CHOC / CHOC-AFF tools produced on a chocaff root (run by .ci/compat with chocaff's venv).

Checked, per tool (any failure exits 1 with one line per problem):
- convert_pose (CHOC toolkit main.py): the printed camera-from-object pose of every frame equals chocaff's
  `camera_from_object(alignment none, origin +height/2)` in millimetres (1e-3 mm).
- inspect (run_headless.py): one point per visible object pixel; NOCS x space diagonal, moved by the toolkit's
  pose, lies on the depth points with a median distance within INSPECT_MARGIN_MM of the real CHOC frame
  000251's own figure measured in the same run (1.4 mm).
- fix_nocs (run_headless.py): every visible object pixel has NOCS and keeps it after the toolkit's Otsu fix;
  nothing outside the object is removed either (chocaff's NOCS background is already 0).
- split_CHOC.py (aff-seg): every frame lands in the split chocaff put it in, with the same rgb/mask/affordance bytes.
- create_dataset_crops_CHOC.py (aff-seg): one 480x480 crop per frame; the crop window lies in the image, holds the
  object's box, starts within 1 px of chocaff's own thesis crop window (`chocaff crop --oversize box`), and its
  label equals CHOC-AFF's subtraction rule (affordance, then mask 200 -> arm) on chocaff's files.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import cv2
import numpy as np

from chocaff.choc.layout import frame_path
from chocaff.choc.poses import camera_from_object, read_annotation
from chocaff.choc.tables import read_object_table
from chocaff.dataset.reader import open_dataset
from chocaff.render.labels import subtraction_label

INSPECT_MARGIN_MM = 1.0
SPLITS = ("training", "validation", "test_background", "test_instances")
#: The CHOC toolkit README's "camera from object" pose of the real frame 000251 (CHOC-FORMAT.md section 2).
SAMPLE_POSE_MM = np.array([[0.94981703, 0.09441928, 0.29821572, -114.63542574],
                           [-0.31273974, 0.30626503, 0.89910822, 24.237169],
                           [-0.0064399, -0.9472522, 0.3204244, -1049.01205329]])


def main(work: Path) -> int:
    root = work / "root"
    ds = open_dataset(root)
    records = {r.index: r for s in ds.splits for r in ds.records(s)}
    problems: list[str] = []
    lines: list[str] = []

    # -- convert_pose
    objects = read_object_table(root)
    poses = _printed_poses((work / "convert_pose.log").read_text())
    for idx in records:
        a = read_annotation(frame_path(root, "annotations", idx))
        h = objects[a.object_id].height
        want = camera_from_object(a, alignment="none", origin_offset=(0, 0, h / 2))
        want[:3, 3] *= 1000
        got = poses.get(idx)
        if got is None or not np.allclose(got[:3], want[:3], atol=1e-3):
            problems.append(f"convert_pose {idx}: printed pose differs from chocaff's camera-from-object pose")
    lines.append(f"convert_pose: {len(poses)} frames, every printed pose equals chocaff's (1e-3 mm)")

    # -- inspect and fix_nocs
    sample = _parse_tools((work / "sample_tools.log").read_text())
    base = sample["inspect"].get("000251", (0, float("nan")))[1]
    tools = _parse_tools((work / "tools.log").read_text())
    medians = []
    for idx in records:
        mask = cv2.imread(str(frame_path(root, "mask", idx)))[:, :, 2]
        n_obj = int(((mask > 0) & (mask < 200)).sum())
        n, med = tools["inspect"].get(idx, (None, None))
        if n is None:
            problems.append(f"inspect {idx}: no result")
            continue
        medians.append(med)
        if n != n_obj:
            problems.append(f"inspect {idx}: {n} points for {n_obj} visible object pixels")
        if not med <= base + INSPECT_MARGIN_MM:
            problems.append(f"inspect {idx}: median {med:.1f} mm, real CHOC frame {base:.1f} mm (+{INSPECT_MARGIN_MM})")
        fx = tools["fix_nocs"].get(idx)
        if fx is None or not (fx["in_before"] == fx["in_after"] == fx["obj"] == n_obj and fx["out_before"] == fx["out_after"]):
            problems.append(f"fix_nocs {idx}: {fx}")
    lines.append(f"inspect: {len(medians)} frames, NOCS-vs-depth median {min(medians, default=np.nan):.1f}-"
                 f"{max(medians, default=np.nan):.1f} mm (real CHOC frame 000251: {base:.1f} mm)")
    lines.append(f"fix_nocs: {len(tools['fix_nocs'])} frames, every visible object pixel keeps its NOCS")
    if not np.isfinite(base):
        problems.append("inspect on the real CHOC frame gave no figure")
    sp = _printed_poses((work / "sample_convert_pose.log").read_text()) if (work / "sample_convert_pose.log").is_file() else {}
    # rotation exact; translation within 0.05 mm: the stand-in cup is 118.5 mm tall, CHOC's object 29 ~118.52 mm
    if "000251" not in sp or not (np.allclose(sp["000251"][:3, :3], SAMPLE_POSE_MM[:, :3], atol=1e-7)
                                  and np.allclose(sp["000251"][:3, 3], SAMPLE_POSE_MM[:, 3], atol=0.05)):
        problems.append("convert_pose on the real CHOC frame differs from the toolkit README's pose")
    else:
        lines.append("convert_pose on the real CHOC frame 000251: the toolkit README's pose")

    # -- split_CHOC.py
    n_split = 0
    for split in SPLITS:
        folder = work / "affseg" / split
        got = sorted(p.stem for p in (folder / "rgb").glob("*.png"))
        want = sorted(r.index for r in ds.records(split)) if split in ds.splits else []
        if got != want:
            problems.append(f"split_CHOC {split}: frames {got}, chocaff has {want}")
        for idx in set(got) & set(want):
            r = records[idx]
            for kind in ("rgb", "mask", "affordance"):
                if (folder / kind / f"{idx}.png").read_bytes() != (root / r.files[kind]).read_bytes():
                    problems.append(f"split_CHOC {split}/{kind}/{idx}.png differs from chocaff's file")
        n_split += len(got)
    lines.append(f"split_CHOC.py: {n_split} frames sorted into the same 4 splits as chocaff, identical files")

    # -- create_dataset_crops_CHOC.py
    ours = open_dataset(work / "chocaff_crops")
    our_windows = {r.index: r.extra.get("crop", {}).get("window_xywh") for s in ours.splits for r in ours.records(s)}
    n_crops = 0
    for idx, r in records.items():
        crop_rgb = cv2.imread(str(work / "crops" / r.split / "rgb" / f"{idx}.png"))
        crop_lab = cv2.imread(str(work / "crops" / r.split / "affordance" / f"{idx}.png"), -1)
        if crop_rgb is None or crop_lab is None or crop_lab.shape != (480, 480) or crop_rgb.shape != (480, 480, 3):
            problems.append(f"crops {idx}: missing or not 480x480")
            continue
        full = cv2.imread(str(root / r.files["rgb"]))
        hit = cv2.matchTemplate(full, crop_rgb, cv2.TM_SQDIFF)
        (x0, y0) = cv2.minMaxLoc(hit)[2]
        if not np.array_equal(full[y0:y0 + 480, x0:x0 + 480], crop_rgb):
            problems.append(f"crops {idx}: the crop is not a window of the frame (resized?)")
            continue
        aff, mask = ds.read(r, "affordance"), ds.read(r, "mask")
        rule = subtraction_label(aff, mask)[y0:y0 + 480, x0:x0 + 480]
        if not np.array_equal(crop_lab, rule):
            problems.append(f"crops {idx}: label differs from CHOC-AFF's rule on chocaff's files")
        ys, xs = np.nonzero(aff)
        if not (x0 <= xs.min() and xs.max() < x0 + 480 and y0 <= ys.min() and ys.max() < y0 + 480):
            problems.append(f"crops {idx}: window ({x0}, {y0}) does not hold the object box")
        win = our_windows.get(idx)
        if win is not None and (abs(win[0] - x0) > 1 or abs(win[1] - y0) > 1):
            problems.append(f"crops {idx}: window ({x0}, {y0}) vs chocaff crop's ({win[0]}, {win[1]})")
        n_crops += 1
    lines.append(f"create_dataset_crops_CHOC.py: {n_crops} crops of 480x480, labels = CHOC-AFF's rule, windows "
                 "within 1 px of chocaff crop's")

    for line in lines:
        print(f"compat: {line}")
    for p in problems:
        print(f"compat: FAILED: {p}", file=sys.stderr)
    if not problems:
        print(f"compat: ok ({len(records)} frames, every tool unchanged)")
    return 1 if problems else 0


def _printed_poses(text: str) -> dict[str, np.ndarray]:
    """'== NNNNNN' blocks of main.py convert_pose output -> the 4x4 'Pose between camera and object'."""
    out = {}
    for block in text.split("== ")[1:]:
        idx = block.split()[0]
        tail = block.split("Pose between camera and object:")[-1]
        nums = [float(v) for v in re.findall(r"-?\d+(?:\.\d+)?(?:e[-+]?\d+)?", tail)[:16]]
        if len(nums) == 16:
            out[idx] = np.array(nums).reshape(4, 4)
    return out


def _parse_tools(text: str) -> dict[str, dict]:
    """run_headless.py's lines -> {"inspect": {idx: (points, median)}, "fix_nocs": {idx: counts}}."""
    res: dict[str, dict] = {"inspect": {}, "fix_nocs": {}}
    for m in re.finditer(r"inspect (\d{6}): (\d+) points, red vs blue cloud median ([\d.na]+) mm", text):
        res["inspect"][m.group(1)] = (int(m.group(2)), float(m.group(3)))
    for m in re.finditer(r"fix_nocs (\d{6}): non-zero NOCS outside the visible object (\d+) -> (\d+), "
                         r"inside (\d+) -> (\d+) of (\d+)", text):
        a = [int(v) for v in m.groups()[1:]]
        res["fix_nocs"][m.group(1)] = dict(zip(("out_before", "out_after", "in_before", "in_after", "obj"), a))
    return res


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1])))
