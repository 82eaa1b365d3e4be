"""The files of one new frame: CHOC's encodings in the generated root, CHOC-AFF's in the split folders.

OUT/mixed-reality/{rgb,mask,depth,nocs,annotations,amodal,affordance}/<batch>/<index> in CHOC's
encodings (mask 0/50/100/150/200 visible, depth uint16 mm x3 channels, background 0; NOCS 8-bit RGB of
the object alone, CHOC's frame, background 0; amodal = the object's mask value without the hand;
affordance 0/1/2 as the CHOC-AFF release lays it out), and OUT/<split>/{rgb,mask,affordance,label,
depth,amodal}/<index>.png (hard links to the CHOC files where the bytes are the same).

Because the CHOC mask comes from the same z-buffer as the labels, CHOC-AFF's subtraction rule (object
alone, then mask == 200 -> arm) reproduces `label` exactly, so `chocaff render --choc OUT` on this root
gives the same labels. Every file goes through `chocaff.core.atomic` (temp file, then rename).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from chocaff.core import atomic
from chocaff.core.classes import MASK_HAND, MASK_VALUE_BY_CATEGORY, Category
from chocaff.render.labels import occlusion_ratio

if TYPE_CHECKING:
    from chocaff.dataset.manifest import FrameRecord
    from chocaff.render.label_pass import LabelViews
    from chocaff.scene.frame import FrameDescription

CHOC_KINDS = ("rgb", "mask", "depth", "nocs", "annotations", "amodal", "affordance")
SPLIT_KINDS = ("rgb", "mask", "affordance", "label", "depth", "amodal")


def choc_mask(instance: np.ndarray, category: Category) -> np.ndarray:
    """Visible segmentation in CHOC's values: object (instance 1) -> 50/100/150, arm (instance 2) -> 200."""
    mask = np.zeros(instance.shape, np.uint8)
    mask[instance == 1] = MASK_VALUE_BY_CATEGORY[category]
    mask[instance == 2] = MASK_HAND
    return mask


def depth_mm(depth_m: np.ndarray) -> np.ndarray:
    """Metres (0 = nothing) -> CHOC depth: uint16 millimetres, 3 identical channels."""
    mm = np.clip(np.rint(depth_m.astype(np.float64) * 1000.0), 0, 65535).astype(np.uint16)
    return np.repeat(mm[:, :, None], 3, axis=2)


def nocs_u8(nocs: np.ndarray, covered: np.ndarray) -> np.ndarray:
    """Float NOCS (H,W,3, 0..1) -> CHOC's 8-bit RGB NOCS image: round(value * 255) on the object, 0 elsewhere.

    The CHOC toolkit decodes value / 255 - 0.5 (times the space diagonal), so rounding keeps the error
    within half a step (diagonal / 510, under 0.6 mm for a 30 cm object).
    """
    out = np.zeros(nocs.shape, np.uint8)
    out[covered] = np.rint(np.clip(nocs[covered].astype(np.float64), 0.0, 1.0) * 255.0).astype(np.uint8)
    return out


def write_frame(out: Path, frame: "FrameDescription", views: "LabelViews", rgb: np.ndarray, look: dict
                ) -> tuple["FrameRecord", dict[str, str]]:
    """Write the frame's files; returns its manifest row and {path relative to OUT: sha256} of the root's files."""
    from chocaff.choc.layout import frame_path
    from chocaff.choc.poses import annotation_to_json, pose_fields
    from chocaff.core.images import encode_label_png, encode_png, sha256_bytes
    from chocaff.dataset.manifest import FrameRecord, class_pixel_counts, visible_bbox

    index, spec, category, grasp = frame.index, frame.spec, frame.category, frame.grasp
    amodal = views.amodal
    mask = choc_mask(views.instance, category)
    occ = occlusion_ratio(amodal, mask)
    a = replace(frame.annotation, occlusion_ratio=float(occ))
    amodal_img = np.where(amodal, np.uint8(MASK_VALUE_BY_CATEGORY[category]), np.uint8(0))
    shared = {"rgb": encode_png(rgb), "mask": encode_png(mask), "depth": encode_png(depth_mm(views.depth)),
              "nocs": encode_png(nocs_u8(views.nocs, amodal)), "amodal": encode_png(amodal_img),
              "affordance": encode_label_png(views.alone)}
    extra_files: dict[str, str] = {}
    choc_paths: dict[str, Path] = {}
    for kind, data in shared.items():
        p = frame_path(out, kind, index)
        atomic.write_bytes(p, data)
        choc_paths[kind] = p
        extra_files[p.relative_to(out).as_posix()] = sha256_bytes(data)
    ann_path = frame_path(out, "annotations", index)
    atomic.write_json(ann_path, annotation_to_json(a))
    extra_files[ann_path.relative_to(out).as_posix()] = sha256_bytes(ann_path.read_bytes())

    files: dict[str, str] = {}
    sha: dict[str, str] = {}
    for kind in SPLIT_KINDS:
        rel = f"{spec.split}/{kind}/{index}.png"
        if kind in shared:
            atomic.link_or_write(choc_paths[kind], shared[kind], out / rel)
            digest = extra_files[choc_paths[kind].relative_to(out).as_posix()]
        else:
            data = encode_label_png(views.labels)
            atomic.write_bytes(out / rel, data)
            digest = sha256_bytes(data)
        files[kind], sha[kind] = rel, digest
    angle = float(a.initial_rotation) if a.initial_rotation is not None else 0.0
    record = FrameRecord(
        index=index, split=spec.split, files=files, sha256=sha, object_id=int(a.object_id),
        category=category.label, grasp_id=a.grasp_id,
        hand_side=None if grasp is None else grasp.hand_side,
        grasp_type=None if grasp is None else grasp.grasp_type,
        background=a.background_id, pose={**pose_fields(a, angle), "alignment": "choc"},
        class_pixels=class_pixel_counts(views.labels), bbox_xywh=visible_bbox(views.labels),
        occlusion_ratio=round(float(occ), 6), qc_iou=None,
        extra={"source": "new", "mode": frame.plan.mode,
               "sampler": {**frame.plan.to_json(), "pose_attempts": frame.pose_attempts},
               **look,  # lighting, camera, randomisation, shadows, renderer, tablecloth, clutter, skin
               "choc_files": {k: p.relative_to(out).as_posix() for k, p in choc_paths.items()}
               | {"annotations": ann_path.relative_to(out).as_posix()}})
    return record, extra_files
