"""Rendered labels, masks and depth against an independent oracle: a CPU ray caster (tests/raycast_oracle.py).

The oracle shares no code with what it checks: no OpenGL, no chocaff pose maths, no chocaff readers. It
places the meshes from the annotation JSON by CHOC-FORMAT.md's stated conventions and casts one embree ray
per pixel centre. Compared on 144 new mixed-reality frames (`chocaff render`: label, affordance, mask, depth,
amodal; boxes, nonstems, stems; left and right hands; bottom, natural and top grasps; table-top frames;
objects clipped by the image border) and on `chocaff render --choc` over the generated CHOC root twice: with
`--convention none`, and on a copy whose box annotations carry `flip_box` and whose objects are moved onto
the image border.

Pass rule: >= 99.9 % of all compared pixels agree, and every disagreeing pixel lies on an edge: moving its
sample point by 1/64 pixel (the rasteriser resolves 1/256) changes what the oracle sees there, or (a surface
seen exactly edge-on, which float32 ray tests miss) the oracle sees an edge within one pixel and the rendered
value on its other side. Measured: 99.9989 % of 13.8 M pixels on the new frames (155 disagreeing, 3 of them
by the second rule), 99.9995 % and 99.9994 % of 5.5 M on the two `--convention none` / flip_box runs; `-s`
prints the figures.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

import raycast_oracle as ro
from chocaff.choc.layout import frame_path
from chocaff.core.assets import cad_labels_dir
from chocaff.core.camera import CHOC_INTRINSICS
from chocaff.core.images import read_image
from chocaff.dataset.reader import open_dataset

PHOTOS = Path(__file__).parent / "data" / "backgrounds"  # test photos with their own tables (not the default set)

SIZE = (160, 120)
#: Four boxes, four nonstems, four stems of the bundled library (categories asserted below).
OBJECTS = (0, 4, 6, 10, 1, 7, 29, 37, 2, 5, 11, 23)
BACKGROUNDS = ("000000.png", "000003.png")
FRAMES_PER_PAIR = 6
MIN_AGREEMENT = 0.999
EDGE_MARGIN_PX = 1.0 / 64.0
DEPTH_TOL_MM = 1  # the renderer's float depth and the oracle's both round to whole millimetres
CAMERA = ro.Camera.choc(*SIZE)


@dataclass
class Tally:
    """Pixels compared and disagreements per output kind, plus any disagreement off an edge."""

    pixels: dict[str, int] = field(default_factory=dict)
    wrong: dict[str, int] = field(default_factory=dict)
    grazing: int = 0  # disagreements explained by the neighbourhood rule only (see raycast_oracle.beside_an_edge)
    off_edge: list[str] = field(default_factory=list)
    explain: bool = True  # False: only count disagreements

    def add(self, kind: str, frame: str, bad: np.ndarray, parts: list, seen: "list[np.ndarray]",
            rendered: "tuple[np.ndarray, np.ndarray] | None" = None) -> None:
        """`bad`: disagreeing pixels of one image; `seen`: the oracle's class/instance images of the same
        scene; `rendered`: (rendered, expected) for categorical images."""
        self.pixels[kind] = self.pixels.get(kind, 0) + bad.size
        self.wrong[kind] = self.wrong.get(kind, 0) + int(bad.sum())
        if bad.any() and self.explain:
            px = np.argwhere(bad)
            jitter = ro.on_edge(CAMERA, parts, px, EDGE_MARGIN_PX, DEPTH_TOL_MM / 1000.0)
            beside = ro.beside_an_edge(seen, px, rendered)
            self.grazing += int((beside & ~jitter).sum())
            self.off_edge += [f"{frame} {kind} pixel (row {r}, col {c})" for r, c in px[~(jitter | beside)]]

    def agreement(self) -> float:
        return 1.0 - sum(self.wrong.values()) / sum(self.pixels.values())

    def check(self, what: str) -> None:
        share = self.agreement()
        per_kind = ", ".join(f"{k} {1 - self.wrong[k] / self.pixels[k]:.5%}" for k in sorted(self.pixels))
        print(f"\noracle agreement, {what}: {share:.5%} of {sum(self.pixels.values())} pixels ({per_kind}); "
              f"{sum(self.wrong.values())} disagreeing pixels ({self.grazing} by the neighbourhood rule only), "
              f"{len(self.off_edge)} off an edge")
        assert share >= MIN_AGREEMENT, per_kind
        assert not self.off_edge, self.off_edge[:20]


def _object(object_id: int) -> ro.ObjectModel:
    (path,) = cad_labels_dir().glob(f"{object_id:04d}_*.usd*")
    obj = ro.read_labelled_usd(str(path))
    assert obj.object_id == object_id
    return obj


def _parts(annotation: dict, *, convention: str = "choc", with_hand: bool = True) -> list:
    world_from_object, world_from_hand = ro.placements(annotation, convention=convention)
    parts = [ro.object_part(_object(annotation["object_id"]), world_from_object)]
    if with_hand and world_from_hand is not None:
        glb = cad_labels_dir() / "grasps" / "meshes" / f"{annotation['grasp_id']:04d}.glb"
        parts.append(ro.hand_part(ro.read_grasp_glb(str(glb)), world_from_hand))
    return parts


def _annotation(root: Path, index: str) -> dict:
    return json.loads(frame_path(root, "annotations", index).read_text())


def _touches_border(image: np.ndarray) -> bool:
    return bool(image[0].any() or image[-1].any() or image[:, 0].any() or image[:, -1].any())


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    from chocaff.render.config import RenderConfig, RunOptions
    from chocaff.render.new import run_new_full

    out = tmp_path_factory.mktemp("oracle") / "new"
    cfg = RenderConfig(seed=11, frames_per_pair=FRAMES_PER_PAIR, table_top_fraction=0.15,
                       intrinsics=CHOC_INTRINSICS.with_size(*SIZE), max_clip=0.35, randomise=False,
                       object_ids=OBJECTS, backgrounds=PHOTOS, background_names=BACKGROUNDS,
                       distractors=False, second_hand=False)  # the oracle draws object + arm
    run = run_new_full(cfg, RunOptions(out=out, workers=2, progress=False, contact_sheet=False))
    assert not run.result.failures
    return out, open_dataset(out)


def test_new_frames_agree_with_the_ray_caster(generated):
    out, ds = generated
    records = ds.all_records()
    assert len(records) == len(OBJECTS) * len(BACKGROUNDS) * FRAMES_PER_PAIR
    tally = Tally()
    clipped = 0
    for r in records:
        a = _annotation(out, r.index)
        parts = _parts(a)
        cat_value = ro.MASK_BY_CATEGORY[_object(a["object_id"]).category]
        full = ro.cast(CAMERA, parts)
        alone = ro.cast(CAMERA, parts[:1]) if len(parts) > 1 else full
        mask = np.select([full.instance == 2, full.instance == 1], [ro.MASK_HAND, cat_value], 0)
        depth_mm = np.rint(full.depth_m * 1000.0).astype(np.int64)
        got_depth = ds.read(r, "depth").astype(np.int64)
        got_depth = got_depth[..., 0] if got_depth.ndim == 3 else got_depth
        seen, seen_alone = [full.cls, full.instance], [alone.cls]
        for kind, expected, scene, view in (("label", full.cls, parts, seen), ("mask", mask, parts, seen),
                                            ("affordance", alone.cls, parts[:1], seen_alone),
                                            ("amodal", np.where(alone.cls > 0, cat_value, 0), parts[:1], seen_alone)):
            got = ds.read(r, kind)
            tally.add(kind, r.index, got != expected, scene, view, (got, expected))
        tally.add("depth", r.index, ((got_depth > 0) != (depth_mm > 0)) | (np.abs(got_depth - depth_mm) > DEPTH_TOL_MM),
                  parts, seen)
        clipped += _touches_border(alone.cls)
    # what the frames cover (else the comparison proves less than it claims)
    hand = [r for r in records if r.grasp_id is not None]
    assert {r.category for r in records} == {"box", "nonstem", "stem"}
    assert {(r.hand_side, r.grasp_type) for r in hand} == {(s, t) for s in ("right", "left")
                                                            for t in ("bottom", "natural", "top")}
    assert len(hand) < len(records)  # table-top frames too
    assert clipped >= 10, clipped
    tally.check(f"{len(records)} new frames at {SIZE[0]}x{SIZE[1]} ({clipped} clipped by the border)")


def _render_choc(root: Path, out: Path, *extra: str) -> object:
    from typer.testing import CliRunner

    from chocaff.cli import app

    res = CliRunner().invoke(app, ["render", "--choc", str(root), "--labels", str(cad_labels_dir()), "--out", str(out),
                                   "--protocol", "default", "--no-images", "--workers", "1", "--no-progress", *extra])
    assert res.exit_code == 0, res.output
    return open_dataset(out)


def _compare_choc(tally: Tally, root: Path, ds, *, convention: str) -> None:
    for r in ds.all_records():
        a = _annotation(root, r.index)
        parts = _parts(a, convention=convention, with_hand=False)
        alone = ro.cast(CAMERA, parts)
        hand = read_image(frame_path(root, "mask", r.index), mode="grey") == ro.MASK_HAND  # CHOC-AFF's rule
        label = np.where(hand, ro.ARM, alone.cls)
        for kind, expected in (("affordance", alone.cls), ("label", label)):
            got = ds.read(r, kind)
            tally.add(kind, r.index, got != expected, parts, [alone.cls, label], (got, expected))


def test_render_choc_convention_none_agrees_with_the_ray_caster(generated, tmp_path):
    root, source = generated
    ds = _render_choc(root, tmp_path / "none", "--convention", "none")
    assert len(ds.all_records()) == len(source.all_records())
    tally = Tally()
    _compare_choc(tally, root, ds, convention="none")
    tally.check("render --choc --convention none")
    # the comparison can fail for the right reason: the same outputs against the CHOC convention disagree
    wrong = Tally(explain=False)
    _compare_choc(wrong, root, ds, convention="choc")
    assert sum(wrong.wrong.values()) > 20 * max(1, sum(tally.wrong.values()))


def _flipped_and_clipped_root(src: Path, dst: Path) -> tuple[int, int]:
    """A copy of a CHOC root (hard links) whose hand-held boxes carry flip_box and every third object is moved
    so its origin projects onto one of the four image borders. Returns (flipped, moved)."""
    shutil.copytree(src / "mixed-reality", dst / "mixed-reality", copy_function=os.link,
                    ignore=shutil.ignore_patterns("annotations"))
    flipped = moved = 0
    for n, path in enumerate(sorted((src / "mixed-reality" / "annotations").rglob("*.json"))):
        a = json.loads(path.read_text())
        if a["grasp_id"] is not None and _object(a["object_id"]).category == "box":
            a["flip_box"] = True
            flipped += 1
        if n % 3 == 0:
            x, y, z = a["location_xyz"]
            half_w, half_h = CAMERA.cx / CAMERA.fx * y, CAMERA.cy / CAMERA.fy * y  # view half-extents at depth y
            x, z = [(-half_w, z), (half_w, z), (x, -half_h), (x, half_h)][(n // 3) % 4]
            a["location_xyz"] = [x, y, z]
            moved += 1
        target = dst / path.relative_to(src)
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(json.dumps(a))
    return flipped, moved


def test_render_choc_flip_box_and_border_agree_with_the_ray_caster(generated, tmp_path):
    src, _ = generated
    root = tmp_path / "root"
    flipped, moved = _flipped_and_clipped_root(src, root)
    assert flipped >= 20 and moved >= 40
    ds = _render_choc(root, tmp_path / "aff")
    tally = Tally()
    _compare_choc(tally, root, ds, convention="choc")
    clipped = sum(_touches_border(ds.read(r, "affordance")) for r in ds.all_records())
    assert clipped >= moved
    tally.check(f"render --choc, {flipped} flipped boxes, {clipped} objects on the border")
