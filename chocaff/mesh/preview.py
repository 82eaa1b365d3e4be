"""Look at a labelled mesh: a four-view preview PNG, and colour-per-face GLB/PLY export.

Why four views: a wrong label hides easily (the inside of a glass is only seen
from above, the underside of a foot only from below), so the sheet shows the
object from the front, the side, looking into the opening, and from below.
Pixels come from the exact label renderer (renderers.label_renderer), so the
colours are the class colours of chocaff.core.classes; a shade computed from the
rendered depth (surface slant) is multiplied in so the shape reads at a glance.
"""

from __future__ import annotations

import io
import math
from pathlib import Path

import numpy as np
import trimesh

from chocaff.core.atomic import write_bytes
from chocaff.core.classes import CLASSES, Affordance, colour_lut
from chocaff.core.errors import ChocaffError
from chocaff.mesh.labelled import LabelledMesh

#: (title, azimuth deg, elevation deg) of the four views; azimuth 0 looks along -x (from +x).
VIEWS: tuple[tuple[str, float, float], ...] = (
    ("front", -90.0, 15.0),
    ("side", 0.0, 15.0),
    ("into the opening", -60.0, 65.0),
    ("from below", 30.0, -50.0),
)
BACKGROUND = (48, 48, 48)


def look_at_camera_from_mesh(target: np.ndarray, azimuth_deg: float, elevation_deg: float, distance: float) -> np.ndarray:
    """4x4 camera_from_mesh for an OpenGL camera (x right, y up, looking down -z) orbiting `target`."""
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    back = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    eye = np.asarray(target, float) + distance * back
    up = np.array([0.0, 0.0, 1.0])
    x = np.cross(up, back)
    if np.linalg.norm(x) < 1e-6:
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(back, x)
    world_from_camera = np.eye(4)
    world_from_camera[:3, 0], world_from_camera[:3, 1], world_from_camera[:3, 2] = x, y, back
    world_from_camera[:3, 3] = eye
    return np.linalg.inv(world_from_camera)


def _shade(depth: np.ndarray, fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """Per-pixel brightness 0.35..1 from the slant of the surface (normals from depth gradients)."""
    h, w = depth.shape
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    z = depth.astype(np.float64)
    pts = np.stack([(u - cx) / fx * z, (v - cy) / fy * z, z], axis=-1)
    dx = np.zeros_like(pts)
    dy = np.zeros_like(pts)
    dx[:, 1:-1] = pts[:, 2:] - pts[:, :-2]
    dy[1:-1] = pts[2:] - pts[:-2]
    n = np.cross(dx, dy)
    norm = np.linalg.norm(n, axis=-1)
    valid = (z > 0) & (norm > 0)
    cos = np.zeros_like(z)
    view = -pts / np.maximum(np.linalg.norm(pts, axis=-1, keepdims=True), 1e-12)
    cos[valid] = np.abs((n * view).sum(axis=-1))[valid] / norm[valid]
    # depth edges (silhouettes, rims over the background of the cavity) have no clean normal
    return np.where(valid, 0.35 + 0.65 * cos, 1.0)


def render_views(lm: LabelledMesh, *, size: int = 320, platform: str = "auto") -> list[tuple[str, np.ndarray]]:
    """(title, RGB image) for each of VIEWS."""
    from chocaff.core.camera import Intrinsics
    from renderers.label_renderer import LabelRenderer, RenderItem

    f = size * 1.2
    intr = Intrinsics(fx=f, fy=f, cx=size / 2, cy=size / 2, width=size, height=size)
    lo, hi = lm.mesh.bounds
    centre = (lo + hi) / 2
    radius = float(np.linalg.norm(hi - lo)) / 2 or 1.0
    half_fov = math.atan((size / 2) / f)
    distance = radius / math.sin(half_fov) * 1.05
    lut = colour_lut().astype(np.float64)
    out = []
    renderer = LabelRenderer(intr, platform=platform, znear=max(distance - 2 * radius, 1e-4) * 0.5,
                             zfar=distance + 2 * radius)
    try:
        for title, az, el in VIEWS:
            pose = look_at_camera_from_mesh(centre, az, el, distance)
            res = renderer.render([RenderItem(key="preview", mesh=lm, camera_from_mesh=pose)])
            labels = res.need("labels")
            shade = _shade(res.need("depth"), intr.fx, intr.fy, intr.cx, intr.cy)
            rgb = lut[labels] * shade[..., None]
            rgb[labels == 0] = BACKGROUND
            out.append((title, np.clip(rgb + 0.5, 0, 255).astype(np.uint8)))
    finally:
        renderer.close()
    return out


def preview_image(lm: LabelledMesh, *, size: int = 320, platform: str = "auto", title: str = "") -> np.ndarray:
    """A 2x2 sheet of the four views with a caption (name, category, label shares)."""
    from PIL import Image, ImageDraw

    views = render_views(lm, size=size, platform=platform)
    caption_h = 40
    sheet = Image.new("RGB", (2 * size, 2 * size + caption_h), BACKGROUND)
    draw = ImageDraw.Draw(sheet)
    for k, (name, img) in enumerate(views):
        x, y = (k % 2) * size, (k // 2) * size
        sheet.paste(Image.fromarray(img), (x, y))
        draw.text((x + 6, y + 4), name, fill=(230, 230, 230))
    areas = lm.area_by_label()
    total = sum(areas.values()) or 1.0
    g, c = CLASSES[int(Affordance.GRASPABLE)], CLASSES[int(Affordance.CONTAIN)]
    head = title or f"{lm.name or 'mesh'} ({lm.category.label}), {len(lm.mesh.faces)} faces"
    draw.text((6, 2 * size + 4), head, fill=(230, 230, 230))
    y0 = 2 * size + 22
    draw.rectangle((6, y0, 18, y0 + 10), fill=g.colour)
    draw.text((22, y0 - 1), f"{g.name} {100 * areas[1] / total:.1f}% of area", fill=(230, 230, 230))
    draw.rectangle((size + 6, y0, size + 18, y0 + 10), fill=c.colour)
    draw.text((size + 22, y0 - 1), f"{c.name} {100 * areas[2] / total:.1f}% of area", fill=(230, 230, 230))
    return np.asarray(sheet)


def write_preview(path: "str | Path", lm: LabelledMesh, *, size: int = 320, platform: str = "auto") -> None:
    from chocaff.core.images import write_png

    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ChocaffError("preview must be a .png file", path)
    write_png(path, preview_image(lm, size=size, platform=platform))


def coloured_mesh(lm: LabelledMesh) -> trimesh.Trimesh:
    """A copy with one vertex triple per face, coloured by class (no colour bleeding across faces)."""
    faces = np.asarray(lm.mesh.faces)
    verts = np.asarray(lm.mesh.vertices)[faces.reshape(-1)]
    rgba = np.concatenate([colour_lut()[lm.labels], np.full((len(faces), 1), 255, np.uint8)], axis=1)
    mesh = trimesh.Trimesh(verts, np.arange(len(verts)).reshape(-1, 3), process=False)
    mesh.visual = trimesh.visual.ColorVisuals(mesh, face_colors=rgba, vertex_colors=np.repeat(rgba, 3, axis=0))
    return mesh


def export_coloured(path: "str | Path", lm: LabelledMesh) -> None:
    """Write a colour-per-face .glb or .ply (graspable red, contain green) for other viewers."""
    path = Path(path)
    kind = path.suffix.lower().lstrip(".")
    if kind not in ("glb", "ply"):
        raise ChocaffError("coloured export must be .glb or .ply", path)
    mesh = coloured_mesh(lm)
    if kind == "ply":
        # face colours are the exact labels; vertex colours (same values) help viewers that ignore faces
        data = trimesh.exchange.ply.export_ply(mesh, encoding="binary", vertex_normal=False, include_attributes=False)
    else:
        buf = io.BytesIO()
        buf.write(trimesh.exchange.gltf.export_glb(trimesh.Scene(mesh), include_normals=False))
        data = buf.getvalue()
    write_bytes(path, data)
