"""The arm meshes' file format: a minimal glTF 2.0 binary (GLB), bytes that depend only on the arrays.

Why its own writer: CHOC ships its grasp meshes as GLB, and the bundled grasp
folder must be rebuilt byte for byte (`chocaff build-grasps`), whatever the
trimesh version.
"""

from __future__ import annotations

import json
import struct

import numpy as np


def encode_glb(vertices: np.ndarray, faces: np.ndarray, base_color, *, name: str = "arm", extras: dict | None = None) -> bytes:
    """A minimal glTF 2.0 binary: one mesh, float32 positions, uint16/uint32 indices, one PBR
    material with the skin tone as base colour.

    Written by hand rather than with trimesh's exporter so the bytes depend only on
    the arrays (identical files across trimesh versions) and stay small (no normals:
    renderers derive smooth normals from the triangles).
    """
    pos = np.ascontiguousarray(vertices, dtype="<f4")
    idx_dtype, comp = ("<u2", 5123) if len(pos) < 65536 else ("<u4", 5125)
    idx = np.ascontiguousarray(faces, dtype=idx_dtype).reshape(-1)
    pos_b = pos.tobytes()
    idx_b = idx.tobytes()
    pad = (-len(idx_b)) % 4
    bin_chunk = idx_b + b"\x00" * pad + pos_b
    r, g, b = (float(c) for c in base_color)
    gltf = {
        "asset": {"version": "2.0", "generator": "chocaff.hands"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": name}],
        "meshes": [{"name": name, "primitives": [{"attributes": {"POSITION": 1}, "indices": 0, "material": 0, "mode": 4}]}],
        "materials": [
            {
                "name": "skin",
                "pbrMetallicRoughness": {"baseColorFactor": [round(r, 6), round(g, 6), round(b, 6), 1.0], "metallicFactor": 0.0,
                                         "roughnessFactor": 0.6},
                "doubleSided": False,
            }
        ],
        "buffers": [{"byteLength": len(bin_chunk)}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": len(idx_b), "target": 34963},
            {"buffer": 0, "byteOffset": len(idx_b) + pad, "byteLength": len(pos_b), "target": 34962},
        ],
        "accessors": [
            {"bufferView": 0, "componentType": comp, "count": int(idx.size), "type": "SCALAR", "max": [int(idx.max())], "min": [int(idx.min())]},
            {
                "bufferView": 1,
                "componentType": 5126,
                "count": len(pos),
                "type": "VEC3",
                "max": [float(x) for x in pos.max(0)],
                "min": [float(x) for x in pos.min(0)],
            },
        ],
    }
    if extras:
        gltf["extras"] = extras
    js = json.dumps(gltf, sort_keys=True, separators=(",", ":")).encode("utf-8")
    js += b" " * ((-len(js)) % 4)
    total = 12 + 8 + len(js) + 8 + len(bin_chunk)
    return (
        struct.pack("<III", 0x46546C67, 2, total)
        + struct.pack("<II", len(js), 0x4E4F534A)
        + js
        + struct.pack("<II", len(bin_chunk), 0x004E4942)
        + bin_chunk
    )
