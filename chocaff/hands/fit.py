"""Fitting an arm to a container: the best placement whose closed hand meets the arm's contact rule.

Why this way: a grasp only has to look held. The fitter tries the placements of
the grasp type in order (`chocaff.hands.placement`), moves the palm onto the
surface and closes every digit (`chocaff.hands.closing`), checks the result
exactly (`chocaff.hands.contact`), and keeps the best placement that meets the
arm's contact rule. Everything is deterministic: same container, same mesh.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace

import numpy as np
import trimesh

from chocaff._compat import moved
from chocaff.core.classes import Category
from chocaff.hands.closing import PalmBody, Proximity, approach, capsules, close_digit, to_object
from chocaff.hands.contact import TIP_DISTANCE, GraspMetrics, grasp_metrics, self_intersections
from chocaff.hands.model import DIGITS, HandMesh, HandModel, HandPose, arm_direction, build_hand_mesh, digit_samples
from chocaff.hands.placement import Placement, Shape, extra_placements, placements
from chocaff.hands.procedural import procedural_hand


@dataclass(frozen=True)
class FittedGrasp:
    """A right-hand grasp in its object's frame."""

    vertices: np.ndarray
    faces: np.ndarray
    fingertips: tuple[int, ...]
    pose: HandPose
    rotation: np.ndarray
    wrist: np.ndarray
    arm_direction: np.ndarray  # unit, wrist -> elbow, object frame
    placement: str
    metrics: GraspMetrics


def _rigid_points(model: HandModel) -> tuple[np.ndarray, np.ndarray]:
    """Palm and arm vertices plus the digit roots: the parts that move with the wrist."""
    hm = build_hand_mesh(model, HandPose.open(model))
    rigid = hm.vertices[hm.part <= 1]
    roots, rr = [], []
    for d in model.digits:
        roots.append(np.asarray(d.base))
        rr.append(d.radii[0])
    return np.concatenate([rigid, np.array(roots)]), np.concatenate([np.zeros(len(rigid)), rr])


@functools.lru_cache(maxsize=4)
def _palm_body(model: HandModel) -> PalmBody:
    hm = build_hand_mesh(model, HandPose.open(model))
    return PalmBody(hm.vertices[hm.part == 0])


def fit_placement(model: HandModel, container: trimesh.Trimesh, prox: Proximity, placement: Placement) -> FittedGrasp | None:
    pts, radii = _rigid_points(model)
    if placement.preshape is not None:
        for d in model.digits[1:]:
            s = digit_samples(d, placement.preshape)
            pts, radii = np.concatenate([pts, s.points]), np.concatenate([radii, s.radii])
    wrist = approach(prox, placement.rotation, placement.start, placement.approach, pts, radii)
    if wrist is None:
        return None
    rot = placement.rotation
    pose = HandPose.open(model)
    angles = list(pose.angles)
    body = _palm_body(model) if model.palm_is_obstacle else None
    for name in ("index", "middle", "ring", "little"):
        k = DIGITS.index(name)
        angles[k], _, _ = close_digit(prox, rot, wrist, model.digits[k], start=placement.preshape, body=body,
                                       skin=model.digit_skin(k, model.digits[k]))
    pose = HandPose(tuple(angles))
    obstacles = capsules(model, rot, wrist, pose, ("index", "middle", "ring", "little"))
    chosen = None
    for variant in range(1 + len(model.thumb_variants)):
        thumb_angles, touched, free = close_digit(prox, rot, wrist, model.thumb(variant), obstacles, body=body,
                                                   skin=model.digit_skin(0, model.thumb(variant)))
        if free and (touched or chosen is None):
            chosen = (variant, thumb_angles)
            if touched:
                break
    if chosen is None:
        chosen = (0, model.digits[0].start)
    angles[0] = chosen[1]
    pose = HandPose(tuple(angles), pose.wrist_flex, pose.wrist_deviation, thumb_variant=chosen[0])
    hm: HandMesh = build_hand_mesh(model, pose)
    verts = to_object(rot, wrist, hm.vertices)
    # fingertip marker: the vertex of each distal hemisphere nearest the container
    tips = []
    for region in hm.tip_regions:
        tips.append(int(region[np.argmin(prox.distance(verts[region]))]))
    metrics = grasp_metrics(container, verts, tips, rule=model.contact_rule)
    return FittedGrasp(
        vertices=verts,
        faces=hm.faces,
        fingertips=tuple(tips),
        pose=pose,
        rotation=rot,
        wrist=wrist,
        arm_direction=rot @ arm_direction(pose, model.forearm),
        placement=placement.label,
        metrics=metrics,
    )


def fit_grasp(
    container: trimesh.Trimesh, category: Category, grasp_type: str, model: HandModel | None = None, *, strict: bool = True
) -> FittedGrasp:
    """The best right-hand grasp of `grasp_type` on `container` (object frame, metres).

    `model`: the arm (default: the procedural arm, as in chocaff 0.2). Raises ValueError when no
    candidate placement meets its contact rule (`strict`; else the best candidate is returned, for
    inspection).
    """
    model = model or procedural_hand()
    rule = model.contact_rule
    shape = Shape(float(container.vertices[:, 2].max()), Category.parse(category), np.asarray(container.vertices))
    prox = Proximity(container)
    best: FittedGrasp | None = None
    best_key = None
    tried = 0
    for placement in placements(model, shape, grasp_type):
        fit = fit_placement(model, container, prox, placement)
        tried += 1
        if fit is None:
            continue
        m = fit.metrics
        thumb = m.tip_distances[0] <= TIP_DISTANCE
        key = (m.valid, min(m.n_tips, 5), thumb, -m.max_penetration)
        if rule.no_self_intersection and (best_key is None or key > best_key):
            # skinned creases can fold through each other: checked only for a would-be winner (0.4 s)
            m = replace(m, self_intersections=len(self_intersections(fit.vertices, fit.faces)))
            fit = replace(fit, metrics=m)
            key = (m.valid, min(m.n_tips, 5), thumb, -m.max_penetration)
        if best_key is None or key > best_key:
            best, best_key = fit, key
        if rule.good_enough(m, thumb):
            break
    else:
        if rule.wider_search and (best is None or not best.metrics.valid):
            for placement in extra_placements(model, shape, grasp_type):  # hard cases: a wider search
                fit = fit_placement(model, container, prox, placement)
                tried += 1
                if fit is None or not fit.metrics.valid:
                    continue
                m = fit.metrics
                if rule.no_self_intersection:
                    m = replace(m, self_intersections=len(self_intersections(fit.vertices, fit.faces)))
                if m.valid:
                    best = replace(fit, metrics=m)
                    break
    if best is None or (strict and not best.metrics.valid):
        detail = "" if best is None else f" (best: {best.metrics})"
        raise ValueError(f"no {grasp_type} grasp meets the contact rule after {tried} placements{detail}")
    return best


# 0.2 kept the placements, the closing and the contact checks here: their names answer for one release, with a
# warning (`alignment_angle` is now `chocaff.hands.alignment.forearm_alignment`).
__getattr__ = moved(__name__, "chocaff.hands.contact", "chocaff.hands.placement", "chocaff.hands.closing",
                    "chocaff.hands.alignment", renames={"alignment_angle": "forearm_alignment"})
