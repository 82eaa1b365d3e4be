"""label-mesh on a 16k-face textured scan: what carrying its texture costs (issue 22).

    .venv/bin/python benchmarks/bench_scan_texture.py            # 3 rounds, alternating
    .venv/bin/python benchmarks/bench_scan_texture.py --rounds 5 --texture 2048

The scan: a bundled mug (library object 1) subdivided to 14,848 faces with cylindrical UVs and a noisy
1024x1024 JPEG base colour (a photogrammetry-like texture), written as OBJ + MTL + JPEG; the same mesh
without `mtllib` is the untextured twin. Each round runs `chocaff.commands.label_mesh.label_one` and
`write_labelled_usd` on both (label-mesh's own two steps), alternating, and reports CPU and wall seconds
per file and the texture's share; the load average beside it (a shared machine: compare within one run).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))


def make_scan(folder: Path, texture: int) -> tuple[Path, Path, int]:
    import numpy as np
    import trimesh
    from PIL import Image

    from chocaff.mesh.library import generate

    mesh = generate(1).mesh
    v, f = trimesh.remesh.subdivide(np.asarray(mesh.vertices), np.asarray(mesh.faces))
    uv = np.stack([(np.arctan2(v[:, 1], v[:, 0]) / (2 * np.pi)) % 1.0, v[:, 2] / v[:, 2].max()], axis=1)
    rng = np.random.default_rng(0)
    img = (rng.random((texture // 8, texture // 8, 3)) * 255).astype(np.uint8)
    Image.fromarray(img).resize((texture, texture), Image.Resampling.BICUBIC).save(folder / "scan.jpg", quality=90)
    body = [f"v {a:.6f} {b:.6f} {c:.6f}" for a, b, c in v] + [f"vt {a:.6f} {b:.6f}" for a, b in uv]
    faces = [f"f {a + 1}/{a + 1} {b + 1}/{b + 1} {c + 1}/{c + 1}" for a, b, c in f]
    (folder / "scan.mtl").write_text("newmtl glaze\nKd 1 1 1\nmap_Kd scan.jpg\n")
    (folder / "scan.obj").write_text("\n".join(["mtllib scan.mtl", "usemtl glaze", *body, *faces]) + "\n")
    (folder / "plain.obj").write_text("\n".join([*body, *faces]) + "\n")
    return folder / "scan.obj", folder / "plain.obj", len(f)


def label(src: Path, out: Path) -> tuple[float, float]:
    from chocaff.commands.label_mesh import label_one
    from chocaff.mesh.usd_io import write_labelled_usd

    c0, t0 = time.process_time(), time.perf_counter()
    lm, method, loaded = label_one(src, category="nonstem", object_id=1000, up="z", unit="m", overrides_path=None)
    write_labelled_usd(out, lm, source_name=src.name, source_sha256=loaded.sha256, method=method)
    return time.process_time() - c0, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--texture", type=int, default=1024)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        scan, plain, n = make_scan(folder, args.texture)
        label(plain, folder / "warm.usdc")  # imports, first trimesh/embree set-up
        rows = {"textured": [], "untextured": []}
        load0 = os.getloadavg()[0]
        for r in range(args.rounds):
            for name, src in (("textured", scan), ("untextured", plain))[:: 1 if r % 2 == 0 else -1]:
                rows[name].append(label(src, folder / f"{name}.usdc"))
        load1 = os.getloadavg()[0]
        maps = sorted(p.name for p in folder.glob("textured.*.png"))
        print(f"{n} faces, {args.texture}x{args.texture} JPEG texture; maps written: {', '.join(maps)}")
        med = {}
        for name, got in rows.items():
            cpu = sorted(c for c, _ in got)[len(got) // 2]
            wall = sorted(w for _, w in got)[len(got) // 2]
            med[name] = (cpu, wall)
            print(f"{name:10s}  CPU {cpu:6.2f} s   wall {wall:6.2f} s   (median of {len(got)})")
        extra = med["textured"][0] - med["untextured"][0]
        print(f"texture: +{extra:.2f} CPU s ({100 * extra / med['untextured'][0]:.0f}% of the untextured label-mesh); "
              f"load average {load0:.1f} -> {load1:.1f}")


if __name__ == "__main__":
    main()
