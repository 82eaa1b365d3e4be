"""Synthetic CHOC-format input for the benchmarks: a CHOC root (annotations, masks, rgb, depth)
and a folder of labelled USD files, at 640x480.

Objects are the 48 containers of chocaff.mesh.library (or the bundled cad_labels/ when
it holds USD files), cycled over the frames as in CHOC, so a worker meets every
object and caches every mesh. Masks are rendered with the exact label renderer:
the object with its CHOC category value (50/100/150) and, in three frames of
four, a forearm capsule holding it (200), exactly the values CHOC masks carry.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

CHOC_BACKGROUNDS = tuple(f"{i:06d}.png" for i in range(30))


def labelled_library(labels_dir: Path) -> Path:
    """A folder of labelled USD files (object id in customData) for ids 0..47."""
    from chocaff.core import assets
    try:
        bundled = assets.cad_labels_dir()
        if len(list(bundled.glob("*.usd*"))) >= 48:
            return bundled
    except FileNotFoundError:
        pass
    done = labels_dir / ".complete"
    if done.is_file():
        return labels_dir
    from chocaff.mesh import catalogue, library
    from chocaff.mesh.labelled import LabelledMesh
    from chocaff.mesh.usd_io import write_labelled_usd

    labels_dir.mkdir(parents=True, exist_ok=True)
    for spec in catalogue.SPECS:
        g = library.generate(spec.object_id)
        lm = LabelledMesh(g.mesh, g.truth_labels, spec.category, spec.object_id, spec.name, {"material": g.material})
        write_labelled_usd(labels_dir / g.file_name, lm, source_name="chocaff.mesh.library",
                           source_sha256=g.mesh_sha256(), method={"kind": "construction"})
    done.write_text("")
    return labels_dir


def _backgrounds() -> list[np.ndarray]:
    from chocaff.scene.backgrounds import bundled_backgrounds

    try:
        return [b.read() for b in bundled_backgrounds()]
    except Exception:  # noqa: BLE001 - no bundled photos: grey gradients stand in
        ramp = np.linspace(60, 200, 640, dtype=np.uint8)
        return [np.repeat(np.repeat(ramp[None, :, None], 480, 0), 3, 2)]


def _quaternion(rng: np.random.Generator) -> tuple[float, float, float, float]:
    """Upright-ish container: a random yaw, up to 35 degrees of tilt about a random axis."""
    from scipy.spatial.transform import Rotation

    yaw = Rotation.from_euler("z", rng.uniform(0, 2 * math.pi))
    axis = np.array([math.cos(a := rng.uniform(0, 2 * math.pi)), math.sin(a), 0.0])
    tilt = Rotation.from_rotvec(axis * math.radians(rng.uniform(0, 35)))
    x, y, z, w = (tilt * yaw).as_quat()
    return (float(w), float(x), float(y), float(z))


UNIQUE_FRAMES = 480


def make_choc_root(root: Path, labels_dir: Path, n_frames: int, *, seed: int = 0, platform: str = "auto") -> list[int]:
    """Write frames 1..n_frames under root/mixed-reality (skipped if already there); return the indices.

    The first UNIQUE_FRAMES (ten per object) are rendered; later frames hard-link those
    files in turn, which costs the renderer under test the same and keeps generation quick.
    """
    import trimesh

    from chocaff.core.camera import CHOC_INTRINSICS
    from chocaff.choc.layout import frame_path
    from chocaff.core.classes import MASK_HAND, MASK_VALUE_BY_CATEGORY
    from chocaff.core.images import encode_png, write_png
    from chocaff.core import atomic
    from chocaff.mesh.label_library import read_label_library
    from chocaff.choc.poses import Annotation, annotation_to_json, camera_from_object
    from chocaff.mesh.usd_io import read_labelled_usd
    from renderers.label_renderer import LabelRenderer, RenderItem
    from renderers.platform import select

    indices = list(range(1, n_frames + 1))
    marker = root / f".complete-{n_frames}-{seed}"
    if marker.is_file():
        return indices
    unique = indices[:UNIQUE_FRAMES]
    if n_frames > UNIQUE_FRAMES:
        make_choc_root(root, labels_dir, UNIQUE_FRAMES, seed=seed, platform=platform)
        for i in indices[UNIQUE_FRAMES:]:
            src = (i - 1) % UNIQUE_FRAMES + 1
            for kind in ("annotations", "mask", "rgb", "depth"):
                dst = frame_path(root, kind, i)
                if not dst.exists():
                    dst.parent.mkdir(parents=True, exist_ok=True)
                    os.link(frame_path(root, kind, src), dst)
        marker.write_text("")
        return indices
    select(platform)
    lib = read_label_library(labels_dir)
    meshes = {oid: read_labelled_usd(p) for oid, p in lib.paths.items()}
    object_ids = sorted(meshes)
    photos = _backgrounds()
    arm = trimesh.creation.capsule(height=0.32, radius=0.035, count=[16, 16])
    arm.apply_translation([0, 0, 0.16 + 0.035])  # from its base at the origin along +z
    renderer = LabelRenderer(CHOC_INTRINSICS, platform=platform)
    skin = np.array([224, 172, 140], np.uint8)
    try:
        for i in unique:
            rng = np.random.default_rng(np.random.SeedSequence([seed, i]))
            oid = object_ids[(i - 1) % len(object_ids)]
            lm = meshes[oid]
            bg = CHOC_BACKGROUNDS[((i - 1) // len(object_ids)) % len(CHOC_BACKGROUNDS)]
            hand = rng.random() < 0.75
            a = Annotation(
                background_id=bg,
                flip_box=bool(hand and lm.category == 0 and rng.random() < 0.5),
                grasp_id=int(rng.integers(0, 288)) if hand else None,
                location_xyz=(float(rng.uniform(-0.12, 0.12)), float(rng.uniform(0.45, 0.9)), float(rng.uniform(-0.12, 0.05))),
                pose_quaternion_wxyz=_quaternion(rng),
                object_id=int(oid),
                initial_rotation=float(rng.uniform(-math.pi, math.pi)) if hand else None,
            )
            cam_obj = camera_from_object(a, convention="opengl")
            items = [RenderItem(f"object:{oid}", lm, cam_obj, instance=1)]
            if hand:
                centre = cam_obj @ np.array([0, 0, float(lm.mesh.bounds[1][2]) / 2, 1.0])
                d = np.array([rng.uniform(0.3, 0.7), rng.uniform(-0.8, -0.4), 0.6])
                d /= np.linalg.norm(d)
                z = d
                x = np.cross([0.0, 1.0, 0.0], z)
                x /= np.linalg.norm(x)
                m = np.eye(4)
                m[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
                m[:3, 3] = centre[:3] + 0.02 * d
                items.append(RenderItem("arm", arm, m, class_id=3, instance=2))
            res = renderer.render(items)
            alone = renderer.render(items[:1], outputs=("labels",)).labels
            mask = np.zeros(res.labels.shape, np.uint8)
            mask[(res.labels == 1) | (res.labels == 2)] = MASK_VALUE_BY_CATEGORY[lm.category]
            mask[res.labels == 3] = MASK_HAND
            amodal = np.count_nonzero(alone)
            occl = 0.0 if amodal == 0 else 100.0 * np.count_nonzero((alone > 0) & (res.labels == 3)) / amodal
            a = Annotation(**{**a.__dict__, "occlusion_ratio": round(occl, 3)})
            rgb = photos[i % len(photos)].copy()
            obj_px = (res.labels == 1) | (res.labels == 2)
            rgb[obj_px] = (rgb[obj_px] // 3 + np.array([90, 120, 150], np.uint8)).astype(np.uint8)
            rgb[res.labels == 3] = skin
            depth = np.where(res.depth > 0, res.depth * 1000.0, 0).astype(np.uint16)
            atomic.write_text(frame_path(root, "annotations", i), json.dumps(annotation_to_json(a), indent=2))
            write_png(frame_path(root, "mask", i), mask)
            write_png(frame_path(root, "rgb", i), rgb)
            atomic.write_bytes(frame_path(root, "depth", i), encode_png(depth))
    finally:
        renderer.close()
    marker.write_text("")
    return indices
