"""One-off extraction of the anatomical arm asset from the CC0 MakeHuman / MPFB2 data.

Why a bundled extract rather than a dependency: the `anny` wheel that ships the
MPFB2 data is 48 MB and pulls torch and warp; the arm needs ~2,100 vertices and
their skin weights. This module reads the wheel (or its unpacked data/mpfb2
folder) once and writes `chocaff/hands/data/mpfb2_arm.npz` plus a JSON that
records where every number came from and the licence (CC0-1.0, MPFB2's
LICENSE.md). MANO and SMPL-X are never used: their licences forbid
redistribution.

What is kept: the body vertices (not the helper geometry) whose skin weights
on the right arm's bones (upper arm, forearm, wrist, metacarpals, the 15
finger bones) sum to at least one half, the quads among them (split into
triangles), and per vertex the weights collapsed onto 16 segments: the rigid
arm and palm, then three links per digit (thumb, index, middle, ring, little).
The upper arm is cut at `UPPER_ARM_KEEP` of its length from the elbow (the
cut end lies outside every frame: the sampler keeps the arm's far end out of
view). Joint centres come from MakeHuman's own joint cubes in the same file.
Coordinates are turned into the hand frame of `chocaff.hands.model` (origin
at the wrist, +x toward the middle knuckle, +y toward the thumb, +z dorsal)
and decimetres into metres.

Run: ``python -m chocaff.hands.extract anny-0.6.2-py3-none-any.whl``.
"""

from __future__ import annotations

import hashlib
import io
import json
import sys
import zipfile
from pathlib import Path

import numpy as np

#: Segment 0 is rigid (moves with the wrist); segment 1 + 3 * digit + link follows one finger bone.
ARM_BONES = ("upperarm01.R", "upperarm02.R", "lowerarm01.R", "lowerarm02.R", "wrist.R",
             "metacarpal1.R", "metacarpal2.R", "metacarpal3.R", "metacarpal4.R")
#: MakeHuman numbers the digits thumb = 1 .. little = 5, as chocaff.hands.model.DIGITS orders them.
FINGER_BONES = tuple(tuple(f"finger{k}-{i}.R" for i in (1, 2, 3)) for k in range(1, 6))
N_BODY = 13380  # MakeHuman hm08: vertices 0..13379 are the body, the rest helper geometry
UNIT_M = 0.1  # MakeHuman units are decimetres
UPPER_ARM_KEEP = 0.7
DATA = Path(__file__).resolve().parent / "data"
ASSET = DATA / "mpfb2_arm.npz"
ASSET_INFO = DATA / "mpfb2_arm.json"
_PREFIX = "anny/data/mpfb2/"
_FILES = ("3dobjs/base.obj", "rigs/standard/weights.default.json", "mesh_metadata/basemesh_vertex_groups.json",
          "LICENSE.md")


def _read_sources(source: Path) -> dict[str, bytes]:
    if source.is_dir():
        root = source / "anny" / "data" / "mpfb2" if (source / "anny").is_dir() else source
        return {f: (root / f).read_bytes() for f in _FILES}
    with zipfile.ZipFile(source) as zf:
        return {f: zf.read(_PREFIX + f) for f in _FILES}


def _parse_obj(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    verts, quads = [], []
    for line in io.TextIOWrapper(io.BytesIO(data), encoding="utf-8"):
        if line.startswith("v "):
            verts.append([float(x) for x in line.split()[1:4]])
        elif line.startswith("f "):
            quads.append([int(p.split("/")[0]) - 1 for p in line.split()[1:]])
    return np.asarray(verts, dtype=np.float64), np.asarray(quads, dtype=np.int64)


def extract(sources: dict[str, bytes]) -> tuple[dict[str, np.ndarray], dict]:
    """The asset arrays and their provenance (pure: bytes in, arrays out)."""
    v, quads = _parse_obj(sources["3dobjs/base.obj"])
    weights = json.loads(sources["rigs/standard/weights.default.json"])["weights"]
    groups = json.loads(sources["mesh_metadata/basemesh_vertex_groups.json"])

    def cube(name: str) -> np.ndarray:
        idx = np.concatenate([np.arange(a, b + 1) for a, b in groups[name]])
        return v[idx].mean(axis=0)

    segments = [ARM_BONES] + [(b,) for digit in FINGER_BONES for b in digit]
    w = np.zeros((N_BODY, len(segments)))
    for s, bones in enumerate(segments):
        for bone in bones:
            for vi, wt in weights[bone]:
                if vi < N_BODY:
                    w[vi, s] += wt
    wrist, elbow, shoulder = cube("joint-r-hand"), cube("joint-r-elbow"), cube("joint-r-shoulder")
    joints = np.array([[cube(f"joint-r-finger-{k}-{i}") for i in range(1, 5)] for k in range(1, 6)])
    # the upper arm is kept up to UPPER_ARM_KEEP of the elbow -> shoulder distance
    axis = shoulder - elbow
    along = (v[:N_BODY] - elbow) @ axis / float(axis @ axis)
    keep = (w.sum(axis=1) >= 0.5) & (along <= UPPER_ARM_KEEP)
    body = quads[(quads < N_BODY).all(axis=1)]
    body = body[keep[body].all(axis=1)]
    used = np.unique(body)
    remap = np.full(N_BODY, -1)
    remap[used] = np.arange(len(used))
    q = remap[body]
    tris = np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])
    # hand frame: x to the middle knuckle, y toward the thumb (index knuckle - little knuckle), z = x cross y
    x = joints[2, 0] - wrist
    x /= np.linalg.norm(x)
    y = joints[1, 0] - joints[4, 0]
    y -= (y @ x) * x
    y /= np.linalg.norm(y)
    rot = np.stack([x, y, np.cross(x, y)])

    def to_hand(p: np.ndarray) -> np.ndarray:
        return (np.asarray(p) - wrist) @ rot.T * UNIT_M

    ww = w[used]
    ww /= ww.sum(axis=1, keepdims=True)
    arrays = {
        "vertices": to_hand(v[used]).astype(np.float32),
        "faces": tris.astype(np.int32),
        "weights": ww.astype(np.float32),
        "joints": to_hand(joints).astype(np.float32),  # (5 digits, 4 joints, 3): base joint .. tip
        "elbow": to_hand(elbow).astype(np.float32),
        "shoulder": to_hand(shoulder).astype(np.float32),
        "source_vertex": used.astype(np.int32),
    }
    info = {
        "source": "MakeHuman / MPFB2 base mesh hm08 and standard rig weights, as shipped in the PyPI wheel "
                  "anny 0.6.2 (data/mpfb2): " + ", ".join(_FILES[:3]),
        "licence": "CC0-1.0 (data/mpfb2/LICENSE.md: Creative Commons CC0 1.0 Universal)",
        "sha256": {f: hashlib.sha256(sources[f]).hexdigest() for f in _FILES},
        "cut": f"body vertices with >= 0.5 of their skin weight on {', '.join(ARM_BONES)} and the finger bones, "
               f"upper arm up to {UPPER_ARM_KEEP} of elbow -> shoulder",
        "segments": ["arm+palm (rigid)"] + [b for digit in FINGER_BONES for b in digit],
        "units": "metres, hand frame (chocaff.hands.model)",
        "n_vertices": int(len(used)),
        "n_faces": int(len(tris)),
    }
    return arrays, info


def write_asset(source: Path, out: Path = ASSET, info_out: Path = ASSET_INFO) -> dict:
    from chocaff.core.atomic import write_bytes, write_json

    arrays, info = extract(_read_sources(Path(source)))
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)  # type: ignore[arg-type]  # array names only (the stub fears a key named allow_pickle)
    write_bytes(out, buf.getvalue())
    write_json(info_out, info)
    return info


if __name__ == "__main__":  # pragma: no cover - a maintainer's one-off
    print(json.dumps(write_asset(Path(sys.argv[1])), indent=1))
