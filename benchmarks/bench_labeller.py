"""Labeller accuracy and speed: the bundled library and third-party-style meshes.

    .venv/bin/python benchmarks/bench_labeller.py            # everything (~1-2 min on 2 cores)
    .venv/bin/python benchmarks/bench_labeller.py --quick    # third-party meshes only

Prints, per mesh, the area agreement with the construction labels (library) or
the shares of cavity area labelled contain and outer area labelled graspable
(third-party-style meshes from tests/label_fixtures.py), and the seconds taken.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import label_fixtures as fx

from chocaff.core.classes import Category
from chocaff.mesh.labeller import label_faces


def third_party() -> list[tuple[str, float, float, float, int]]:
    bases = [
        (fx.boolean_cup(), Category.NONSTEM),
        (fx.boolean_cup(radius=0.03, radius_top=0.042, wall=0.0015, base=0.004, tilt_deg=20), Category.NONSTEM),
        (fx.boolean_cup(radius=0.035, radius_top=0.03, wall=0.001, base=0.012, segments=64), Category.NONSTEM),
        (fx.mug_with_handle(), Category.NONSTEM),
        (fx.mug_with_handle(handle_z=0.09), Category.NONSTEM),
        (fx.stem_glass(), Category.STEM),
        (fx.rounded_rim_cup(), Category.NONSTEM),
    ]
    damage = [lambda f: f, fx.flip_some, fx.flip_all, fx.unweld, lambda f: fx.punch_holes(fx.subdivided(f)),
              fx.subdivided, fx.without_rim]
    rows = []
    for base, cat in bases:
        for d in damage:
            f = d(base)
            t = time.perf_counter()
            r = label_faces(f.mesh, cat)
            dt = time.perf_counter() - t
            inner, outer = fx.score(r.labels, f)
            rows.append((f.name, inner, outer, dt, len(f.mesh.faces)))
    return rows


def library_rows() -> list[tuple[str, float, float, int]]:
    from chocaff.mesh import catalogue, library
    rows = []
    for i in range(len(catalogue.SPECS)):
        g = library.generate(i)
        t = time.perf_counter()
        r = label_faces(g.mesh, g.spec.category)
        dt = time.perf_counter() - t
        a = g.mesh.area_faces
        rows.append((f"{i:02d} {g.name}", float(a[r.labels == g.truth_labels].sum() / a.sum()), dt, len(g.mesh.faces)))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    rows = third_party()
    print(f"{'third-party-style mesh':48s} {'faces':>6s} {'contain':>8s} {'grasp':>8s} {'s':>6s}")
    for name, inner, outer, dt, n in rows:
        print(f"{name:48s} {n:6d} {inner:8.4f} {outer:8.4f} {dt:6.2f}")
    print(f"min cavity->contain {min(r[1] for r in rows):.4f}, min outer->graspable {min(r[2] for r in rows):.4f}")
    if args.quick:
        return
    lib = library_rows()
    print(f"\n{'library object':32s} {'faces':>6s} {'agree':>8s} {'s':>6s}")
    for name, agree, dt, n in lib:
        print(f"{name:32s} {n:6d} {agree:8.4f} {dt:6.2f}")
    agrees = np.array([r[1] for r in lib])
    times = np.array([r[2] for r in lib])
    print(f"library agreement: min {agrees.min():.4f}, mean {agrees.mean():.5f}; "
          f"seconds per object: median {np.median(times):.2f}, max {times.max():.2f}")


if __name__ == "__main__":
    main()
