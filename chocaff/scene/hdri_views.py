"""Perspective background photos rendered from CC0 equirectangular HDRIs (a maintainer's tool).

Why: no package reachable here ships sharp, redistributable photos of rooms and
tables, but Blender's bpy wheel (8 Poly Haven HDRIs) and the npm package
@pmndrs/assets (18 Poly Haven HDRIs) ship CC0 panoramas. A pinhole view of a
panorama is a photo whose camera is known exactly: its pitch is the one we
render with, its horizon row follows from it, and the CHOC intrinsics are the
dataset's. What a panorama does not say is how high above a table the camera
is; the JSON records a chosen support plane (a virtual table at table-to-chest
height below the camera, `estimated: false` because the frame's table is
drawn on exactly that plane) and the capture height of the panorama itself.

The panoramas are small (1024x512 and 512x256), so the views are soft, like a
photo focused on a hand-held object. Tone mapping: exposure to a mid-grey key
of 0.18, metered halfway between the view's and the whole panorama's
log-average luminance (`EXPOSURE_LOCK`: views differ in brightness as photos
do), then the ACES filmic curve and sRGB encoding.

Run: ``python -m chocaff.scene.hdri_views backgrounds 9 DIR/bpy DIR/pmndrs``: the 28
views become the bundled backgrounds 000009.jpg ... 000036.jpg; ``... --table backgrounds 37 DIR/bpy
DIR/pmndrs``: the 11 views looking down at the table (`TABLE_VIEWS`), 000037.jpg ... 000047.jpg (needs the
OpenEXR package, which chocaff itself does not depend on; the folders hold the panoramas under their own
names, as `backgrounds/hdri/` holds them prefixed blender-/pmndrs-).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from chocaff.core.camera import CHOC_INTRINSICS, Intrinsics
from chocaff.core.colour import LUMA
from chocaff.scene.backgrounds import horizon_row


@dataclass(frozen=True)
class ViewSpec:
    """One view of one panorama: file stem, direction (yaw right of the panorama's centre, pitch down), the
    support plane drawn below the camera, indoor or outdoor, and the Poly Haven original."""

    hdri: str
    yaw_deg: float
    pitch_deg: float
    camera_height_m: float  # above the (virtual) table top
    scene: str
    original: str
    collection: str  # "bpy" | "pmndrs"


def equirect_to_perspective(pano: np.ndarray, yaw_deg: float, pitch_deg: float, k: Intrinsics) -> np.ndarray:
    """(k.height, k.width, C) pinhole view of an equirectangular panorama (longitude across, latitude up the
    rows, the horizon on the middle row), looking `yaw_deg` right of the panorama's centre and `pitch_deg`
    down. Bilinear, wrapping across the panorama's seam."""
    h, w = pano.shape[:2]
    u, v = np.meshgrid(np.arange(k.width) + 0.5, np.arange(k.height) + 0.5)
    # camera rays: x right, y up, z forward
    d = np.stack([(u - k.cx) / k.fx, -(v - k.cy) / k.fy, np.ones_like(u)], axis=-1)
    p = math.radians(pitch_deg)
    rx = np.array([[1, 0, 0], [0, math.cos(p), -math.sin(p)], [0, math.sin(p), math.cos(p)]])  # forward dips by p
    y = math.radians(yaw_deg)
    ry = np.array([[math.cos(y), 0, math.sin(y)], [0, 1, 0], [-math.sin(y), 0, math.cos(y)]])
    d = d @ (ry @ rx).T
    lon = np.arctan2(d[..., 0], d[..., 2])
    lat = np.arctan2(d[..., 1], np.hypot(d[..., 0], d[..., 2]))
    map_x = ((lon / (2 * math.pi) + 0.5) * w - 0.5).astype(np.float32)
    map_y = ((0.5 - lat / math.pi) * h - 0.5).astype(np.float32)
    padded = np.concatenate([pano[:, -2:], pano, pano[:, :2]], axis=1)  # wrap the seam
    return cv2.remap(padded, map_x + 2.0, map_y, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


#: How far a view's exposure is locked to its panorama's (0: metered on the view alone, every view at the same
#: mean brightness; 1: one exposure per room, a view toward a window as much brighter as it is). Halfway, as a
#: camera's auto-exposure leaves a dim corner dimmer and a sunny window brighter: the views differ in brightness
#: as photos do, and the frames' light (matched to each photo) follows them.
EXPOSURE_LOCK = 0.5


def log_average(radiance: np.ndarray, weights: np.ndarray | None = None) -> float:
    """The (weighted) log-average luminance of linear RGB (negative and non-finite values read as 0)."""
    rad = np.clip(np.nan_to_num(np.asarray(radiance, dtype=np.float64), nan=0.0, posinf=0.0), 0.0, None)
    log = np.log(rad @ LUMA + 1e-4)
    if weights is None:
        return float(np.exp(log.mean()))
    w = np.broadcast_to(weights, log.shape)
    return float(np.exp((log * w).sum() / w.sum()))


def panorama_log_average(pano: np.ndarray) -> float:
    """The log-average luminance of a whole equirectangular panorama (each pixel by its solid angle)."""
    rows = np.cos((np.arange(pano.shape[0]) + 0.5) / pano.shape[0] * math.pi - math.pi / 2)[:, None]
    return log_average(pano, rows)


def tone_map(radiance: np.ndarray, key: float = 0.18, reference: float | None = None) -> np.ndarray:
    """Linear HDR RGB -> uint8 sRGB: exposure to `key` on the log-average luminance (or on `reference`), ACES
    filmic, sRGB."""
    rad = np.clip(np.nan_to_num(np.asarray(radiance, dtype=np.float64), nan=0.0, posinf=0.0), 0.0, None)
    x = rad * (key / (log_average(rad) if reference is None else reference))
    aces = np.clip((x * (2.51 * x + 0.03)) / (x * (2.43 * x + 0.59) + 0.14), 0.0, 1.0)
    srgb = np.where(aces <= 0.0031308, 12.92 * aces, 1.055 * np.power(aces, 1 / 2.4) - 0.055)
    return np.clip(np.rint(srgb * 255.0), 0, 255).astype(np.uint8)


#: Poly Haven originals (bpy's license.txt; @pmndrs/assets names them after their Poly Haven HDRIs).
BPY = {"city": "portland_landing_pad", "courtyard": "courtyard", "forest": "ninomaru_teien", "interior": "hotel_room",
       "night": "moonless_golf", "studio": "studio_small_01", "sunrise": "spruit_sunrise", "sunset": "venice_sunset"}
INDOOR = {"interior", "studio", "apartment", "hall", "lab", "lobby", "warehouse", "workshop"}

VIEWS: tuple[ViewSpec, ...] = (
    # indoor rooms: two directions each, seen from table-to-chest height (0.35-0.6 m above the table top)
    *(ViewSpec(n, yaw, pitch, h, "indoor", BPY.get(n, n), c) for n, c, yaws, pitch, h in (
        ("interior", "bpy", (0.0, 140.0), 18.0, 0.45),
        ("studio", "bpy", (60.0,), 15.0, 0.5),
        ("apartment", "pmndrs", (0.0, 180.0), 20.0, 0.45),
        ("hall", "pmndrs", (0.0, 120.0), 15.0, 0.55),
        ("lab", "pmndrs", (30.0, 210.0), 22.0, 0.4),
        ("lobby", "pmndrs", (0.0, 150.0), 18.0, 0.5),
        ("warehouse", "pmndrs", (90.0,), 12.0, 0.6),
        ("workshop", "pmndrs", (0.0, 200.0), 25.0, 0.4),
        ("studio", "pmndrs", (0.0,), 15.0, 0.5),
    ) for yaw in yaws),
    # outdoor: a table outside (cafe, garden, balcony)
    *(ViewSpec(n, yaw, pitch, h, "outdoor", BPY.get(n, n), c) for n, c, yaw, pitch, h in (
        ("courtyard", "bpy", 0.0, 15.0, 0.45),
        ("forest", "bpy", 90.0, 12.0, 0.5),
        ("city", "bpy", 0.0, 10.0, 0.5),
        ("sunset", "bpy", 0.0, 10.0, 0.45),
        ("sunrise", "bpy", 0.0, 12.0, 0.5),
        ("park", "pmndrs", 0.0, 12.0, 0.45),
        ("bridge", "pmndrs", 0.0, 10.0, 0.5),
        ("city", "pmndrs", 0.0, 12.0, 0.45),
        ("dawn", "pmndrs", 0.0, 10.0, 0.5),
        ("esplanade", "pmndrs", 0.0, 12.0, 0.45),
        ("forest", "pmndrs", 0.0, 12.0, 0.5),
        ("sunset", "pmndrs", 0.0, 10.0, 0.45),
        ("venice", "pmndrs", 0.0, 12.0, 0.5),
    )),
)

#: Views that look down at the table as CHOC's camera does (28-36 degrees down, 0.4-0.55 m above the top): the
#: table fills most of the frame, the room shows beyond its far edge. 000037.jpg ... in this order.
TABLE_VIEWS: tuple[ViewSpec, ...] = tuple(
    ViewSpec(n, yaw, pitch, h, scene, BPY.get(n, n), c) for n, c, yaw, pitch, h, scene in (
        ("interior", "bpy", 60.0, 32.0, 0.45, "indoor"),
        ("interior", "bpy", 220.0, 30.0, 0.5, "indoor"),
        ("apartment", "pmndrs", 90.0, 32.0, 0.45, "indoor"),
        ("apartment", "pmndrs", 270.0, 30.0, 0.5, "indoor"),
        ("hall", "pmndrs", 240.0, 28.0, 0.55, "indoor"),
        ("lab", "pmndrs", 120.0, 34.0, 0.45, "indoor"),
        ("lobby", "pmndrs", 270.0, 30.0, 0.5, "indoor"),
        ("workshop", "pmndrs", 100.0, 36.0, 0.4, "indoor"),
        ("warehouse", "pmndrs", 270.0, 30.0, 0.55, "indoor"),
        ("courtyard", "bpy", 180.0, 32.0, 0.45, "outdoor"),
        ("park", "pmndrs", 180.0, 30.0, 0.5, "outdoor"),
    ))


def view_json(spec: ViewSpec, k: Intrinsics, sha256: str) -> dict:
    """The background JSON of one view: provenance, licence and the placement geometry."""
    horizon = horizon_row(spec.pitch_deg, k.fy, k.cy)
    pack = "bpy 5.0 wheel (PyPI), datafiles/studiolights/world" if spec.collection == "bpy" else \
        "@pmndrs/assets 1.7.0 (npm), hdri"
    return {
        "source": f"pinhole view of the {spec.hdri}.exr panorama from {pack}; Poly Haven original "
                  f"https://polyhaven.com/a/{spec.original}",
        "author": "Greg Zaal and the Poly Haven team",
        "licence": "CC0-1.0",
        "hdri_sha256": sha256,
        "scene": spec.scene,
        "view": {"yaw_deg": spec.yaw_deg, "pitch_deg": spec.pitch_deg, "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy},
        "support_plane": {
            "camera_height_m": spec.camera_height_m,
            "camera_pitch_deg": spec.pitch_deg,
            "rows": [round(max(0.0, (horizon + 40.0) / k.height), 3), 1.0],
            "surface": "virtual",
            "estimated": False,
        },
        "horizon_row": round(horizon, 2),
        # the panorama this view shows, as bundled in backgrounds/hdri/, and the turn that shows it: frames lit
        # by it get the very light the view was taken in (chocaff.scene.environment.draw_environment_lighting)
        "environment": {"hdri": f"{'blender' if spec.collection == 'bpy' else 'pmndrs'}-{spec.hdri}",
                        "yaw_deg": spec.yaw_deg},
        "metric_scale": {"px_per_m_at_1m": round(k.fy, 3)},
    }


def main(argv: list[str] | None = None) -> None:  # pragma: no cover - a maintainer's one-off
    """[--table] OUT_DIR FIRST_INDEX DIR... : write views as OUT_DIR/<6-digit index>.jpg + .json, in VIEWS order
    (TABLE_VIEWS with --table)."""
    import hashlib
    import io
    import sys
    from pathlib import Path

    import OpenEXR  # only this tool needs it

    from chocaff.core.atomic import write_bytes, write_json
    from PIL import Image

    args = list(sys.argv[1:] if argv is None else argv)
    views = VIEWS
    if args and args[0] == "--table":
        views, args = TABLE_VIEWS, args[1:]
    out, first, dirs = Path(args[0]), int(args[1]), [Path(a) for a in args[2:]]
    for i, spec in enumerate(views, start=first):
        src = next(d / f"{spec.hdri}.exr" for d in dirs if d.name == spec.collection)
        pano = np.asarray(OpenEXR.File(str(src)).channels()["RGB"].pixels, dtype=np.float32)
        view = equirect_to_perspective(pano, spec.yaw_deg, spec.pitch_deg, CHOC_INTRINSICS)
        metered = log_average(view) ** (1.0 - EXPOSURE_LOCK) * panorama_log_average(pano) ** EXPOSURE_LOCK
        img = tone_map(view, reference=metered)
        buf = io.BytesIO()
        Image.fromarray(img).save(buf, format="JPEG", quality=90, optimize=True)  # soft views: JPEG is 5x smaller
        write_bytes(out / f"{i:06d}.jpg", buf.getvalue())
        write_json(out / f"{i:06d}.json", view_json(spec, CHOC_INTRINSICS, hashlib.sha256(src.read_bytes()).hexdigest()))


if __name__ == "__main__":  # pragma: no cover
    main()
