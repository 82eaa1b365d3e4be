"""Other containers and a second arm as clutter, on real renders of small frames.

Oracles that are not the code under test: the frames are rebuilt from the manifest's recorded draws with the
public pose functions and an independent label render (not the job's `_label_views`); 3D clearance is measured
with trimesh (even surface samples and closest points on the other mesh, not chocaff's k-d tree gap test);
"labels change only by occlusion" compares the frame with a render of the held object and arm alone, by depth.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image

from chocaff.choc.poses import read_annotation, world_from_hand, world_from_object, world_to_camera
from chocaff.core.assets import backgrounds_dir, cad_labels_dir
from chocaff.core.camera import CHOC_INTRINSICS
from chocaff.core.classes import MASK_HAND
from chocaff.scene import distractors as D

K = CHOC_INTRINSICS.with_size(320, 240)
ROOMS = backgrounds_dir()  # the default set; its room views have a "virtual" support plane
OBJECTS = (0, 1, 3, 7)  # cereal box, two mugs, a cup: open and closed containers


def _rows(out: Path) -> list[dict]:
    return sorted((json.loads(line) for p in out.glob("*/manifest.jsonl") for line in p.read_text().splitlines()),
                  key=lambda r: r["index"])


def _run(out: Path, **kw):
    from chocaff.render.config import RenderConfig, RunOptions
    from chocaff.render.new import run_new_full
    from chocaff.scene.backgrounds import read_backgrounds

    names = tuple(b.name for b in read_backgrounds(ROOMS, size=(K.width, K.height)) if b.surface == "virtual")[:2]
    run_keys = {"workers", "resume"}
    cfg = RenderConfig(backgrounds=ROOMS, background_names=names, object_ids=OBJECTS, frames_per_pair=1,
                       intrinsics=K, protocol="choc_aff", seed=9, table_top_fraction=0.5,
                       **{k: v for k, v in kw.items() if k not in run_keys})
    run = run_new_full(cfg, RunOptions(out=out, progress=False, contact_sheet=False,
                                       **{k: v for k, v in kw.items() if k in run_keys}))
    assert not run.result.failures
    return run


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    from renderers.label_renderer import process_renderer

    base = tmp_path_factory.mktemp("clutter")
    _run(base / "aff", distractor_labels="affordance", workers=1)
    _run(base / "bg", distractor_labels="background", workers=2)
    yield base / "aff", base / "bg"
    process_renderer(K).close()  # the rebuild renders' GL context: leave none behind for later tests' jobs


def _scenes(out: Path):
    """(row, _Scene) for every frame of the run, sharing one mesh cache."""
    cache: dict = {}
    for row in _rows(out):
        yield row, _Scene(out, row, cache)


def _png(out: Path, rel: str) -> np.ndarray:
    return np.asarray(Image.open(out / rel))


class _Scene:
    """One frame rebuilt from its manifest row: every mesh placed in the CHOC world, from the recorded draws."""

    def __init__(self, out: Path, row: dict, cache: dict):
        from chocaff.hands.grasps import read_grasp_mesh
        from chocaff.mesh.label_library import read_label_library
        from chocaff.mesh.usd_io import read_labelled_usd
        from chocaff.scene.backgrounds import read_backgrounds

        if "lib" not in cache:
            cache["lib"] = read_label_library(cad_labels_dir())
            cache["bg"] = {b.name: b for b in read_backgrounds(ROOMS, size=(K.width, K.height))}

        def obj(oid):
            if ("o", oid) not in cache:
                cache["o", oid] = read_labelled_usd(cache["lib"].path_for(oid))
            return cache["o", oid]

        def hand(gid):
            if ("g", gid) not in cache:
                cache["g", gid] = read_grasp_mesh(gid)
            return cache["g", gid]

        self.a = a = read_annotation(out / row["extra"]["choc_files"]["annotations"])
        bg = cache["bg"][row["background"]]
        h, pitch = bg.camera_height_m, bg.camera_pitch_deg
        self.held = obj(a.object_id)
        self.world = {"held": (self.held, world_from_object(a))}
        if a.grasp_id is not None:
            self.arm = hand(a.grasp_id)
            self.world["arm"] = (self.arm, world_from_hand(a))
        self.everyday = [D.DistractorDraw(j["kind"], tuple(j["size_m"]), tuple(j["colour"]), j["right_m"],
                                          j["forward_m"], j["yaw_deg"]) for j in row["extra"].get("distractors", [])]
        self.containers = [D.ContainerDraw(**j) for j in row["extra"].get("distractor_containers", [])]
        self.second = row["extra"].get("second_hand")
        for i, d in enumerate(self.everyday):
            self.world[f"e{i}"] = (D.distractor_mesh(d), D.world_from_distractor(d, h, pitch))
        for i, d in enumerate(self.containers):
            self.world[f"c{i}"] = (obj(d.object_id), D.world_from_distractor(d, h, pitch))
        if self.second is not None:
            d = D.SecondHandDraw(**self.second)
            mesh = hand(d.grasp_id)
            self.world["second"] = (mesh, D.world_from_second_hand(d, mesh.vertices, h, pitch))

    def render(self, names, *, own_labels: bool):
        """Labels/instance/depth of the named meshes; instance = position in `names` + 1."""
        from renderers.label_renderer import RenderItem, process_renderer

        items = []
        for i, name in enumerate(names):
            mesh, pose = self.world[name]
            cls = None if name == "held" or (name.startswith("c") and own_labels) else (
                3 if name in ("arm", "second") else 0)
            key = f"test:{name}:{id(mesh)}"
            items.append(RenderItem(key, mesh, world_to_camera(pose), cls, i + 1))
        return process_renderer(K).render(items, outputs=("labels", "depth", "instance"))


def test_recorded_draws_reproduce_the_frame_and_the_second_arm_is_arm(runs):
    aff, _ = runs
    seen = {"containers": 0, "second": 0, "second_px": 0, "container_px": 0}
    for row, s in _scenes(aff):
        names = list(s.world)
        full = s.render(names, own_labels=True)
        label = _png(aff, row["files"]["label"])
        mask = _png(aff, row["files"]["mask"])
        assert np.array_equal(full.labels, label), row["index"]  # the recorded draws are the frame
        inst = {n: full.instance == i + 1 for i, n in enumerate(names)}
        none = np.zeros(label.shape, bool)
        hand_px = inst.get("arm", none) | inst.get("second", none)
        assert np.array_equal(mask == MASK_HAND, hand_px), row["index"]
        seen["containers"] += len(s.containers)
        if "second" in inst:
            seen["second"] += 1
            px = inst["second"]
            seen["second_px"] += int(px.sum())
            assert (label[px] == 3).all() and (mask[px] == MASK_HAND).all()
        for i in range(len(s.containers)):
            px = inst[f"c{i}"]
            seen["container_px"] += int(px.sum())
            # --distractor-labels affordance: a container's visible faces are graspable/contain in `label` ...
            assert set(np.unique(label[px])) <= {1, 2}
            # ... while the CHOC root describes the held object only
            assert (mask[px] == 0).all() and (_png(aff, row["files"]["affordance"])[px] == 0).all()
    assert seen["containers"] >= 4 and seen["container_px"] > 0
    assert seen["second"] >= 1 and seen["second_px"] > 0


def test_clutter_never_overlaps_anything_in_3d(runs):
    checked = 0
    for row, s in _scenes(runs[0]):
        placed = {}
        for name, (mesh, pose) in s.world.items():
            m = (mesh.mesh if hasattr(mesh, "labels") else mesh).copy()
            m.apply_transform(pose)
            placed[name] = m
        clutter = [n for n in placed if n[0] in "ec" or n == "second"]
        for a in clutter:
            pts, _ = trimesh.sample.sample_surface_even(placed[a], 3000, seed=1)
            pts = np.concatenate([pts, placed[a].vertices])
            for b in placed:
                if b == a:
                    continue
                lo, hi = placed[b].bounds
                near = pts[((pts > lo - 0.01) & (pts < hi + 0.01)).all(axis=1)]  # farther ones are > 1 cm away
                if len(near):
                    _, dist, _ = trimesh.proximity.closest_point(placed[b], near)
                    # the placer keeps 2 cm between its surface samples (6 mm apart): surfaces stay > 1 cm apart
                    assert dist.min() > 0.01, (row["index"], a, b, dist.min())
                if b in ("held", "arm") and placed[b].is_volume:  # and nothing sits inside a closed one
                    assert not placed[b].contains(placed[a].vertices).any()
            checked += 1
    assert checked >= 6


def test_held_object_labels_change_only_where_clutter_is_in_front(runs):
    aff, _ = runs
    occluded = 0
    for row, s in _scenes(aff):
        clutter = [n for n in s.world if n not in ("held", "arm")]
        if not clutter:
            continue
        base = [n for n in ("held", "arm") if n in s.world]
        alone = s.render(base, own_labels=True)
        only = s.render(clutter, own_labels=True)
        label = _png(aff, row["files"]["label"])
        changed = label != alone.labels
        in_front = (only.instance > 0) & ((alone.instance == 0) | (only.depth < alone.depth))
        assert not (changed & ~in_front).any(), row["index"]
        held = alone.instance == 1
        occluded += int((changed & held).sum())
        # the held object's own pixels with nothing in front keep their label (also where clutter is behind it)
        keep = held & ~in_front
        assert (label[keep] == alone.labels[keep]).all()
    assert occluded > 0  # the occluding case is exercised (seed chosen so that clutter stands in front)


def test_label_mode_changes_only_label_and_any_worker_count_gives_the_same_bytes(runs):
    from chocaff.dataset.check import check_dataset

    aff, bg = runs
    ra, rb = _rows(aff), _rows(bg)
    assert [r["index"] for r in ra] == [r["index"] for r in rb]
    differ = 0
    for x, y in zip(ra, rb):
        assert x["extra"].get("distractor_containers") == y["extra"].get("distractor_containers")
        assert x["extra"].get("second_hand") == y["extra"].get("second_hand")
        # 1 vs 2 workers, either mode: the same bytes (rgb included: photo-lit frames take their light from the
        # bare photo, not from the frame's cloth-painted one, so a worker's frame order cannot change it)
        for kind in ("rgb", "mask", "affordance", "depth", "amodal"):
            assert x["sha256"][kind] == y["sha256"][kind], (x["index"], kind)
        la, lb = _png(aff, x["files"]["label"]), _png(bg, y["files"]["label"])
        mask = _png(aff, x["files"]["mask"])
        # background mode: the held object's labels only (label agrees with affordance where the mask shows it)
        obj = (mask != 0) & (mask != MASK_HAND)
        assert np.array_equal(la[obj], lb[obj]) and set(np.unique(lb[~obj & (lb != 3)])) <= {0}
        differ += int((la != lb).sum())
        if x["extra"].get("distractor_containers"):
            assert x["extra"]["distractor_labels"] == "affordance" and y["extra"]["distractor_labels"] == "background"
    assert differ > 0
    for root in (aff, bg):  # `check` accepts both (it compares label with affordance on the held object)
        report = check_dataset(root)
        assert report.ok, [str(e) for e in report.errors]
    card = json.loads((aff / "dataset.json").read_text())
    assert card["config"]["distractor_labels"] == "affordance" and card["config"]["second_hand"] is True


def test_resting_frame_lays_the_long_axis_flat_on_the_plane():
    rng = np.random.default_rng(0)
    arm = trimesh.creation.capsule(height=0.3, radius=0.04)  # long along z
    rot = trimesh.transformations.random_rotation_matrix(rng.random(3))
    arm.apply_transform(rot)
    for roll in (0.0, 73.0, 180.0):
        m = D.resting_frame(arm.vertices, roll)
        v = arm.vertices @ m[:3, :3].T + m[:3, 3]
        assert v[:, 2].min() == pytest.approx(D.SECOND_HAND_CLEARANCE_M, abs=1e-9)  # resting, just above
        ext = np.ptp(v, axis=0)
        assert ext[0] == pytest.approx(0.38, abs=2e-3) and ext[2] == pytest.approx(0.08, abs=2e-3)  # lying flat
        assert abs(np.linalg.det(m[:3, :3]) - 1) < 1e-9


def test_second_arm_lies_across_the_view():
    """The second arm lies within 40 degrees of the camera's right axis (either way), never along the line of
    sight, where foreshortening stands it up like a stump."""
    from chocaff.scene.distractors import SECOND_HAND_MAX_TURN_DEG, across_view

    for y in np.linspace(-180.0, 179.99, 721):
        turn = across_view(float(y))
        off = abs(((turn + 90.0) % 180.0) - 90.0)  # angle between the arm's axis and the right axis
        assert off <= SECOND_HAND_MAX_TURN_DEG + 1e-9, (y, turn)
    both = {round(across_view(float(y))) // 90 for y in np.linspace(-180.0, 179.99, 721)}
    assert len(both) >= 2  # both ways along the axis occur
