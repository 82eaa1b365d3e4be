"""One CHOC frame -> its CHOC-AFF outputs (affordance, label, rgb/mask copies, QC record).

Per frame (CHOC-FORMAT.md section 3): read the annotation and CHOC's mask, place
the labelled object with the annotated pose (chocaff.choc.poses), render it *alone*
with its per-face labels (0 background, 1 graspable, 2 contain: the released
`affordance` image), then every pixel CHOC marks as hand (mask == 200) becomes
arm (3) in `label`, the training target.

Quality control: the rendered *visible* object (affordance > 0 and not hand)
is compared with CHOC's own object pixels (mask 50/100/150). A wrong mesh or a
wrong pose convention shows up as a low IoU, so every frame records its IoU
and the run report lists the frames below the threshold.

Bad input is a ChocaffError naming the file; the runner turns it into one line
of failures.jsonl and goes on.
"""

from __future__ import annotations

import hashlib
import json
import struct
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import cv2
import numpy as np

from chocaff.core import atomic
from chocaff.core.camera import CHOC_INTRINSICS, Intrinsics
from chocaff.choc.layout import frame_path, index_name
from chocaff.choc.tables import Grasp
from chocaff.core.classes import MASK_HAND, MASK_VALUES, OBJECT_MASK_VALUES, Affordance
from chocaff.core.errors import ChocaffError
from chocaff.render import defaults
from chocaff.render.keys import mesh_key
from chocaff.render.labels import occlusion_ratio
from chocaff.core.images import read_image, sha256_bytes, write_label_png
from chocaff.core.limits import check_image_size
from chocaff.dataset.manifest import FrameRecord
from chocaff.choc.poses import (
    AlignmentConvention,
    alignment_angle,
    camera_from_object,
    pose_fields,
    read_annotation,
)

if TYPE_CHECKING:
    from chocaff.dataset.protocol import Protocol
    from chocaff.runner.records import RunResult
    from renderers.label_renderer import LabelRenderer

FILE_MODES = ("link", "copy", "none")
DEFAULT_QC_THRESHOLD = defaults.QC_THRESHOLD

_MASK_OK = np.zeros(256, dtype=bool)
_MASK_OK[list(MASK_VALUES)] = True
_MASK_OBJECT = np.zeros(256, dtype=bool)
_MASK_OBJECT[list(OBJECT_MASK_VALUES)] = True
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_END = b"IEND\xaeB`\x82"


@dataclass(frozen=True)
class ChocRenderConfig:
    """Everything a worker needs; built in the driver, pickled to every worker."""

    choc_root: Path
    out: Path
    labels: Mapping[int, Path]  # CHOC object id -> labelled USD
    protocol: Protocol
    intrinsics: Intrinsics = CHOC_INTRINSICS
    platform: str = defaults.GL_PLATFORM
    alignment: str = AlignmentConvention.CHOC.value
    files: str = "link"  # rgb/ and mask/ into the split folders: link | copy | none
    qc_threshold: float = DEFAULT_QC_THRESHOLD
    grasps: Mapping[int, Grasp] | None = None  # the CHOC root's grasp table, if it has one
    angles: Mapping[int, float] | None = None  # alignment angles (chocaff.choc.tables); None: CHOC's own
    tables: Mapping[str, str] = field(default_factory=dict)  # which file each CHOC table came from
    label_sha256: Mapping[int, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.files not in FILE_MODES:
            raise ChocaffError(f"unknown file mode {self.files!r} (expected {', '.join(FILE_MODES)})")
        AlignmentConvention.parse(self.alignment)
        if not 0.0 <= float(self.qc_threshold) <= 1.0:
            raise ChocaffError(f"--qc-threshold must be within 0..1, got {self.qc_threshold}")

    def to_json(self) -> dict[str, Any]:
        """The run configuration as recorded in the dataset card (and the resume fingerprint)."""
        return {
            "choc_root": str(self.choc_root),
            "labels": {str(k): str(v) for k, v in sorted(self.labels.items())},
            "label_sha256": {str(k): v for k, v in sorted(self.label_sha256.items())},
            "protocol": getattr(self.protocol, "name", str(self.protocol)),
            "intrinsics": asdict(self.intrinsics),
            "alignment": AlignmentConvention.parse(self.alignment).value,
            "files": self.files,
            "qc_threshold": float(self.qc_threshold),
            "grasp_table": self.grasps is not None,
            "tables": dict(sorted(self.tables.items())),
        }


# --------------------------------------------------------------------------- pure helpers


def mask_histogram(mask: np.ndarray) -> np.ndarray:
    """(256,) int64 pixel counts per mask value (OpenCV's histogram: ~20x faster than np.bincount)."""
    return cv2.calcHist([mask], [0], None, [256], [0, 256]).ravel().astype(np.int64)


def check_mask(mask: np.ndarray, path: Path) -> np.ndarray:
    """The mask's 256-bin histogram; raises when it holds values other than 0/50/100/150/200."""
    hist = mask_histogram(mask)
    bad = np.flatnonzero((hist > 0) & ~_MASK_OK)
    if bad.size:
        shown = ", ".join(str(v) for v in bad[:8]) + (" ..." if bad.size > 8 else "")
        raise ChocaffError(f"mask has unexpected values {shown} (expected 0, 50, 100, 150, 200)", path)
    return hist


def qc_iou(affordance: np.ndarray, mask: np.ndarray) -> float | None:
    """IoU of the rendered visible object (affordance > 0, not hand) vs CHOC's object pixels; None if both empty."""
    visible = (affordance > 0) & (mask != MASK_HAND)
    choc = _MASK_OBJECT[mask]
    union = int(np.count_nonzero(visible | choc))
    if union == 0:
        return None
    return int(np.count_nonzero(visible & choc)) / union


def rendered_occlusion(affordance: np.ndarray, mask: np.ndarray) -> float:
    """Percent of the rendered (amodal) object covered by CHOC's hand pixels."""
    return occlusion_ratio(affordance, mask)


# Fast path: every per-frame statistic from one joint code per pixel,
#   code = 3 * m + a,  m = 0 background / 1 CHOC object / 2 hand (from the mask), a = affordance 0/1/2,
# so one 9-bin histogram gives class counts, IoU and occlusion, and lookup tables give the
# label image and the visible-object mask without further passes over the image.
_MASK_CODE = np.zeros(256, dtype=np.uint8)
_MASK_CODE[list(OBJECT_MASK_VALUES)] = 1
_MASK_CODE[MASK_HAND] = 2
_CODE_LABEL = np.zeros(256, dtype=np.uint8)
_CODE_VISIBLE = np.zeros(256, dtype=np.uint8)
for _m in range(3):
    for _a in range(3):
        _CODE_LABEL[3 * _m + _a] = int(Affordance.ARM) if _m == 2 else _a
        _CODE_VISIBLE[3 * _m + _a] = 255 if (_m != 2 and _a > 0) else 0


@dataclass(frozen=True)
class FrameStats:
    label: np.ndarray  # (H,W) uint8 0..3
    class_pixels: dict[str, int]
    bbox_xywh: list[int] | None  # visible object (graspable | contain)
    qc_iou: float | None
    occlusion: float  # percent of the rendered object under CHOC's hand pixels


def frame_stats(affordance: np.ndarray, mask: np.ndarray) -> FrameStats:
    """label = affordance with arm (3) where mask == 200, plus the QC numbers, in a few fast passes.

    Equivalent to subtraction_label / class_pixel_counts / visible_bbox / qc_iou / rendered_occlusion
    (a test checks it), several times faster at 640x480.
    """
    if affordance.dtype != np.uint8 or mask.dtype != np.uint8 or affordance.shape != mask.shape:
        raise ValueError("affordance and mask must be uint8 images of the same size")
    code = cv2.LUT(mask, _MASK_CODE)
    code *= 3
    code += affordance
    n = cv2.calcHist([code], [0], None, [9], [0, 9]).ravel().astype(np.int64).reshape(3, 3)  # n[m, a]
    label = cv2.LUT(code, _CODE_LABEL)
    pixels = {"background": int(n[0, 0] + n[1, 0]), "graspable": int(n[0, 1] + n[1, 1]),
              "contain": int(n[0, 2] + n[1, 2]), "arm": int(n[2].sum())}
    visible = pixels["graspable"] + pixels["contain"]
    bbox = None
    if visible:
        x, y, w, h = cv2.boundingRect(cv2.LUT(code, _CODE_VISIBLE))
        bbox = [int(x), int(y), int(w), int(h)]
    inter = int(n[1, 1] + n[1, 2])
    union = visible + int(n[1].sum()) - inter
    amodal = int(n[:, 1:].sum())
    return FrameStats(
        label=label,
        class_pixels=pixels,
        bbox_xywh=bbox,
        qc_iou=None if union == 0 else inter / union,
        occlusion=0.0 if amodal == 0 else 100.0 * int(n[2, 1:].sum()) / amodal,
    )


def check_png_file(data: bytes, path: Path, size_wh: tuple[int, int]) -> None:
    """Cheap structural check of a PNG we copy without decoding: signature, size, complete."""
    if len(data) < 33 or not data.startswith(_PNG_SIGNATURE) or data[12:16] != b"IHDR":
        raise ChocaffError("not a PNG file (corrupt?)", path)
    w, h = struct.unpack(">II", data[16:24])
    if (w, h) != tuple(size_wh):
        raise ChocaffError(f"wrong image size {w}x{h}, expected {size_wh[0]}x{size_wh[1]}", path)
    if not data.endswith(_PNG_END):
        raise ChocaffError("truncated PNG (no IEND chunk)", path)


def _place_file(src: Path, data: bytes, dst: Path, mode: str) -> None:
    """Hard-link (falling back to a copy across file systems) or copy, atomically."""
    if mode == "link":
        atomic.link_or_write(src, data, dst)
    else:
        atomic.write_bytes(dst, data)


# --------------------------------------------------------------------------- the job


class ChocFrameJob:
    """The runner's FrameJob for `render --choc`: picklable, one renderer per worker."""

    def __init__(self, config: ChocRenderConfig) -> None:
        self.config = config
        self._renderer: LabelRenderer | None = None
        self._meshes: dict[int, Any] = {}
        self._keys: dict[int, str] = {}  # GPU cache key of each loaded mesh (chocaff.render.keys)

    def __getstate__(self) -> dict[str, Any]:
        return {"config": self.config}

    def __setstate__(self, state: dict[str, Any]) -> None:
        ChocFrameJob.__init__(self, state["config"])

    def fingerprint(self) -> str:
        return hashlib.sha256(json.dumps(self.config.to_json(), sort_keys=True).encode()).hexdigest()

    def setup(self) -> None:
        from renderers.label_renderer import process_renderer

        self._renderer = process_renderer(self.config.intrinsics, platform=self.config.platform)

    def teardown(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
        self._renderer = None
        self._meshes.clear()

    # ---------------------------------------------------------------- pieces

    def _mesh(self, object_id: int, ann_path: Path):
        lm = self._meshes.get(object_id)
        if lm is None:
            path = self.config.labels.get(object_id)
            if path is None:
                raise ChocaffError(f"unknown object id {object_id}: no labelled mesh for it in --labels", ann_path)
            from chocaff.mesh.usd_io import read_labelled_usd

            lm = self._meshes[object_id] = read_labelled_usd(path)
            self._keys[object_id] = mesh_key("object", object_id, lm)
        return lm

    def _grasp(self, a, ann_path: Path) -> Grasp | None:
        if a.grasp_id is None:
            return None
        table = self.config.grasps
        if table is None:
            return None
        g = table.get(a.grasp_id)
        if g is None:
            raise ChocaffError(f"unknown grasp id {a.grasp_id} (not in the CHOC grasp table)", ann_path)
        if g.object_id != a.object_id:
            raise ChocaffError(f"grasp {a.grasp_id} belongs to object {g.object_id}, not {a.object_id}", ann_path)
        return g

    # ---------------------------------------------------------------- one frame

    def process(self, index: str):
        from chocaff.runner.records import FrameOutcome
        from renderers.label_renderer import RenderItem

        cfg = self.config
        if self._renderer is None:
            self.setup()
        assert self._renderer is not None
        name = index_name(index)
        ann_path = frame_path(cfg.choc_root, "annotations", name)
        a = read_annotation(ann_path)
        grasp = self._grasp(a, ann_path)
        try:
            angle = alignment_angle(a, cfg.angles, convention=cfg.alignment)
        except ChocaffError as exc:
            raise ChocaffError(exc.problem, ann_path) from None
        lm = self._mesh(a.object_id, ann_path)
        try:
            split = cfg.protocol.assign(a.object_id, a.background_id, lm.category)
        except ChocaffError as exc:  # e.g. a background the protocol's universe lacks
            raise ChocaffError(f"protocol {getattr(cfg.protocol, 'name', '')}: {exc.problem}", ann_path) from None
        if split is None:
            return FrameOutcome(name, None, None)

        size = (cfg.intrinsics.width, cfg.intrinsics.height)
        mask_path = frame_path(cfg.choc_root, "mask", name)
        mask = read_image(mask_path, mode="grey")
        if mask.shape != (size[1], size[0]):
            raise ChocaffError(f"wrong image size {mask.shape[1]}x{mask.shape[0]}, expected {size[0]}x{size[1]}", mask_path)
        hist = check_mask(mask, mask_path)
        sources: dict[str, tuple[Path, bytes]] = {}
        if cfg.files != "none":
            rgb_path = frame_path(cfg.choc_root, "rgb", name)
            for kind, path in (("rgb", rgb_path), ("mask", mask_path)):
                try:
                    data = path.read_bytes()
                except FileNotFoundError:
                    raise ChocaffError("file not found", path) from None
                except OSError as exc:
                    raise ChocaffError(f"cannot read ({exc.strerror})", path) from None
                check_png_file(data, path, size)
                sources[kind] = (path, data)

        pose = camera_from_object(a, convention="opengl", alignment=cfg.alignment, table=cfg.angles)
        result = self._renderer.render([RenderItem(self._keys[a.object_id], lm, pose)], outputs=("labels",))
        affordance = result.need("labels")
        stats = frame_stats(affordance, mask)
        label = stats.label

        out = cfg.out
        files: dict[str, str] = {}
        sha: dict[str, str] = {}
        for kind, (src, data) in sources.items():
            rel = f"{split}/{kind}/{name}.png"
            _place_file(src, data, out / rel, cfg.files)
            files[kind], sha[kind] = rel, sha256_bytes(data)
        for kind, image in (("affordance", affordance), ("label", label)):
            rel = f"{split}/{kind}/{name}.png"
            files[kind], sha[kind] = rel, sha256_bytes(write_label_png(out / rel, image))

        iou = stats.qc_iou
        occ_rendered = stats.occlusion
        object_values = [int(v) for v in sorted(OBJECT_MASK_VALUES) if hist[v]]
        record = FrameRecord(
            index=name,
            split=split,
            files={k: files[k] for k in ("rgb", "mask", "affordance", "label") if k in files},
            sha256={k: sha[k] for k in ("rgb", "mask", "affordance", "label") if k in sha},
            object_id=int(a.object_id),
            category=lm.category.label,
            grasp_id=a.grasp_id,
            hand_side=None if grasp is None else grasp.hand_side,
            grasp_type=None if grasp is None else grasp.grasp_type,
            background=a.background_id,
            pose={**pose_fields(a, angle), "alignment": AlignmentConvention.parse(cfg.alignment).value},
            class_pixels=stats.class_pixels,
            bbox_xywh=stats.bbox_xywh,
            occlusion_ratio=float(a.occlusion_ratio) if a.occlusion_ratio is not None else occ_rendered,
            qc_iou=None if iou is None else round(iou, 6),
            extra={
                "occlusion_ratio_rendered": round(occ_rendered, 4),
                "mask_object_values": object_values,
                "mask_hand_pixels": int(hist[MASK_HAND]),
                "qc_flagged": iou is not None and iou < cfg.qc_threshold,
            },
        )
        return FrameOutcome(name, record, None)


# --------------------------------------------------------------------------- driver


def probe_intrinsics(root: "str | Path", indices: Sequence["int | str"], base: Intrinsics = CHOC_INTRINSICS) -> Intrinsics:
    """The CHOC camera at the resolution of the input images (read from the first photos' PNG headers).

    The photos, not the masks, define the camera: a mask of the wrong size is then reported against
    the mask file, not against its (correct) photo."""
    for i in list(indices)[:8]:
        try:
            with open(frame_path(root, "rgb", i), "rb") as fh:
                head = fh.read(24)
        except OSError:
            continue
        if head.startswith(_PNG_SIGNATURE) and head[12:16] == b"IHDR":
            w, h = struct.unpack(">II", head[16:24])
            if w > 0 and h > 0:  # the size chocaff is to render at: within its stated limits, or one line here
                check_image_size(int(w), int(h), "photo size (the camera of every frame)", frame_path(root, "rgb", i))
                return base.with_size(int(w), int(h))
    return base


def _sha256_file(path: Path) -> str:
    from chocaff.core.images import sha256_file

    return sha256_file(path)


def build_config(
    choc_root: "str | Path",
    labels: "str | Path",
    out: "str | Path",
    *,
    protocol: "str | Path | Protocol" = "choc_aff",
    intrinsics: Intrinsics | None = None,
    platform: str = defaults.GL_PLATFORM,
    alignment: str = defaults.ALIGNMENT,
    files: str = "link",
    qc_threshold: float = DEFAULT_QC_THRESHOLD,
) -> ChocRenderConfig:
    """Resolve the inputs of a `render --choc` run (root, label library, protocol, grasp table)."""
    from chocaff.choc.layout import check_root
    from chocaff.choc.tables import GRASP_TABLE, find_table, read_angle_table, read_grasp_table, table_sources
    from chocaff.mesh.label_library import read_label_library
    from chocaff.dataset.protocol import read_protocol

    root = Path(choc_root)
    check_root(root)
    library = read_label_library(labels)
    proto = read_protocol(protocol) if isinstance(protocol, (str, Path)) else protocol
    return ChocRenderConfig(
        choc_root=root.resolve(),
        out=Path(out).resolve(),
        labels=dict(library.paths),
        protocol=proto,
        intrinsics=intrinsics or CHOC_INTRINSICS,
        platform=platform,
        alignment=AlignmentConvention.parse(alignment).value,
        files=files,
        qc_threshold=float(qc_threshold),
        grasps=read_grasp_table(root) if find_table(root, GRASP_TABLE) else None,
        angles=dict(read_angle_table(root).angles),
        tables=table_sources(root),
        label_sha256={k: _sha256_file(p) for k, p in library.paths.items()},
    )


@dataclass(frozen=True)
class ChocRun:
    result: "RunResult"
    summary: dict[str, Any]


def run_choc(
    config: ChocRenderConfig,
    indices: Sequence["int | str"],
    *,
    workers: int | None = None,
    executor: str = defaults.EXECUTOR,
    ray_address: str | None = None,
    strict: bool = False,
    resume: bool = True,
    progress: bool = True,
) -> ChocRun:
    """Render every frame, then write split manifests, report.json and the dataset card."""
    from chocaff.core import folder_lock
    from chocaff.core.paths import make_output_dir

    out = make_output_dir(config.out)  # or one line; then the lock, held until the card is written
    with folder_lock.acquire(out):
        return _run_choc_locked(config, indices, out, workers=workers, executor=executor, ray_address=ray_address,
                                strict=strict, resume=resume, progress=progress)


def _run_choc_locked(config: ChocRenderConfig, indices: Sequence["int | str"], out: Path, *, workers, executor,
                     ray_address, strict, resume, progress) -> ChocRun:
    from chocaff.render import report
    from chocaff.dataset.manifest import write_dataset_card, write_split_manifests
    from chocaff.runner.driver import run_frames

    names = [index_name(i) for i in indices]
    result = run_frames(ChocFrameJob(config), names, out, workers=workers, executor=executor, ray_address=ray_address,
                        resume=resume, strict=strict, progress=progress, description="render --choc")
    splits = tuple(config.protocol.splits)
    write_split_manifests(out, result.records, splits=splits)
    summary = report.summarise(result.records, result.failures, qc_threshold=config.qc_threshold, splits=splits,
                               run=result)
    report.write_report(out, summary)
    write_dataset_card(out, protocol=config.protocol, records=result.records, config=config.to_json(), seed=None,
                       splits=splits, extra={"source": "choc", "qc": summary["qc"]})
    return ChocRun(result, summary)
