"""Fitting the procedural hand to a container: place the palm, close the digits until contact.

Why this way: a grasp only has to look held. The fitter tries a short, fixed list
of hand placements per grasp type (bottom: around the lower part, forearm
pointing down; natural: around the body; top: palm over the opening, fingers
hooked over the rim), moves the palm onto the surface by sphere tracing, then
closes every digit as GraspIt's auto-grasp does: all joints turn at coupled
rates, a link that touches stops itself and the joints before it, the joints
after it keep closing. Proximity during fitting comes from a k-d tree over dense
surface samples (fast, good to a fraction of a millimetre at capsule-axis
distances); the result is then checked exactly (`grasp_metrics`: inside test by
ray parity, closest points on the triangles), and the best placement that meets
the contact rule wins. Everything is deterministic: same container, same mesh.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from chocaff.core.classes import Category
from chocaff.hands.model import (
    DIGITS,
    HandMesh,
    HandModel,
    HandPose,
    arm_direction,
    build_hand_mesh,
    default_hand,
    digit_samples,
)

#: Contact rule (issue 4, the procedural hand): >= 99 % of hand vertices less than 2 mm inside, >= 3 fingertips
#: within 5 mm. The skinned arm (issue 15) must do better: every vertex less than 2 mm inside, >= 4 fingertips,
#: and a skin that never passes through itself.
MAX_PENETRATION = 0.002
MIN_SHARE_OK = 0.99
TIP_DISTANCE = 0.005
MIN_TIPS = 3
SKINNED_MIN_TIPS = 4

#: Horizontal direction (object frame, after the alignment turn) the right forearm should point
#: to: toward the camera (-y in Blender world) and to the viewer's right. The left hand mirrors it.
RIGHT_ARM_TARGET = (0.45, -1.0)

CONTACT_GAP = 0.0007  # links stop this far from the surface
BODY_MARGIN = 0.002  # skinned digits stop this much farther from their own palm (capsule radii are conservative)
PALM_GAP = 0.0010


# ------------------------------------------------------------------------------------- proximity


class Proximity:
    """Unsigned distance to a container surface from dense samples (fitting only)."""

    def __init__(self, mesh: trimesh.Trimesh, spacing: float = 0.0012):
        count = int(np.clip(mesh.area / spacing**2, 20_000, 200_000))
        pts, _ = trimesh.sample.sample_surface(mesh, count, seed=12345)
        self.tree = cKDTree(np.concatenate([np.asarray(pts), np.asarray(mesh.vertices)]))

    def distance(self, points: np.ndarray, bound: float = 0.03) -> np.ndarray:
        """Distances, capped at `bound` (capping keeps queries of far points cheap)."""
        d, _ = self.tree.query(points, k=1, distance_upper_bound=bound)
        return np.minimum(d, bound)


def _segment_clearance(points: np.ndarray, radii: np.ndarray, a: np.ndarray, b: np.ndarray, ra: np.ndarray, rb: np.ndarray) -> np.ndarray:
    """min over capsules (a_k, b_k, ra_k, rb_k) of the gap between sphere (point, radius) and capsule."""
    ab = b - a  # (m, 3)
    ap = points[:, None, :] - a[None]  # (n, m, 3)
    denom = np.maximum((ab * ab).sum(-1), 1e-12)
    t = np.clip((ap * ab[None]).sum(-1) / denom[None], 0.0, 1.0)
    closest = a[None] + t[..., None] * ab[None]
    dist = np.linalg.norm(points[:, None, :] - closest, axis=-1)
    return (dist - (ra[None] + t * (rb - ra)[None]) - radii[:, None]).min(axis=1)


# ------------------------------------------------------------------------------------- placement


@dataclass(frozen=True)
class Placement:
    """A hand frame in object coordinates before contact: rotation (columns x_h, y_h, z_h),
    the wrist position far away, and the direction the hand moves in to meet the object."""

    rotation: np.ndarray
    start: np.ndarray
    approach: np.ndarray  # unit, the hand travels along +approach
    label: str
    #: finger angles (MCP, PIP, DIP) held while approaching, the fingers then count as part of
    #: the moving body (a hooked hand descending onto a rim); None: fingers open, not counted
    preshape: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class GraspMetrics:
    share_ok: float  # share of vertices less than MAX_PENETRATION inside
    max_penetration: float  # metres
    p99_penetration: float
    tip_distances: tuple[float, ...]  # per digit (DIGITS order), metres
    n_tips: int  # tips within TIP_DISTANCE
    self_intersections: int = 0  # mesh edges crossing a triangle of the same hand (see `self_intersections`)
    skinned: bool = False  # judged by the skinned arm's stricter rule

    @property
    def valid(self) -> bool:
        if self.skinned:
            return self.max_penetration < MAX_PENETRATION and self.n_tips >= SKINNED_MIN_TIPS and self.self_intersections == 0
        return self.share_ok >= MIN_SHARE_OK and self.n_tips >= MIN_TIPS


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


def _frame(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    return np.stack([x, y, z], axis=1)


@dataclass(frozen=True)
class _Shape:
    height: float
    category: Category
    vertices: np.ndarray

    @property
    def has_handle(self) -> bool:
        """Mug handles stick out along +x, making the shape reach farther along +x than -x."""
        v = self.vertices
        return bool(v[:, 0].max() > -v[:, 0].min() + 0.005)

    def radius(self, z0: float, z1: float) -> float:
        """Largest distance from the z axis within heights z0..z1 (x <= 0 only: mug handles stick out along +x)."""
        v = self.vertices
        sel = (v[:, 2] >= z0) & (v[:, 2] <= z1) & (v[:, 0] <= 0.0)
        if not sel.any():
            return 0.0
        return float(np.linalg.norm(v[sel, :2], axis=1).max())


def _body_extent(shape: _Shape, direction: np.ndarray, z0: float, z1: float) -> float:
    if shape.category is Category.BOX:
        v = shape.vertices
        sel = (v[:, 2] >= z0) & (v[:, 2] <= z1)
        if not sel.any():
            sel = np.ones(len(v), bool)
        return float((v[sel, :2] @ direction[:2]).max())
    return shape.radius(z0, z1)


def _wrap_placement(model: HandModel, shape: _Shape, phi: float, h: float, beta: float, label: str) -> Placement:
    """Palm on the side at azimuth `phi`, knuckle line near vertical tilted by `beta` (forearm down)."""
    e = np.array([math.cos(phi), math.sin(phi), 0.0])
    up = np.array([0.0, 0.0, 1.0])
    x0 = np.cross(up, e)
    x = math.cos(beta) * x0 + math.sin(beta) * up
    y = -math.sin(beta) * x0 + math.cos(beta) * up
    rot = _frame(x, y, e)
    knuckle_x = model.digit("middle").base[0]
    half = _body_extent(shape, x0, h - 0.01, h + 0.01)
    f = float(np.clip(1.0 - (half + 0.006) / knuckle_x, 0.35, 0.88))
    palm_ref = np.array([f * knuckle_x, 0.0, 0.0])
    centre = np.array([0.0, 0.0, h]) + e * 0.35
    start = centre - rot @ palm_ref
    return Placement(rot, start, -e, label)


def _top_placement(model: HandModel, shape: _Shape, phi: float, gamma: float, reach: float, label: str) -> Placement:
    """Palm over the top, fingers toward azimuth `phi` tipped down by `gamma`, knuckles `reach`
    beyond the rim (negative: inside it)."""
    e = np.array([math.cos(phi), math.sin(phi), 0.0])
    up = np.array([0.0, 0.0, 1.0])
    x = math.cos(gamma) * e - math.sin(gamma) * up
    z = math.sin(gamma) * e + math.cos(gamma) * up
    y = np.cross(z, x)
    rot = _frame(x, y, z)
    knuckle = np.array([model.digit("middle").base[0], 0.0, 0.0])
    rim = _body_extent(shape, e, shape.height - 0.012, shape.height + 1.0)
    target = e * (rim + reach) + up * (shape.height + 0.35)
    start = target - rot @ knuckle
    return Placement(rot, start, -up, label, preshape=TOP_PRESHAPE)


#: Hooked fingers for grasps from above.
TOP_PRESHAPE = (0.35, 0.9, 0.5)


def placements(model: HandModel, shape: _Shape, grasp_type: str, tilts: tuple[float, ...] | None = None) -> list[Placement]:
    """The candidate placements of one grasp type, in order of preference (`tilts`: other wrap tilts)."""
    H = shape.height
    out: list[Placement] = []
    cat = shape.category
    if cat is Category.BOX:
        azimuths = (0.0, math.pi, 0.5 * math.pi, -0.5 * math.pi)
    elif shape.has_handle:
        azimuths = (-0.5 * math.pi, 0.5 * math.pi, math.pi, 0.75 * math.pi, -0.75 * math.pi)
    else:  # a surface of revolution: the azimuth hardly matters
        azimuths = (-0.5 * math.pi, -0.25 * math.pi)
    if grasp_type in ("natural", "bottom"):
        if cat is Category.STEM:
            stem = _stem_range(shape)
            heights = (
                (0.5 * (stem[0] + stem[1]), stem[0] + 0.7 * (stem[1] - stem[0]))
                if grasp_type == "bottom"
                else (
                    stem[1] + 0.35 * (H - stem[1]),
                    stem[1] + 0.2 * (H - stem[1]),
                    0.5 * (stem[1] + H),
                    stem[1] - 0.012,  # fingers round the top of the stem, below the bowl
                    stem[0] + 0.6 * (stem[1] - stem[0]),
                )
            )
        elif grasp_type == "bottom":
            heights = (max(0.040, 0.22 * H), max(0.045, 0.3 * H))
        else:
            heights = (0.55 * H, 0.5 * H, 0.62 * H)
        heights = tuple(min(h, H - 0.005) for h in heights)
        tilts = tilts or ((0.55, 0.4, 0.7) if grasp_type == "bottom" else (0.35, 0.2, 0.5))
        for phi in azimuths:
            for h in heights:
                for beta in tilts:
                    out.append(_wrap_placement(model, shape, phi, h, beta, f"{grasp_type} phi={phi:.2f} h={h:.3f} beta={beta:.2f}"))
    elif grasp_type == "top":
        if cat is Category.BOX:
            tops = (0.5 * math.pi, 0.0, -0.5 * math.pi, math.pi)
        elif shape.has_handle:
            tops = (0.5 * math.pi, -0.5 * math.pi, math.pi, 0.0)
        else:
            tops = (0.5 * math.pi, 0.25 * math.pi)
        for phi in tops:
            for gamma in (0.35, 0.2, 0.5):
                for reach in (0.004, -0.006, 0.012):
                    out.append(_top_placement(model, shape, phi, gamma, reach, f"top phi={phi:.2f} gamma={gamma:.2f} reach={reach:.3f}"))
    else:
        raise ValueError(f"unknown grasp type {grasp_type!r}")
    return out


#: Fingers hooked before a wrap meets the object (the hand then closes from there): on a thin stem an open
#: hand's fingers curl past it onto the palm, a hooked hand wraps it with its fingertips.
HOOK_PRESHAPE = (0.5, 0.9, 0.5)


def extra_placements(model: HandModel, shape: _Shape, grasp_type: str) -> list[Placement]:
    """A wider grid, tried only when `placements` finds no valid grasp: more heights (the lower bowl of a
    stemmed glass included), tilts and azimuths, then the first placements again with hooked fingers
    (`HOOK_PRESHAPE`; last, so a grasp the grid finds stays as it was)."""
    H = shape.height
    out: list[Placement] = []
    azimuths = tuple(i * math.pi / 4 for i in range(-4, 4))
    if grasp_type in ("natural", "bottom"):
        fr = (0.15, 0.25, 0.35) if grasp_type == "bottom" else (0.4, 0.5, 0.6, 0.7, 0.8)
        if shape.category is Category.STEM:
            stem = _stem_range(shape)
            fr = tuple((stem[1] + f * (H - stem[1])) / H for f in ((0.05, 0.15, 0.25) if grasp_type == "bottom"
                                                                    else (0.1, 0.3, 0.45, 0.6)))
        for phi in azimuths:
            for f in fr:
                for beta in (0.1, 0.3, 0.6, 0.8):
                    h = min(f * H, H - 0.005)
                    out.append(_wrap_placement(model, shape, phi, h, beta, f"{grasp_type}+ phi={phi:.2f} h={h:.3f} beta={beta:.2f}"))
    else:
        for phi in azimuths:
            for gamma in (0.1, 0.3, 0.6):
                for reach in (0.0, 0.008, -0.012, 0.02):
                    out.append(_top_placement(model, shape, phi, gamma, reach, f"top+ phi={phi:.2f} gamma={gamma:.2f} reach={reach:.3f}"))
    if grasp_type in ("natural", "bottom"):
        out.extend(replace(p, preshape=HOOK_PRESHAPE, label=p.label + " hooked")
                   for p in placements(model, shape, grasp_type, tilts=(0.2, 0.35, 0.55)))
    return out


def _stem_range(shape: _Shape) -> tuple[float, float]:
    """Heights where a stemmed glass is thinner than 1.2 cm (the stem between foot and bowl)."""
    z = np.linspace(0.0, shape.height, 120)
    r = np.array([shape.radius(a - 0.002, a + 0.002) for a in z])
    thin = np.where((r > 0) & (r < 0.012))[0]
    if len(thin) == 0:
        return 0.2 * shape.height, 0.4 * shape.height
    return float(z[thin[0]]), float(z[thin[-1]])


# ------------------------------------------------------------------------------------- closing


def _to_obj(rot: np.ndarray, wrist: np.ndarray, pts: np.ndarray) -> np.ndarray:
    return pts @ rot.T + wrist


def _approach(prox: Proximity, rot: np.ndarray, start: np.ndarray, direction: np.ndarray, pts: np.ndarray, radii: np.ndarray) -> np.ndarray | None:
    """Sphere-trace the rigid point set along `direction` until its closest point is PALM_GAP away."""
    base = _to_obj(rot, start, pts)
    s = 0.0
    for _ in range(200):
        clear = float((prox.distance(base + s * direction) - radii).min())
        if clear <= PALM_GAP + 2e-5:
            return start + s * direction
        s += clear - PALM_GAP
        if s > 0.8:
            return None
    return start + s * direction


def _close_digit(prox, rot, wrist, digit, obstacles=None, start=None, body=None, skin=None) -> tuple[tuple[float, float, float], bool, bool]:
    """Auto-grasp one digit; returns the angles, whether its distal link ended in contact and
    whether it could start clear of the object at all. `body` (a `_Body`) makes the hand's own palm an
    obstacle too, so a digit that misses the object curls onto the palm instead of through it."""
    lower = np.asarray(digit.lower)
    upper = np.asarray(digit.upper)
    rates = np.asarray(digit.rates)

    def clearances(angles):
        s = digit_samples(digit, angles)
        p = _to_obj(rot, wrist, s.points)
        c = prox.distance(p) - s.radii
        if obstacles is not None:
            c = np.minimum(c, _segment_clearance(p, s.radii, *obstacles))
        if body is not None:
            c = np.minimum(c, body.clearance(s))
        links = s.link
        if skin is not None:  # the skinned digit's own vertices (the capsules are conservative proxies)
            pts, link = skin(angles)
            c = np.concatenate([c, prox.distance(_to_obj(rot, wrist, pts))])
            links = np.concatenate([links, link])
        out = np.full(3, np.inf)
        np.minimum.at(out, links, c)
        return out

    theta = np.asarray(digit.start if start is None else start, dtype=float)
    for alpha in (0.0, 0.35, 0.7, 1.0):
        trial = theta + alpha * (lower - theta)
        if clearances(trial).min() > CONTACT_GAP:
            theta = trial
            break
    else:
        return tuple(float(a) for a in theta), False, False
    active = np.ones(3, bool)
    lever = float(sum(digit.lengths)) * float(rates.sum())
    min_step = math.radians(0.6)
    touched = False
    clear_now = clearances(theta)
    for _ in range(2000):
        if not active.any():
            break
        # no point moves farther than the nearest clearance: big steps far away, small ones near
        near = clear_now[active] if skin is not None else clear_now  # skinned: stopped links do not slow the rest
        step = max(min_step, float(near.min() - CONTACT_GAP) / lever)
        trial = np.minimum(theta + step * rates * active, upper)
        moved = active & (trial > theta + 1e-12)
        active &= moved
        if not active.any():
            break
        clear = clearances(trial)
        hit = np.where(clear < CONTACT_GAP)[0]
        if len(hit):
            # a stopped link can be pushed into the object by the joints after it (skin blends across a joint):
            # then the first still-moving joint stops there
            k = int(hit.max()) if skin is None else max(int(hit.max()), int(np.argmax(active)))
            # the colliding link and everything proximal of it stop; refine the stopped joints
            lo, hi = 0.0, 1.0
            for _ in range(6):
                mid = 0.5 * (lo + hi)
                t2 = theta.copy()
                t2[: k + 1] = theta[: k + 1] + mid * (trial[: k + 1] - theta[: k + 1])
                if clearances(t2).min() >= CONTACT_GAP:
                    lo = mid
                else:
                    hi = mid
            theta[: k + 1] = theta[: k + 1] + lo * (trial[: k + 1] - theta[: k + 1])
            active[: k + 1] = False
            if k == 2:
                touched = True
            clear_now = clearances(theta)
        else:
            theta = trial
            clear_now = clear
    return tuple(float(a) for a in theta), touched, True


class _Body:
    """The palm's skin (hand frame) as an obstacle for the distal links of every digit (the proximal link
    starts at the knuckle, inside the palm's outline, and is left out)."""

    def __init__(self, points: np.ndarray, margin: float = BODY_MARGIN):
        self.tree = cKDTree(np.asarray(points, dtype=np.float64))
        self.margin = margin

    def clearance(self, s) -> np.ndarray:
        out = np.full(len(s.points), np.inf)
        distal = s.link >= 1
        d, _ = self.tree.query(s.points[distal], k=1, distance_upper_bound=0.05)
        out[distal] = np.minimum(d, 0.05) - s.radii[distal] - self.margin
        return out


def _capsules(model: HandModel, rot, wrist, pose: HandPose, digits: tuple[str, ...]):
    a, b, ra, rb = [], [], [], []
    for name in digits:
        d = model.digit(name)
        j = _to_obj(rot, wrist, d.joints(pose.angles[DIGITS.index(name)]))
        for i in range(3):
            a.append(j[i])
            b.append(j[i + 1])
            ra.append(d.radii[i])
            rb.append(d.radii[i + 1])
    return np.array(a), np.array(b), np.array(ra), np.array(rb)


def _rigid_points(model: HandModel) -> tuple[np.ndarray, np.ndarray]:
    """Palm and arm vertices plus the digit roots: the parts that move with the wrist."""
    hm = build_hand_mesh(model, HandPose.open(model))
    rigid = hm.vertices[hm.part <= 1]
    roots, rr = [], []
    for d in model.digits:
        roots.append(np.asarray(d.base))
        rr.append(d.radii[0])
    return np.concatenate([rigid, np.array(roots)]), np.concatenate([np.zeros(len(rigid)), rr])


def _skin(model: HandModel, k: int, digit):
    """Posed skin vertices of digit k as a function of its angles (skinned models), else None."""
    if model.skin is None:
        return None
    from chocaff.hands.anatomy import digit_skin

    return functools.partial(digit_skin, k, digit)


@functools.lru_cache(maxsize=4)
def _palm_body(model: HandModel) -> _Body:
    hm = build_hand_mesh(model, HandPose.open(model))
    return _Body(hm.vertices[hm.part == 0])


def fit_placement(model: HandModel, container: trimesh.Trimesh, prox: Proximity, placement: Placement) -> FittedGrasp | None:
    pts, radii = _rigid_points(model)
    if placement.preshape is not None:
        for d in model.digits[1:]:
            s = digit_samples(d, placement.preshape)
            pts, radii = np.concatenate([pts, s.points]), np.concatenate([radii, s.radii])
    wrist = _approach(prox, placement.rotation, placement.start, placement.approach, pts, radii)
    if wrist is None:
        return None
    rot = placement.rotation
    pose = HandPose.open(model)
    angles = list(pose.angles)
    body = _palm_body(model) if model.skin is not None else None
    for name in ("index", "middle", "ring", "little"):
        k = DIGITS.index(name)
        angles[k], _, _ = _close_digit(prox, rot, wrist, model.digits[k], start=placement.preshape, body=body,
                                       skin=_skin(model, k, model.digits[k]))
    pose = HandPose(tuple(angles))
    obstacles = _capsules(model, rot, wrist, pose, ("index", "middle", "ring", "little"))
    chosen = None
    for variant in range(1 + len(model.thumb_variants)):
        thumb_angles, touched, free = _close_digit(prox, rot, wrist, model.thumb(variant), obstacles, body=body,
                                                   skin=_skin(model, 0, model.thumb(variant)))
        if free and (touched or chosen is None):
            chosen = (variant, thumb_angles)
            if touched:
                break
    if chosen is None:
        chosen = (0, model.digits[0].start)
    angles[0] = chosen[1]
    pose = HandPose(tuple(angles), pose.wrist_flex, pose.wrist_deviation, thumb_variant=chosen[0])
    hm: HandMesh = build_hand_mesh(model, pose)
    verts = _to_obj(rot, wrist, hm.vertices)
    # fingertip marker: the vertex of each distal hemisphere nearest the container
    tips = []
    for region in hm.tip_regions:
        tips.append(int(region[np.argmin(prox.distance(verts[region]))]))
    metrics = grasp_metrics(container, verts, tips, skinned=model.skin is not None)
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

    Raises ValueError when no candidate placement meets the contact rule (`strict`; else the
    best candidate is returned, for inspection).
    """
    model = model or default_hand()
    shape = _Shape(float(container.vertices[:, 2].max()), Category.parse(category), np.asarray(container.vertices))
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
        if model.skin is not None and (best_key is None or key > best_key):
            # skinned creases can fold through each other: checked only for a would-be winner (0.4 s)
            m = replace(m, self_intersections=len(self_intersections(fit.vertices, fit.faces)))
            fit = replace(fit, metrics=m)
            key = (m.valid, min(m.n_tips, 5), thumb, -m.max_penetration)
        if best_key is None or key > best_key:
            best, best_key = fit, key
        if m.valid and (model.skin is not None or (m.n_tips >= 4 and thumb and m.max_penetration < 0.001)):
            break
    else:
        if model.skin is not None and (best is None or not best.metrics.valid):
            for placement in extra_placements(model, shape, grasp_type):  # hard cases: a wider search
                fit = fit_placement(model, container, prox, placement)
                tried += 1
                if fit is None or not fit.metrics.valid:
                    continue
                m = replace(fit.metrics, self_intersections=len(self_intersections(fit.vertices, fit.faces)))
                if m.valid:
                    best = replace(fit, metrics=m)
                    break
    if best is None or (strict and not best.metrics.valid):
        detail = "" if best is None else f" (best: {best.metrics})"
        raise ValueError(f"no {grasp_type} grasp meets the contact rule after {tried} placements{detail}")
    return best


# ------------------------------------------------------------------------------------- checks


def penetration_depths(container: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """How far each point lies inside the (watertight) container, 0 outside.

    Only points inside the bounding box are ray-tested (embree when available),
    and only inside points get an exact closest-point distance.
    """
    points = np.asarray(points, dtype=np.float64)
    depth = np.zeros(len(points))
    lo, hi = container.bounds
    cand = np.where(np.all((points >= lo) & (points <= hi), axis=1))[0]
    if len(cand) == 0:
        return depth
    inside = cand[container.ray.contains_points(points[cand])]
    if len(inside):
        _, dist, _ = trimesh.proximity.closest_point(container, points[inside])
        depth[inside] = dist
    return depth


def self_intersections(vertices: np.ndarray, faces: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    """(k, 2) pairs (edge index into the sorted unique edges, face index) where an edge of the mesh crosses
    a triangle it shares no vertex with: the mesh passes through itself. Candidates come from an R-tree of
    triangle boxes (trimesh), the crossing from the Moller-Trumbore segment-triangle test."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    e = np.unique(np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1), axis=0)
    a, b = v[e[:, 0]], v[e[:, 1]]
    tri_ids, counts = trimesh.Trimesh(v, f, process=False).triangles_tree.intersection_v(np.minimum(a, b),
                                                                                         np.maximum(a, b))
    ti = np.asarray(tri_ids, dtype=np.int64)
    ei = np.repeat(np.arange(len(e)), np.asarray(counts, dtype=np.int64))
    apart = ~((f[ti] == e[ei, 0:1]).any(axis=1) | (f[ti] == e[ei, 1:2]).any(axis=1))
    ei, ti = ei[apart], ti[apart]
    p0 = v[f[ti, 0]]
    e1, e2 = v[f[ti, 1]] - p0, v[f[ti, 2]] - p0
    d = b[ei] - a[ei]
    h = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, h)
    ok = np.abs(det) > 1e-18
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = a[ei] - p0
    u = inv * np.einsum("ij,ij->i", s, h)
    q = np.cross(s, e1)
    w = inv * np.einsum("ij,ij->i", d, q)
    t = inv * np.einsum("ij,ij->i", e2, q)
    hit = ok & (u > eps) & (w > eps) & (u + w < 1 - eps) & (t > eps) & (t < 1 - eps)
    return np.stack([ei[hit], ti[hit]], axis=1)


def surface_distances(container: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    _, dist, _ = trimesh.proximity.closest_point(container, np.asarray(points, dtype=np.float64))
    return np.asarray(dist)


def grasp_metrics(container: trimesh.Trimesh, vertices: np.ndarray, fingertips, *, skinned: bool = False) -> GraspMetrics:
    depth = penetration_depths(container, vertices)
    tips = surface_distances(container, vertices[list(fingertips)])
    return GraspMetrics(
        share_ok=float((depth < MAX_PENETRATION).mean()),
        max_penetration=float(depth.max()),
        p99_penetration=float(np.quantile(depth, 0.99)),
        tip_distances=tuple(float(t) for t in tips),
        n_tips=int((tips <= TIP_DISTANCE).sum()),
        skinned=skinned,
    )


def alignment_angle(arm_direction: np.ndarray, hand_side: str, offset: float = 0.0) -> float:
    """Turn about object z (radians, in (-pi, pi]) that points the forearm's horizontal part to
    RIGHT_ARM_TARGET turned by `offset` (right hand) or to its mirror image across the world
    yz plane (left hand), so left = pi - right for mirrored grasps."""
    tx, ty = RIGHT_ARM_TARGET
    target = math.atan2(ty, tx) + offset
    if hand_side == "left":
        target = math.pi - target
    ang = target - math.atan2(float(arm_direction[1]), float(arm_direction[0]))
    return float(math.atan2(math.sin(ang), math.cos(ang)))
