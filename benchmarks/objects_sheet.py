"""The README's picture of the container library: every object in one view, then hand-held frames of the real
models from a default-settings render beside CHOC's own frame 000251 (tests/data).

    .venv/bin/python benchmarks/objects_sheet.py --out docs/objects_sheet.jpg

Top rows: each library object alone under the flat light (the 48 procedural containers with their glazes,
glass and printed packages, then the real models 1000-1011 with their own textures). Bottom row: frames
rendered with the default look (environment light, shadows, camera effects) and the real models held,
each cropped around its object, and the same crop of CHOC's real frame 000251, last.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
TILE = 160
GREY = 236


def _view(mesh) -> np.ndarray:
    c = mesh.bounds.mean(axis=0)
    d = float(np.linalg.norm(mesh.extents)) * 2.2
    eye = c + d * np.array([0.75, -0.9, 0.55]) / np.linalg.norm([0.75, -0.9, 0.55])
    z = (eye - c) / np.linalg.norm(eye - c)
    x = np.cross([0.0, 0.0, 1.0], z)
    x /= np.linalg.norm(x)
    world_from_cam = np.eye(4)
    world_from_cam[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    world_from_cam[:3, 3] = eye
    return np.linalg.inv(world_from_cam)


def library_tiles() -> list[np.ndarray]:
    from chocaff.core.assets import cad_labels_dir
    from chocaff.core.camera import Intrinsics
    from chocaff.mesh.label_library import read_label_library
    from chocaff.mesh.usd_io import read_labelled_usd
    from chocaff.scene.lighting import draw_flat_lighting
    from chocaff.scene.materials import rgb_item
    from renderers.rgb_renderer import RgbRenderer

    lib = read_label_library(cad_labels_dir())
    r = RgbRenderer(Intrinsics(fx=300.0, fy=300.0, cx=TILE / 2, cy=TILE / 2, width=TILE, height=TILE))
    light = draw_flat_lighting(np.random.default_rng(2))
    tiles = []
    try:
        for oid in sorted(lib.paths):
            lm = read_labelled_usd(lib.path_for(oid))
            rgba = r.render([rgb_item(f"sheet:{oid}", lm.mesh, _view(lm.mesh), lm.meta.get("material"))], light)
            a = rgba[:, :, 3:4] / 255.0
            tiles.append((rgba[:, :, :3] * a + GREY * (1 - a)).astype(np.uint8))
    finally:
        r.close()
    return tiles


def _crop(rgb: np.ndarray, obj: np.ndarray, size: int) -> np.ndarray:
    import cv2

    ys, xs = np.nonzero(obj)
    cy, cx = (ys.min() + ys.max()) / 2, (xs.min() + xs.max()) / 2
    half = int(max(np.ptp(ys), np.ptp(xs)) * 0.9) + 8
    pad = np.pad(rgb, ((half, half), (half, half), (0, 0)), mode="edge")
    y0, x0 = int(cy), int(cx)
    win = pad[y0:y0 + 2 * half, x0:x0 + 2 * half]
    return cv2.resize(win, (size, size), interpolation=cv2.INTER_AREA)


def frame_tiles(ids: tuple[int, ...], size: int) -> list[np.ndarray]:
    from chocaff.core.images import read_image
    from chocaff.render.config import RenderConfig, RunOptions
    from chocaff.render.new import run_new_full

    with tempfile.TemporaryDirectory() as tmp:
        cfg = RenderConfig(object_ids=ids, table_top_fraction=0.0, frames_per_pair=1, seed=4)
        run = run_new_full(cfg, RunOptions(out=Path(tmp), workers=1, progress=False, contact_sheet=False))
        out, seen = [], set()
        for rec in run.result.records:
            if rec.object_id in seen:
                continue
            seen.add(rec.object_id)
            rgb = read_image(Path(tmp) / rec.files["rgb"], mode="rgb")
            mask = read_image(Path(tmp) / rec.files["mask"], mode="grey")
            out.append(_crop(rgb, (mask > 0) & (mask < 200), size))
            if len(out) == len(ids):
                break
    choc = HERE.parent / "tests/data/choc-sample/mixed-reality"
    rgb = read_image(choc / "rgb/b_000001_001000/000251.png", mode="rgb")
    mask = read_image(choc / "mask/b_000001_001000/000251.png", mode="grey")
    out.append(_crop(rgb, (mask > 0) & (mask < 200), size))
    return out


def main() -> None:
    from chocaff.core.images import write_png

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("docs/objects_sheet.jpg"))
    ap.add_argument("--per-row", type=int, default=12)
    ap.add_argument("--frames", default="1000,1002,1007,1010,1005")
    args = ap.parse_args()
    tiles = library_tiles()
    while len(tiles) % args.per_row:
        tiles.append(np.full_like(tiles[0], GREY))
    rows = [np.concatenate(tiles[i:i + args.per_row], axis=1) for i in range(0, len(tiles), args.per_row)]
    width = rows[0].shape[1]
    held = frame_tiles(tuple(int(i) for i in args.frames.split(",")), width // (len(args.frames.split(",")) + 1))
    strip = np.concatenate(held, axis=1)
    strip = np.pad(strip, ((8, 0), (0, width - strip.shape[1]), (0, 0)), constant_values=GREY)
    sheet = np.concatenate([*rows, strip], axis=0)
    if args.out.suffix.lower() in (".jpg", ".jpeg"):
        import cv2

        args.out.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(args.out), sheet[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, 88])
    else:
        write_png(args.out, sheet)
    print(f"{args.out}: {sheet.shape[1]}x{sheet.shape[0]}, {len(tiles)} objects, {len(held) - 1} frames + CHOC 000251")


if __name__ == "__main__":
    main()
