"""`chocaff check`: can this dataset be trusted?

Errors (exit non-zero): a manifest row whose files are missing, undecodable,
of the wrong size, dtype or value range, whose sha256 differs from the row, whose
label disagrees with its mask/affordance or with the row's statistics; a card
whose manifest sha256s or counts are stale; frames that break the protocol (a
frame in the wrong split, an object or background leaking into a held-out
split, one frame in two splits); a dataset whose render did not finish (the
runner's state file or the card's "completion": frames expected vs present) or
had failed frames; a file of `files.sha256` (the CHOC root a new-data run
writes under mixed-reality/) missing or changed; and files in the split folders
or the hash-listed folders that no manifest row or hash list names.

Flags (listed, not errors): frames with no visible object, no graspable pixel,
or whose object origin projects outside the image (object mostly outside).
"""

from __future__ import annotations

import os
from collections import Counter
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from chocaff.core.classes import CLASSES, MASK_HAND, MASK_VALUE_BY_CATEGORY, MASK_VALUES, OBJECT_MASK_VALUES, Category
from chocaff.dataset.reader import read_kind
from chocaff.choc.poses import project_world_points
from chocaff.core.errors import ChocaffError
from chocaff.core.images import sha256_file
from chocaff.core.parallel import map_ordered
from chocaff.core.paths import inside
from chocaff.dataset.hf import METADATA_NAME
from chocaff.dataset.manifest import (
    CARD_NAME,
    HASH_LIST,
    MANIFEST_NAME,
    FrameRecord,
    class_pixel_counts,
    incomplete_problem,
    manifest_path,
    visible_bbox,
)

#: Allowed values per label-like kind.
VALUE_RANGES: dict[str, frozenset[int]] = {
    "label": frozenset({0, 1, 2, 3}),
    "affordance": frozenset({0, 1, 2}),
    "mask": MASK_VALUES,
    "amodal": frozenset({0, *OBJECT_MASK_VALUES}),  # the object's mask value without the hand
}


@dataclass(frozen=True)
class Issue:
    """One finding, named by the file it concerns."""

    path: str
    problem: str
    frame: str | None = None  # "<split>/<index>"

    def __str__(self) -> str:
        return f"{self.path}: {self.problem}"


@dataclass
class CheckReport:
    errors: list[Issue] = field(default_factory=list)
    flagged: list[Issue] = field(default_factory=list)
    frames: dict[str, int] = field(default_factory=dict)
    class_pixels: dict[str, dict[str, int]] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.errors

    def to_json(self) -> dict[str, Any]:
        return {
            "ok": self.ok,
            "errors": [{"path": i.path, "problem": i.problem, "frame": i.frame} for i in self.errors],
            "flagged": [{"path": i.path, "problem": i.problem, "frame": i.frame} for i in self.flagged],
            "frames": self.frames,
            "class_pixels": self.class_pixels,
        }


def check_frame(root: "str | Path", r: FrameRecord, intrinsics: "dict | None" = None) -> tuple[list[Issue], list[Issue]]:
    """(errors, flags) of one manifest row: files, sizes, values, sha256s, consistency, content flags."""
    root = Path(root)
    frame = f"{r.split}/{r.index}"
    errors: list[Issue] = []
    flags: list[Issue] = []
    images: dict[str, np.ndarray] = {}
    for kind, rel in r.files.items():
        shown = str(root / rel)
        try:
            path = inside(root, rel, source=manifest_path(root, r.split), row=f"frame {r.index}, {kind}")
        except ChocaffError as exc:
            errors.append(Issue(str(exc.path), exc.problem, frame))
            continue
        if not path.is_file():
            errors.append(Issue(shown, f"{kind} file missing (frame {frame})", frame))
            continue
        want = r.sha256.get(kind)
        if want is None:
            errors.append(Issue(shown, f"no sha256 for {kind} in the manifest row", frame))
        elif sha256_file(path) != want:
            errors.append(Issue(shown, f"sha256 differs from the manifest row (file changed or swapped; frame {frame})", frame))
        try:
            img = read_kind(path, kind)
        except ChocaffError as exc:
            errors.append(Issue(shown, exc.problem, frame))
            continue
        images[kind] = img
        if kind in VALUE_RANGES:
            bad = sorted(set(np.unique(img).tolist()) - VALUE_RANGES[kind])
            if bad:
                errors.append(Issue(shown, f"{kind} values {bad[:8]} outside {sorted(VALUE_RANGES[kind])}", frame))
    if not images:
        return errors, flags
    ref_kind = "rgb" if "rgb" in images else next(iter(images))
    size = images[ref_kind].shape[:2]
    for kind, img in images.items():
        if img.shape[:2] != size:
            errors.append(Issue(str(root / r.files[kind]), f"{kind} is {img.shape[1]}x{img.shape[0]}, {ref_kind} is {size[1]}x{size[0]}", frame))
            return errors, flags
    errors += _consistency(root, r, images, frame)
    label = images.get("label")
    if label is not None:
        if not ((label == 1) | (label == 2)).any():
            flags.append(Issue(str(root / r.files["label"]), "no visible object", frame))
        elif not (label == 1).any():
            flags.append(Issue(str(root / r.files["label"]), "no graspable pixel", frame))
    outside = _origin_outside(r, size, intrinsics)
    if outside:
        flags.append(Issue(str(manifest_path(root, r.split)), f"frame {r.index}: object mostly outside the image ({outside})", frame))
    return errors, flags


def _consistency(root: Path, r: FrameRecord, images: dict[str, np.ndarray], frame: str) -> list[Issue]:
    """Label vs mask vs affordance vs the row: catches swapped or stale files even without sha256s."""
    out: list[Issue] = []
    label, mask, aff = images.get("label"), images.get("mask"), images.get("affordance")
    if label is not None:
        lp = str(root / r.files["label"])
        if mask is not None:
            mp = str(root / r.files["mask"])
            n = int(((mask == MASK_HAND) != (label == 3)).sum())
            if n:
                out.append(Issue(mp, f"mask hand pixels (200) and label arm pixels (3) disagree at {n} pixels", frame))
            try:
                want = MASK_VALUE_BY_CATEGORY[Category.parse(r.category)]
            except ValueError:
                out.append(Issue(str(manifest_path(root, r.split)), f"frame {r.index}: unknown category {r.category!r}", frame))
            else:
                other = sorted(set(np.unique(mask[(mask != 0) & (mask != MASK_HAND)]).tolist()) - {want})
                if other:
                    out.append(Issue(mp, f"mask object values {other} do not match category {r.category} ({want})", frame))
        amodal = images.get("amodal")
        if amodal is not None and aff is not None:
            n = int(((amodal > 0) != (aff > 0)).sum())
            if n:
                out.append(Issue(str(root / r.files["amodal"]), f"amodal object and affordance object disagree at {n} pixels", frame))
        if aff is not None:
            obj = (label == 1) | (label == 2)
            if (r.extra or {}).get("distractor_labels") == "affordance" and mask is not None:
                # other containers carry their own labels in `label` (render --distractor-labels affordance)
                # while affordance/ and mask/ describe the held object: compare where the mask shows it
                obj &= (mask != 0) & (mask != MASK_HAND)
            n = int((label[obj] != aff[obj]).sum())
            if n:
                out.append(Issue(lp, f"label and affordance disagree at {n} object pixels", frame))
        counts = class_pixel_counts(label)
        if {k: int(v) for k, v in r.class_pixels.items()} != counts:
            out.append(Issue(lp, f"class pixel counts {counts} differ from the manifest row {r.class_pixels}", frame))
        bbox = visible_bbox(label)
        if (list(r.bbox_xywh) if r.bbox_xywh is not None else None) != bbox:
            out.append(Issue(lp, f"object box {bbox} differs from the manifest row {r.bbox_xywh}", frame))
    return out


def _origin_outside(r: FrameRecord, size_hw, intrinsics: "dict | None") -> str | None:
    """Project the object origin (CHOC world: camera at the origin looking along +y, z up)."""
    loc = r.pose.get("location_xyz") if isinstance(r.pose, dict) else None
    if loc is None or "crop" in r.extra or len(loc) != 3:
        return None
    if intrinsics is None:
        from chocaff.core.camera import CHOC_INTRINSICS

        intrinsics = {"fx": CHOC_INTRINSICS.fx, "fy": CHOC_INTRINSICS.fy, "cx": CHOC_INTRINSICS.cx,
                      "cy": CHOC_INTRINSICS.cy, "width": CHOC_INTRINSICS.width, "height": CHOC_INTRINSICS.height}
    h, w = size_hw
    if (int(intrinsics.get("width", w)), int(intrinsics.get("height", h))) != (w, h):
        return None  # the camera does not describe these pixels (resized data): cannot tell
    if float(loc[1]) <= 0:
        return "object behind the camera"
    k = np.array([[intrinsics["fx"], 0, intrinsics["cx"]], [0, intrinsics["fy"], intrinsics["cy"]], [0, 0, 1.0]])
    u, v = project_world_points(np.array([loc], dtype=np.float64), k)[0]
    if 0 <= u < w and 0 <= v < h:
        return None
    return f"origin projects to ({u:.0f}, {v:.0f})"


def _intrinsics_from_card(root: Path, card: dict) -> dict | None:
    """The camera the card records (strictly typed: ChocaffError naming the card), None when it records none."""
    from chocaff.core.camera import intrinsics_from_json

    cfg = card.get("config") or {}
    for key in ("intrinsics", "camera"):
        c = cfg.get(key) if isinstance(cfg, dict) else None
        if isinstance(c, dict) and all(k in c for k in ("fx", "fy", "cx", "cy")):
            size = {"width": 1, "height": 1} if not all(k in c for k in ("width", "height")) else {}
            intrinsics_from_json({**c, **size}, root / CARD_NAME, f"the card's config.{key}")
            return c
    return None


def _check_protocol(root: Path, card: dict, records: list[FrameRecord], report: CheckReport) -> None:
    from chocaff.dataset.protocol import parse_protocol

    card_path = str(root / "dataset.json")
    by_index: dict[str, list[str]] = {}
    for r in records:
        by_index.setdefault(r.index, []).append(r.split)
    for idx, splits in sorted(by_index.items()):
        if len(splits) > 1:
            report.errors.append(Issue(card_path, f"frame {idx} is in several splits: {', '.join(splits)}", None))
    proto_json = card.get("protocol")
    if not isinstance(proto_json, dict) or not isinstance(proto_json.get("source"), dict):
        return
    try:
        proto = parse_protocol(proto_json["source"], Path(proto_json.get("file") or "protocol"))
    except ChocaffError as exc:
        report.errors.append(Issue(card_path, f"the card's protocol does not parse: {exc.problem}"))
        return
    # hold-out rules on what the splits really hold
    objects: dict[str, set[int]] = {}
    bgs: dict[str, set[str]] = {}
    for r in records:
        objects.setdefault(r.split, set()).add(int(r.object_id))
        bgs.setdefault(r.split, set()).add(r.background)
    # a held-out split holds what it has plus what the protocol reserves for it
    cats = {int(r.object_id): r.category for r in records}
    all_bgs = {r.background for r in records}
    held_obj = {s: set(objects.get(s, set())) for s in proto.splits}
    held_bg = {s: set(bgs.get(s, set())) for s in proto.splits}
    for rule in proto.rules:
        try:
            if rule.role == "test_instances" and rule.objects.kind != "rest":
                held_obj[rule.name] |= {o for o, c in cats.items() if proto._selects(rule.objects, "objects", o, Category.parse(c))}
            if rule.role == "test_background" and rule.backgrounds.kind != "rest":
                held_bg[rule.name] |= {b for b in all_bgs if proto._selects(rule.backgrounds, "backgrounds", b, None)}
        except (ChocaffError, ValueError):
            pass  # an unresolvable selector: the per-frame assignment below reports it
    try:
        proto._check_holdout(held_obj, held_bg)
    except ChocaffError as exc:
        report.errors.append(Issue(card_path, exc.problem))
    wrong: list[str] = []
    for r in records:
        try:
            want = proto.assign(r.object_id, r.background, r.category)
        except ChocaffError as exc:
            wrong.append(f"{r.split}/{r.index}: {exc.problem}")
            continue
        if want != r.split:
            wrong.append(f"{r.split}/{r.index} (object {r.object_id}, {r.background}) belongs in {want or 'no split (dropped)'}")
    for split in sorted({w.split("/")[0] for w in wrong}):
        rows = [w for w in wrong if w.startswith(split + "/")]
        shown = "; ".join(rows[:5]) + (f" ... ({len(rows)} in all)" if len(rows) > 5 else "")
        report.errors.append(Issue(str(manifest_path(root, split)), f"{len(rows)} frames break protocol {proto.name}: {shown}"))


def check_dataset(root: "str | Path", *, workers: int = 1, progress: bool = False) -> CheckReport:
    """Check a dataset end to end; never raises for dataset problems, it reports them."""
    from chocaff.dataset.manifest import read_dataset_card, read_manifest

    root = Path(root)
    report = CheckReport()
    try:
        card = read_dataset_card(root)
    except ChocaffError as exc:
        report.errors.append(Issue(str(exc.path), exc.problem))
        return report
    records: list[FrameRecord] = []
    for split in card["splits"]:
        mp = manifest_path(root, split)
        try:
            rows = read_manifest(mp)
        except ChocaffError as exc:
            report.errors.append(Issue(str(exc.path), exc.problem))
            continue
        want_sha = (card.get("sha256") or {}).get(f"{split}/{MANIFEST_NAME}")
        if want_sha is None:
            report.errors.append(Issue(str(mp), "no sha256 for this manifest in the card"))
        elif sha256_file(mp) != want_sha:
            report.errors.append(Issue(str(mp), "sha256 differs from the dataset card (manifest edited after the card was written)"))
        count = (card.get("counts") or {}).get(split)
        if count is not None and count != len(rows):
            report.errors.append(Issue(str(mp), f"{len(rows)} rows, the card says {count}"))
        for r in rows:
            if r.split != split:
                report.errors.append(Issue(str(mp), f"frame {r.index} says split {r.split!r}", f"{split}/{r.index}"))
        dup = sorted(k for k, v in Counter(r.index for r in rows).items() if v > 1)
        if dup:
            report.errors.append(Issue(str(mp), f"frame indices repeated: {', '.join(dup[:10])}"))
        records += rows
        report.frames[split] = len(rows)
        report.class_pixels[split] = {c.name: 0 for c in CLASSES}
        for r in rows:
            for k, v in r.class_pixels.items():
                report.class_pixels[split][k] = report.class_pixels[split].get(k, 0) + int(v)
    _check_protocol(root, card, records, report)
    problem = incomplete_problem(root, card)
    if problem:
        report.errors.append(Issue(str(root / CARD_NAME), problem))
    _check_hash_list(root, card, report, workers=workers, progress=progress)
    _check_extra_files(root, card, records, report)

    try:
        intr = _intrinsics_from_card(root, card)
    except ChocaffError as exc:
        report.errors.append(Issue(str(exc.path), exc.problem))
        intr = None

    check = partial(check_frame, root, intrinsics=intr)
    for errs, flags in map_ordered(check, records, workers=workers, progress=progress, description="checking",
                                   chunksize=32, min_parallel=64):
        report.errors += errs
        report.flagged += flags
    return report


def _hash_one(root: Path, item: tuple[str, str]) -> "Issue | None":
    digest, rel = item
    try:
        path = inside(root, rel, source=root / HASH_LIST)
    except ChocaffError as exc:
        return Issue(str(exc.path), exc.problem)
    if not path.is_file():
        return Issue(str(path), f"file missing (listed in {HASH_LIST})")
    if sha256_file(path) != digest:
        return Issue(str(path), f"sha256 differs from {HASH_LIST} (file changed, truncated or swapped)")
    return None


def _read_hash_list(root: Path) -> list[tuple[str, str]]:
    """(sha256, relative path) rows of OUT/files.sha256 (`sha256sum` format); ChocaffError on a bad line."""
    rows = []
    path = root / HASH_LIST
    for n, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
        digest, sep, rel = line.partition("  ")
        if not sep or len(digest) != 64 or any(c not in "0123456789abcdef" for c in digest) or not rel:
            raise ChocaffError(f"line {n}: expected '<sha256>  <path>'", path)
        rows.append((digest, rel))
    return rows


def _check_hash_list(root: Path, card: dict, report: CheckReport, *, workers: int, progress: bool) -> None:
    """The files a run wrote beside the splits (a new-data run's CHOC root, mixed-reality/) against their
    sha256: the list is in the card's chain (its own sha256 is in the card), each file is hashed."""
    want = (card.get("sha256") or {}).get(HASH_LIST)
    path = root / HASH_LIST
    if want is None:
        if path.is_file():
            report.errors.append(Issue(str(path), "not in the dataset card's sha256 list (written after the card?)"))
        return
    if not path.is_file():
        report.errors.append(Issue(str(path), "missing (the dataset card lists it)"))
        return
    if sha256_file(path) != want:
        report.errors.append(Issue(str(path), "sha256 differs from the dataset card (edited after the card was written)"))
        return
    try:
        rows = _read_hash_list(root)
    except ChocaffError as exc:
        report.errors.append(Issue(str(exc.path), exc.problem))
        return
    for issue in map_ordered(partial(_hash_one, root), rows, workers=workers, progress=progress,
                             description="checking mixed-reality", chunksize=64, min_parallel=256):
        if issue is not None:
            report.errors.append(issue)


#: Files the dataset tools write at the top of each split folder, beside the frames' own (manifest, HF metadata).
SPLIT_FILES = (MANIFEST_NAME, METADATA_NAME)


def _check_extra_files(root: Path, card: dict, records: list[FrameRecord], report: CheckReport) -> None:
    """Files in the split folders, or beside them in the folders the hash list covers, that nothing lists."""
    listed = {str(root / rel) for r in records for rel in r.files.values()}
    split_folders = frozenset(root / s for s in card["splits"])
    folders = set(split_folders)
    if (root / HASH_LIST).is_file():
        with_hashes = []
        try:
            with_hashes = _read_hash_list(root)
        except ChocaffError:
            pass  # reported by _check_hash_list
        listed |= {str(root / rel) for _, rel in with_hashes}
        folders |= {root / PurePosixPath(rel).parts[0] for _, rel in with_hashes if len(PurePosixPath(rel).parts) > 1}
    extra: list[str] = []
    for folder in sorted(folders):
        if not folder.is_dir() or folder.is_symlink():
            continue
        for dirpath, dirs, files in os.walk(folder):
            dirs.sort()
            for name in sorted(files):
                p = os.path.join(dirpath, name)
                if p not in listed and not (name in SPLIT_FILES and Path(dirpath) in split_folders):
                    extra.append(p)
    for p in extra[:20]:
        report.errors.append(Issue(p, "extra file: no manifest row or hash list names it"))
    if len(extra) > 20:
        report.errors.append(Issue(str(root), f"{len(extra) - 20} more extra files not named by any manifest or hash list"))


def print_report(report: CheckReport, *, console=None, max_lines: int = 50) -> None:
    """Class-distribution table per split, then flagged frames, then errors (rich)."""
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    console = console or Console()
    table = Table(title="class distribution (pixels)")
    table.add_column("split")
    table.add_column("frames", justify="right")
    for c in CLASSES:
        table.add_column(c.name, justify="right")
    for split, counts in report.class_pixels.items():
        total = max(sum(counts.values()), 1)
        table.add_row(split, str(report.frames.get(split, 0)),
                      *[f"{100.0 * counts.get(c.name, 0) / total:.2f}%" for c in CLASSES])
    console.print(table)
    if report.flagged:
        kinds = Counter(i.problem.split(" (")[0].split(": ", 1)[-1] for i in report.flagged)
        console.print(f"[yellow]{len(report.flagged)} frames flagged[/yellow]: " + ", ".join(f"{v} {k}" for k, v in sorted(kinds.items())))
        for i in report.flagged[:max_lines]:
            console.print(f"  [yellow]flag[/yellow] {escape(str(i))}", soft_wrap=True, highlight=False)
    if report.errors:
        console.print(f"[red]{len(report.errors)} errors[/red]")
        for i in report.errors[:max_lines]:
            console.print(f"  [red]error[/red] {escape(str(i))}", soft_wrap=True, highlight=False)
        if len(report.errors) > max_lines:
            console.print(f"  ... and {len(report.errors) - max_lines} more (use --json for all)")
    else:
        console.print("[green]ok[/green]: no errors")
