"""BOP export: a chocaff dataset in the BOP-scenewise format of the BOP toolkit (6D object pose estimation).

Layout written (docs/bop_datasets_format.md of the BOP toolkit):

    OUT/camera.json                      fx, fy, cx, cy, width, height, depth_scale (1.0: depth PNGs are mm)
    OUT/models/obj_NNNNNN.ply            ASCII PLY with vertex normals, millimetres, origin at the bbox centre, z up
    OUT/models/models_info.json          per object: min_x/y/z, size_x/y/z, diameter (mm)
    OUT/test_targets_bop19.json          every test frame's object (BOP's target list; its mask script reads it)
    OUT/chocaff_bop.json                 obj_id -> CHOC object id, category, name; chocaff split -> BOP folder
    OUT/<split>/<scene>/scene_camera.json, scene_gt.json, scene_gt_info.json
    OUT/<split>/<scene>/rgb|depth/IIIIII.png, mask|mask_visib/IIIIII_000000.png

Mapping (why): chocaff splits become BOP split folders, `training` -> `train`, `validation` -> `val`, the two
test sets keep their names, which BOP reads as split `test` with split types `background` and `instances`.
A scene is one of CHOC's batches of 1000 frames (scene id = (frame - 1) // 1000, image id = frame number), so
folders stay as small as CHOC's and ids never collide across splits. BOP object ids start at 1 (0 is the
background id of BOP's own COCO and detection tools): obj_id = CHOC object id + 1. Only the container is an
annotated object; the arm occludes it (it is in the depth image, so the toolkit's visibility test sees it).

Masks come from chocaff's own exact renders, not from a depth test: `mask` is the amodal object
silhouette, `mask_visib` the object's visible pixels (graspable or contain in the label image).
scene_gt_info follows calc_gt_info.py's definitions and box convention (w = x_max - x_min) on those masks;
silhouettes are counted inside the image only (the toolkit renders a 3x canvas to count truncated parts:
frames of `chocaff render --max-clip 0`, the default, are never truncated).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from chocaff.core import atomic
from chocaff.core.errors import ChocaffError
from chocaff.core.vectors import vec3

#: chocaff split -> BOP split folder.
SPLIT_FOLDERS = {"training": "train", "validation": "val"}
SCENE_SIZE = 1000  # frames per scene: CHOC's batch folders
DEPTH_SCALE = 1.0  # depth PNGs hold millimetres
NEEDED = ("rgb", "depth", "amodal", "label")  # manifest file kinds the export reads
FORMAT_NOTE = "BOP-scenewise (bop_toolkit docs/bop_datasets_format.md), written by chocaff export --format bop"


def bop_folder(split: str) -> str:
    return SPLIT_FOLDERS.get(split, split)


def bop_obj_id(object_id: int) -> int:
    return int(object_id) + 1


def scene_and_image(index: str) -> tuple[int, int]:
    n = int(index)
    return (n - 1) // SCENE_SIZE, n


# --------------------------------------------------------------------------- pure helpers


def bop_bbox(mask: np.ndarray) -> list[int]:
    """BOP's 2D box of a mask: (x, y, w, h) with w = x_max - x_min (misc.calc_2d_bbox); -1s when empty."""
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return [-1, -1, -1, -1]
    return [int(xs.min()), int(ys.min()), int(xs.max() - xs.min()), int(ys.max() - ys.min())]


def gt_info(mask: np.ndarray, mask_visib: np.ndarray, depth: np.ndarray) -> dict[str, Any]:
    """One scene_gt_info entry from the full and visible silhouettes and the frame's depth (calc_gt_info.py)."""
    px_all = int(mask.sum())
    px_visib = int(mask_visib.sum())
    return {
        "bbox_obj": bop_bbox(mask) if px_visib > 0 else [-1, -1, -1, -1],
        "bbox_visib": bop_bbox(mask_visib) if px_visib > 0 else [-1, -1, -1, -1],
        "px_count_all": px_all,
        "px_count_valid": int((depth[mask] > 0).sum()),
        "px_count_visib": px_visib,
        "visib_fract": float(px_visib / px_all) if px_all > 0 else 0.0,
    }


def diameter(points: np.ndarray) -> float:
    """Largest distance between two points: found among the convex hull's vertices (exact, fast)."""
    from scipy.spatial import ConvexHull, QhullError
    from scipy.spatial.distance import pdist

    pts = np.asarray(points, dtype=np.float64)
    try:
        pts = pts[ConvexHull(pts).vertices]
    except (QhullError, ValueError):  # flat or degenerate point sets: all points
        pass
    return float(pdist(pts).max()) if len(pts) > 1 else 0.0


@dataclass(frozen=True)
class BopModel:
    """An object model in BOP's frame: millimetres, origin at the centre of its 3D bounding box."""

    obj_id: int
    object_id: int
    vertices_mm: np.ndarray  # (N,3) float64
    normals: np.ndarray  # (N,3)
    faces: np.ndarray  # (M,3) int
    centre_m: tuple[float, float, float]  # bbox centre in the chocaff object frame (metres)

    def info(self) -> dict[str, float]:
        lo, hi = self.vertices_mm.min(axis=0), self.vertices_mm.max(axis=0)
        size = hi - lo
        return {"min_x": float(lo[0]), "min_y": float(lo[1]), "min_z": float(lo[2]),
                "size_x": float(size[0]), "size_y": float(size[1]), "size_z": float(size[2]),
                "diameter": diameter(self.vertices_mm)}


def bop_model(mesh, object_id: int) -> BopModel:
    """The BOP model of a chocaff object mesh (metres, origin bottom centre): mm, bbox-centred.

    Vertices are rounded to the 8 decimals the PLY holds, so models_info describes the file exactly.
    """
    v = np.asarray(mesh.vertices, dtype=np.float64)
    centre = (v.min(axis=0) + v.max(axis=0)) / 2.0
    mm = np.round((v - centre) * 1000.0, 8)
    return BopModel(bop_obj_id(object_id), int(object_id), mm, np.asarray(mesh.vertex_normals, dtype=np.float64),
                    np.asarray(mesh.faces, dtype=np.int64), vec3(centre))


def encode_ply(model: BopModel) -> bytes:
    """ASCII PLY with vertex normals (BOP's model format), via trimesh's exporter."""
    import trimesh

    tm = trimesh.Trimesh(model.vertices_mm, model.faces, vertex_normals=model.normals, process=False)
    return trimesh.exchange.ply.export_ply(tm, encoding="ascii", vertex_normal=True)


def pose_m2c(pose: dict[str, Any], record_grasp: "int | None", object_id: int, centre_m: Sequence[float]) -> np.ndarray:
    """4x4 OpenCV camera_from_model (metres) for a manifest row's pose and the model's bbox-centre offset."""
    from chocaff.choc.poses import Annotation, camera_from_object

    a = Annotation(background_id="-", flip_box=bool(pose.get("flip_box", False)), grasp_id=record_grasp,
                   location_xyz=tuple(pose["location_xyz"]), pose_quaternion_wxyz=tuple(pose["pose_quaternion_wxyz"]),
                   object_id=int(object_id), initial_rotation=float(pose.get("alignment_angle") or 0.0))
    return camera_from_object(a, convention="opencv", alignment=pose.get("alignment", "choc"),
                              origin_offset=tuple(centre_m))


def scene_gt_entry(m2c: np.ndarray, obj_id: int) -> dict[str, Any]:
    return {"cam_R_m2c": [float(x) for x in m2c[:3, :3].reshape(-1)],
            "cam_t_m2c": [float(x) * 1000.0 for x in m2c[:3, 3]], "obj_id": int(obj_id)}


def bop_json(content: "dict[int, Any] | list[Any]") -> str:
    """BOP's own JSON layout (inout.save_json): one entry per line, keys in numeric order."""
    if isinstance(content, list):
        return "[\n" + ",\n".join("  " + json.dumps(e, sort_keys=True) for e in content) + "\n]\n"
    items = sorted(content.items(), key=lambda kv: int(kv[0]))
    return "{\n" + ",\n".join(f'  "{k}": {json.dumps(v, sort_keys=True)}' for k, v in items) + "\n}\n"


# --------------------------------------------------------------------------- the writer


def _link_or_copy(src: Path, dst: Path) -> None:
    """Hard link (same file system) else copy; atomic either way."""
    with atomic.atomic_path(dst) as tmp:
        try:
            os.link(src, tmp)
        except OSError:
            Path(tmp).write_bytes(Path(src).read_bytes())


@dataclass(frozen=True)
class _FrameJob:
    root: str
    out: str
    split_dir: str
    scene_id: int
    im_id: int
    files: dict[str, str]  # kind -> path, checked inside the dataset
    manifest: str


def _write_frame(job: _FrameJob) -> dict[str, Any]:
    """Files of one frame (rgb link, depth, masks); returns its scene_gt_info entry."""
    from chocaff.core.images import write_png
    from chocaff.dataset.reader import read_kind

    base = Path(job.out) / job.split_dir / f"{job.scene_id:06d}"
    files = {k: Path(p) for k, p in job.files.items()}  # resolved inside the dataset by export_bop
    depth = read_kind(files["depth"], "depth")
    amodal = read_kind(files["amodal"], "amodal") > 0
    label = read_kind(files["label"], "label")
    visib = (label == 1) | (label == 2)
    if depth.shape != amodal.shape or depth.shape != label.shape:
        raise ChocaffError(f"frame {job.im_id:06d}: depth, amodal and label sizes differ", job.manifest)
    name = f"{job.im_id:06d}"
    _link_or_copy(files["rgb"], base / "rgb" / f"{name}.png")
    write_png(base / "depth" / f"{name}.png", depth.astype(np.uint16))
    write_png(base / "mask" / f"{name}_000000.png", np.where(amodal, 255, 0).astype(np.uint8))
    write_png(base / "mask_visib" / f"{name}_000000.png", np.where(visib, 255, 0).astype(np.uint8))
    return gt_info(amodal, visib, depth)


def _object_library(ds, objects: "str | Path | None"):
    from chocaff.core.assets import cad_labels_dir
    from chocaff.mesh.label_library import read_label_library

    config = ds.card.get("config") or {}
    if objects is None:
        objects = config.get("objects") or cad_labels_dir()
    # files that record no id were numbered by the run: the card says how (chocaff.render.new)
    return read_label_library(objects, unnumbered_ok=True).with_ids(config.get("assigned_object_ids") or {},
                                                                   ds.root / "dataset.json")


def _intrinsics(ds, width: int, height: int):
    from chocaff.core.camera import CHOC_INTRINSICS, intrinsics_from_json

    k = (ds.card.get("config") or {}).get("intrinsics")
    if k is not None:  # the card travels with the dataset: its camera is read as strictly as a camera file
        return intrinsics_from_json(k, ds.root / "dataset.json", "the card's config.intrinsics")
    return CHOC_INTRINSICS.with_size(width, height)


def export_bop(root: "str | Path", out: "str | Path", *, splits: "Sequence[str] | None" = None,
               objects: "str | Path | None" = None, workers: int = 1, progress: bool = False) -> dict[str, Any]:
    """Write the BOP dataset for `splits` (default: all) of the chocaff dataset at `root`; returns a summary."""
    from chocaff.core.parallel import map_ordered
    from chocaff.dataset.manifest import manifest_path
    from chocaff.dataset.reader import check_same_size, open_dataset
    from chocaff.mesh.usd_io import read_labelled_usd

    from chocaff.core.paths import make_output_dir

    ds = open_dataset(root)
    out = Path(out)
    if out.resolve() == ds.root.resolve():
        raise ChocaffError("the BOP output must be a folder of its own, not the dataset root", out)
    splits = list(splits or ds.splits)
    records = [r for s in splits for r in ds.records(s)]
    if not records:
        raise ChocaffError(f"no frames in {', '.join(splits)}: nothing to export", ds.root / "dataset.json")
    for r in records:  # refuse before writing anything
        missing = [k for k in NEEDED if k not in r.files]
        if missing:
            raise ChocaffError(f"frame {r.index} has no {' or '.join(missing)} file: BOP export needs "
                               f"{', '.join(NEEDED)} (datasets made by `chocaff render`)", manifest_path(ds.root, r.split))
    paths = {(r.split, r.index): {k: ds.path(r, k) for k in NEEDED} for r in records}  # inside the dataset, or one line
    for p in paths.values():
        check_same_size(p)  # every frame's files one size (from their headers), before anything is written
    library = _object_library(ds, objects)
    library.require(sorted({r.object_id for r in records}))
    make_output_dir(out)  # and no folder linked elsewhere in it (a planted OUT/models must not be written through)

    models: dict[int, BopModel] = {}
    meta: dict[str, Any] = {"format": FORMAT_NOTE, "objects": {}, "splits": {}, "source": str(ds.root.name)}
    for oid in sorted({r.object_id for r in records}):
        lm = read_labelled_usd(library.path_for(oid))
        model = bop_model(lm.mesh, oid)
        models[oid] = model
        atomic.write_bytes(out / "models" / f"obj_{model.obj_id:06d}.ply", encode_ply(model))
        meta["objects"][str(model.obj_id)] = {"choc_object_id": oid, "category": lm.category.label, "name": lm.name,
                                              "origin_offset_m": list(model.centre_m)}
    atomic.write_text(out / "models" / "models_info.json", bop_json({m.obj_id: m.info() for m in models.values()}))

    first = records[0]
    h, w = ds.read(first, "label").shape
    k = _intrinsics(ds, w, h)
    if (k.width, k.height) != (w, h):
        raise ChocaffError(f"camera is {k.width}x{k.height} but frames are {w}x{h}", ds.root / "dataset.json")
    atomic.write_text(out / "camera.json", json.dumps({"cx": k.cx, "cy": k.cy, "depth_scale": DEPTH_SCALE, "fx": k.fx,
                                                       "fy": k.fy, "height": k.height, "width": k.width}, indent=2) + "\n")
    cam_k = [float(x) for x in k.matrix().reshape(-1)]

    jobs, targets = [], []
    scenes: dict[tuple[str, int], dict[str, dict]] = {}
    for r in records:
        folder = bop_folder(r.split)
        scene_id, im_id = scene_and_image(r.index)
        jobs.append(_FrameJob(str(ds.root), str(out), folder, scene_id, im_id,
                              {k: str(p) for k, p in paths[(r.split, r.index)].items()},
                              str(manifest_path(ds.root, r.split))))
        s = scenes.setdefault((folder, scene_id), {"gt": {}, "camera": {}, "info": {}})
        model = models[r.object_id]
        s["gt"][im_id] = [scene_gt_entry(pose_m2c(r.pose, r.grasp_id, r.object_id, model.centre_m), model.obj_id)]
        s["camera"][im_id] = {"cam_K": cam_k, "depth_scale": DEPTH_SCALE}
        if r.split.startswith("test"):
            targets.append({"im_id": im_id, "inst_count": 1, "obj_id": model.obj_id, "scene_id": scene_id})
        meta["splits"][r.split] = folder
    for job, info in zip(jobs, map_ordered(_write_frame, jobs, workers=workers, progress=progress,
                                            description="exporting BOP")):
        scenes[(job.split_dir, job.scene_id)]["info"][job.im_id] = [info]
    for (folder, scene_id), s in sorted(scenes.items()):
        base = out / folder / f"{scene_id:06d}"
        atomic.write_text(base / "scene_gt.json", bop_json(s["gt"]))
        atomic.write_text(base / "scene_camera.json", bop_json(s["camera"]))
        atomic.write_text(base / "scene_gt_info.json", bop_json(s["info"]))
    targets.sort(key=lambda t: (t["scene_id"], t["im_id"]))
    atomic.write_text(out / "test_targets_bop19.json", bop_json(targets))
    atomic.write_json(out / "chocaff_bop.json", meta)
    return {"images": len(records), "models": len(models), "scenes": len(scenes), "splits": meta["splits"]}
