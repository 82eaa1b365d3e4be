"""Property: whatever a run folder's JSON or images hold, no command prints a traceback or writes outside its output.

hypothesis mutates one field of a manifest row, the dataset card, a background photo's JSON or a CHOC
annotation (any JSON value, path-traversal strings included), or damages one image file (truncated,
garbage, a decompression-bomb header, the wrong size), then runs check, crop, split, export and preview on
the dataset and the background/annotation readers on their files. Every failure must be a one-line user
error, and no file outside the dataset and the command's own output may appear or change. Bounded
(derandomised, 12 examples) so it stays well under a minute.
"""

from __future__ import annotations

import json
import os
import shutil
import struct
import tempfile
import zlib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from _dataset_factory import build_dataset
from chocaff.choc.poses import Annotation, read_annotation, write_annotation
from chocaff.cli import app
from chocaff.core.errors import USER_ERRORS
from chocaff.core.images import write_png
from chocaff.scene.backgrounds import read_backgrounds

ESCAPES = ["../../outside.png", "/etc/passwd", "training/../../../x.png", "", ".", "..", "training/rgb/../../..",
           "C:\\x.png", "\x00", "dropped", "../x"]
json_scalars = st.one_of(st.none(), st.booleans(), st.integers(-2**63, 2**63), st.floats(allow_nan=False),
                         st.sampled_from(ESCAPES), st.text(max_size=8))
json_values = st.recursive(json_scalars, lambda inner: st.lists(inner, max_size=3)
                           | st.dictionaries(st.text(max_size=5), inner, max_size=3), max_leaves=6)


def _bomb() -> bytes:
    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 30000, 30000, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(b"\0" * 10000)) + chunk(b"IEND", b""))


@pytest.fixture(scope="module")
def template(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("fuzz-template")
    build_dataset(root / "ds")
    bgs = root / "bgs"
    bgs.mkdir()
    write_png(bgs / "000000.png", np.random.default_rng(0).integers(0, 256, (48, 64, 3), dtype=np.uint8))
    (bgs / "000000.json").write_text(json.dumps({"licence": "CC0", "source": "test",
                                                 "support_plane": {"camera_height_m": 0.5, "camera_pitch_deg": 20,
                                                                   "rows": [0.5, 1.0]}}))
    write_annotation(root / "ann.json", Annotation(background_id="000000.png", flip_box=False, grasp_id=3,
                                                   location_xyz=(0.0, 0.5, 0.0), pose_quaternion_wxyz=(1, 0, 0, 0),
                                                   object_id=0, initial_rotation=0.5))
    return root


def _set(doc, path: list, value):
    """doc with doc[path...] = value (lists indexed modulo their length, missing dict keys added)."""
    if not path:
        return value
    key, rest = path[0], path[1:]
    if isinstance(doc, list) and doc:
        i = int(key) % len(doc) if isinstance(key, int) else 0
        doc[i] = _set(doc[i], rest, value)
    elif isinstance(doc, dict):
        k = key if isinstance(key, str) else (sorted(doc)[key % len(doc)] if doc else "x")
        doc[k] = _set(doc.get(k), rest, value)
    return doc


mutation = st.one_of(
    st.tuples(st.just("manifest"), st.sampled_from(["training", "validation"]), st.integers(0, 3),
              st.one_of(st.integers(0, 20), st.sampled_from(["files", "sha256", "split", "index", "class_pixels",
                                                                 "bbox_xywh", "pose", "extra", "category"])),
              st.one_of(st.none(), st.sampled_from(["rgb", "label", "mask", "depth"])), json_values),
    st.tuples(st.just("card"), st.one_of(st.integers(0, 30), st.sampled_from(["splits", "sha256", "counts",
                                                                              "protocol", "config", "completion"])),
              st.one_of(st.none(), st.integers(0, 5), st.sampled_from(["source", "training", "name"])), json_values),
    st.tuples(st.just("background_json"), st.sampled_from(["support_plane", "licence", "camera_height_m"]),
              st.one_of(st.none(), st.sampled_from(["camera_height_m", "camera_pitch_deg", "rows"])), json_values),
    st.tuples(st.just("annotation"), st.sampled_from(["background_id", "flip_box", "grasp_id", "location_xyz",
                                                      "object_id", "pose_quaternion_wxyz", "initial_rotation"]),
              json_values),
    st.tuples(st.just("image"), st.sampled_from(["ds/training/rgb/000001.png", "ds/validation/label/000003.png",
                                                 "ds/training/depth/000002.png", "ds/validation/mask/000004.png",
                                                 "bgs/000000.png"]),
              st.sampled_from(["truncate", "garbage", "bomb", "wrong-size", "flip"]), st.integers(0, 10_000)),
)


def _mutate(root: Path, m: tuple) -> None:
    kind = m[0]
    if kind == "manifest":
        _, split, row, field, sub, value = m
        path = root / "ds" / split / "manifest.jsonl"
        rows = [json.loads(s) for s in path.read_text().splitlines()]
        rows[row % len(rows)] = _set(rows[row % len(rows)], [field] + ([sub] if sub else []), value)
        path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    elif kind == "card":
        _, field, sub, value = m
        path = root / "ds" / "dataset.json"
        path.write_text(json.dumps(_set(json.loads(path.read_text()), [field] + ([sub] if sub is not None else []), value)))
    elif kind == "background_json":
        _, field, sub, value = m
        path = root / "bgs" / "000000.json"
        path.write_text(json.dumps(_set(json.loads(path.read_text()), [field] + ([sub] if sub else []), value)))
    elif kind == "annotation":
        _, field, value = m
        path = root / "ann.json"
        path.write_text(json.dumps(_set(json.loads(path.read_text()), [field], value)))
    else:
        _, rel, how, n = m
        path = root / rel
        data = path.read_bytes()
        new = {"truncate": data[: n % max(len(data), 1)], "garbage": os.urandom(n % 3000 + 1), "bomb": _bomb(),
               "flip": data[: n % len(data)] + bytes([data[n % len(data)] ^ 0xFF]) + data[n % len(data) + 1 :]}.get(how)
        if how == "wrong-size":
            write_png(path, np.zeros((7, 9, 3), np.uint8))
        else:
            path.write_bytes(new)


def _snapshot(root: Path, skip: set[str]) -> dict[str, tuple[int, int]]:
    out = {}
    for dirpath, dirs, files in os.walk(root):
        rel = os.path.relpath(dirpath, root)
        if rel.split(os.sep)[0] in skip:
            dirs[:] = []
            continue
        for f in files:
            st_ = os.lstat(os.path.join(dirpath, f))
            out[os.path.join(rel, f)] = (st_.st_size, st_.st_mtime_ns)
    return out


def _run(args: list[str]) -> None:
    res = CliRunner().invoke(app, args)
    exc = res.exception
    assert "Traceback" not in res.output, (args, res.output)
    if exc is not None and not isinstance(exc, (SystemExit, *USER_ERRORS)):
        raise exc  # would be a traceback for the user
    if isinstance(exc, USER_ERRORS):
        assert "\n" not in str(exc), (args, str(exc))


@settings(max_examples=12, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(m=mutation)
def test_no_command_prints_a_traceback_or_writes_outside_its_output(template: Path, m: tuple) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        box = Path(tmp) / "box"
        shutil.copytree(template, box, symlinks=True)
        (box / "outside.png").write_bytes(b"precious")  # what an escaping path would reach
        _mutate(box, m)
        before = _snapshot(box, {"ds", "out"})
        ds = str(box / "ds")
        _run(["check", ds, "--no-progress"])
        _run(["crop", ds, "--out", str(box / "out" / "crops"), "--size", "16", "--no-progress"])
        _run(["export", ds, "-o", str(box / "out" / "coco.json"), "--no-progress"])
        _run(["preview", ds, "-o", str(box / "out" / "sheet.png"), "-n", "2", "--tile-width", "32"])
        _run(["split", ds, "--protocol", "default"])
        for read in (lambda: read_backgrounds(box / "bgs", size=(64, 48)), lambda: read_annotation(box / "ann.json")):
            try:
                read()
            except USER_ERRORS as exc:
                assert "\n" not in str(exc)
        assert _snapshot(box, {"ds", "out"}) == before, m
