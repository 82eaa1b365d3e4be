"""How the labeller's cost grows with the face count, and how fast an oversized scan is refused.

    .venv/bin/python benchmarks/bench_label_scaling.py              # 3k .. 190k faces (~5 min on an idle 2-core box)
    .venv/bin/python benchmarks/bench_label_scaling.py --levels 2   # 3k .. 47k faces only
    .venv/bin/python benchmarks/bench_label_scaling.py --refuse-only

Each size is a bundled container (CHOC id 29, a cup) split `k` times by trimesh's 4-way subdivision, so the
shape stays the same while the faces grow 4x per level, like a finer scan of the same cup. Every size runs in
its own process, so peak resident memory (ru_maxrss) is that size's alone; CPU seconds (process time) are
reported next to wall seconds because the machine is shared: CPU time is what to compare across loads. The
exponent of a power-law fit of CPU time against faces says how the cost grows (1.0 = linear). Then a binary PLY
of 2,000,896 faces is written and `label-mesh`'s own entry point (`label_one`) is timed refusing it (the limit is
`chocaff.mesh.labeller.MAX_FACES`, read from the file header).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, resource, sys, time
import trimesh
from chocaff.mesh import library
from chocaff.mesh.labeller import label_faces
g = library.generate(int(sys.argv[1]))
mesh = g.mesh
for _ in range(int(sys.argv[2])):
    v, f = trimesh.remesh.subdivide(mesh.vertices, mesh.faces)
    mesh = trimesh.Trimesh(v, f, process=False)
c0, t0 = time.process_time(), time.perf_counter()
r = label_faces(mesh, g.spec.category)
print(json.dumps({"faces": len(mesh.faces), "cpu_s": round(time.process_time() - c0, 2),
                  "wall_s": round(time.perf_counter() - t0, 2),
                  "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024),
                  "contain_share": round(float((r.labels == 2).mean()), 4)}))
"""


def load() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


def scaling(object_id: int, levels: int) -> list[dict]:
    rows = []
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    for k in range(levels + 1):
        out = subprocess.run([sys.executable, "-c", CHILD, str(object_id), str(k)], capture_output=True, text=True, env=env)
        if out.returncode:
            print(out.stderr[-2000:], file=sys.stderr)
            break
        row = json.loads(out.stdout.strip().splitlines()[-1])
        rows.append(row)
        print(f"{row['faces']:>9,} faces  {row['cpu_s']:8.1f} s CPU  {row['wall_s']:8.1f} s wall  "
              f"{row['peak_rss_mb']:6,} MB peak   (load {load()})", flush=True)
    if len(rows) >= 2:
        a, b = rows[-2], rows[-1]
        exp = math.log(b["cpu_s"] / a["cpu_s"]) / math.log(b["faces"] / a["faces"])
        print(f"CPU time grows as faces^{exp:.2f} between the last two sizes")
    return rows


def refusal(n_faces: int = 2_000_896) -> float:
    sys.path.insert(0, str(ROOT))
    sys.path.insert(0, str(ROOT / "tests"))
    from test_bad_input import _binary_ply

    from chocaff.commands.label_mesh import label_one
    from chocaff.core.errors import ChocaffError

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "scan.ply"
        _binary_ply(path, n_faces)
        import chocaff.mesh.labeller  # import time (trimesh, embree) is not the refusal's
        import chocaff.mesh.meshio  # noqa: F401 - (the same)

        t0 = time.perf_counter()
        try:
            label_one(path, category="nonstem", object_id=None, up="z", unit="m", overrides_path=None)
        except ChocaffError as exc:
            dt = time.perf_counter() - t0
            print(f"{n_faces:,}-face PLY ({path.stat().st_size / 1e6:.0f} MB) refused in {dt * 1000:.1f} ms: {exc.problem[:90]}...")
            return dt
    raise SystemExit("the oversized mesh was not refused")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--object", type=int, default=29)
    ap.add_argument("--levels", type=int, default=4, help="subdivision levels: faces x4 each (4: ~190k faces)")
    ap.add_argument("--refuse-only", action="store_true")
    a = ap.parse_args()
    print(f"load before: {load()} on {os.cpu_count()} cores")
    if not a.refuse_only:
        scaling(a.object, a.levels)
    refusal()
    print(f"load after: {load()}")


if __name__ == "__main__":
    main()
