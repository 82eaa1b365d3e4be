"""Describing a user's background photo: its support plane in the JSON beside it, and a preview to check it.

Why: placement is only as right as the plane. A user knows (or can measure)
how high the camera was above the table, and can see where the table's
horizon would be; the pitch follows from the horizon row (pinhole: row =
cy - fy tan(pitch)). The preview draws what the renderer will assume: the
horizon, a 10 cm grid on the plane and a cube standing on it at the middle
of the surface rows, so a wrong height or pitch is visible at a glance (the
cube looks too big or small for the table, the grid does not lie on it).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from chocaff.core import atomic
from chocaff.core.camera import Intrinsics
from chocaff.core.errors import ChocaffError
from chocaff.core.vectors import vec2
from chocaff.scene.backgrounds import SURFACES, _plane, _read_rgb, fit_image, horizon_row, pitch_from_horizon
from chocaff.scene.plane import plane_frame


def plane_point_pixels(points_world: np.ndarray, k: Intrinsics) -> np.ndarray:
    """Pixels (N, 2) of CHOC-world points (camera at the origin, x right, y forward, z up); NaN behind it."""
    p = np.asarray(points_world, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = k.cx + k.fx * p[:, 0] / p[:, 1]
        v = k.cy - k.fy * p[:, 2] / p[:, 1]
    bad = p[:, 1] <= 1e-6
    return np.where(bad[:, None], np.nan, np.stack([u, v], axis=1))


def cube_on_plane(k: Intrinsics, camera_height_m: float, pitch_deg: float, pixel: tuple[float, float],
                  edge_m: float) -> np.ndarray:
    """The 8 corners (CHOC world) of a cube of `edge_m` standing on the plane, its base centred where the
    ray through `pixel` meets the plane (edges along the plane's right / forward / up)."""
    n, right, fwd = plane_frame(pitch_deg)
    ray = np.array([(pixel[0] - k.cx) / k.fx, 1.0, -(pixel[1] - k.cy) / k.fy])
    denom = float(ray @ n)
    if denom >= -1e-9:
        raise ChocaffError(f"pixel {pixel} looks above the horizon: no plane there")
    base = ray * (-camera_height_m / denom)
    h = edge_m / 2
    return np.array([base + sx * h * right + sy * h * fwd + sz * edge_m * n
                     for sz in (0, 1) for sy in (-1, 1) for sx in (-1, 1)])


def draw_preview(image: np.ndarray, k: Intrinsics, camera_height_m: float, pitch_deg: float,
                 rows: tuple[float, float], cube_m: float) -> np.ndarray:
    """The photo with the horizon (yellow), the plane's 10 cm grid within the surface rows (cyan) and a cube
    standing on the plane (red)."""
    out = image.copy()
    n, right, fwd = plane_frame(pitch_deg)
    foot = -camera_height_m * n
    hr = horizon_row(pitch_deg, k.fy, k.cy)
    if 0 <= hr < k.height:
        cv2.line(out, (0, int(round(hr))), (k.width - 1, int(round(hr))), (255, 220, 0), 1, cv2.LINE_AA)
    top, bottom = rows[0] * k.height, rows[1] * k.height

    def seg(a, b, colour, clip_rows=True):
        pts = np.linspace(a, b, 40)
        uv = plane_point_pixels(pts, k)
        for p, q in zip(uv[:-1], uv[1:]):
            if not (np.isfinite(p).all() and np.isfinite(q).all()):
                continue
            if clip_rows and not (top <= p[1] <= bottom and top <= q[1] <= bottom):
                continue
            cv2.line(out, tuple(int(round(c)) for c in p), tuple(int(round(c)) for c in q), colour, 1, cv2.LINE_AA)

    for i in range(-15, 16):
        seg(foot + i * 0.1 * right + 0.1 * fwd, foot + i * 0.1 * right + 4.0 * fwd, (0, 220, 255))
    for j in range(1, 41):
        seg(foot - 1.5 * right + j * 0.1 * fwd, foot + 1.5 * right + j * 0.1 * fwd, (0, 220, 255))
    mid = (k.cx, 0.5 * (max(top, hr + 5) + bottom))
    corners = cube_on_plane(k, camera_height_m, pitch_deg, mid, cube_m)
    uv = plane_point_pixels(corners, k)
    for a, b in ((0, 1), (2, 3), (0, 2), (1, 3), (4, 5), (6, 7), (4, 6), (5, 7), (0, 4), (1, 5), (2, 6), (3, 7)):
        if np.isfinite(uv[[a, b]]).all():
            cv2.line(out, tuple(int(round(c)) for c in uv[a]), tuple(int(round(c)) for c in uv[b]), (255, 40, 40), 2,
                     cv2.LINE_AA)
    return out


def describe_photo(photo: Path, k: Intrinsics, *, camera_height_m: float, pitch_deg: float | None = None,
                   horizon_px: float | None = None, rows: tuple[float, float] = (0.5, 1.0), surface: str = "photo", preview: Path | None = None,
                   cube_m: float = 0.1) -> dict:
    """Write (merge) PHOTO.json's placement geometry and optionally the preview; returns the JSON written.
    The values are checked by the same rules the loader applies, so a file this writes always loads."""
    photo = Path(photo)
    if pitch_deg is None:
        if horizon_px is None:
            raise ChocaffError("give the camera pitch or the horizon row")
        pitch_deg = pitch_from_horizon(float(horizon_px), k.fy, k.cy)
    if surface not in SURFACES:
        raise ChocaffError(f"surface {surface!r} is not one of {', '.join(SURFACES)}")
    if not 0.005 <= cube_m <= 2.0:
        raise ChocaffError(f"cube edge {cube_m} m outside 0.005..2 m")
    meta = photo.with_suffix(".json")
    data: dict = {}
    if meta.is_file():
        from chocaff.core.jsonio import read_json

        data = read_json(meta, "background JSON", expect=dict)
    plane = {"camera_height_m": round(float(camera_height_m), 4), "camera_pitch_deg": round(float(pitch_deg), 3),
             "rows": [float(rows[0]), float(rows[1])], "surface": surface, "estimated": True}
    _plane({"support_plane": plane}, meta)  # the loader's checks: one-line error naming the file
    image = fit_image(_read_rgb(photo), (k.width, k.height))  # also proves the photo decodes
    data.update({"support_plane": plane, "horizon_row": round(horizon_row(pitch_deg, k.fy, k.cy), 2),
                 "metric_scale": {"px_per_m_at_1m": round(k.fy, 3)}})
    if preview is not None:
        from chocaff.core.images import encode_png

        atomic.write_bytes(preview, encode_png(draw_preview(image, k, camera_height_m, pitch_deg, vec2(rows), cube_m)))
    atomic.write_json(meta, data)
    return data

