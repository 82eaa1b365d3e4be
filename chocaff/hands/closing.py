"""Closing the hand onto a container: the palm moves in until it touches, then each digit curls until contact.

Why this way: digits close as GraspIt's auto-grasp does: all joints turn at
coupled rates, a link that touches stops itself and the joints before it, the
joints after it keep closing. Proximity during fitting comes from a k-d tree over
dense surface samples (fast, good to a fraction of a millimetre at capsule-axis
distances); whether the result holds is judged afterwards, exactly
(`chocaff.hands.contact`).
"""

from __future__ import annotations

import math

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from chocaff.core.vectors import vec3
from chocaff.hands.model import DIGITS, HandModel, HandPose, digit_samples

CONTACT_GAP = 0.0007  # links stop this far from the surface
BODY_MARGIN = 0.002  # skinned digits stop this much farther from their own palm (capsule radii are conservative)
PALM_GAP = 0.0010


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


def segment_clearance(points: np.ndarray, radii: np.ndarray, a: np.ndarray, b: np.ndarray, ra: np.ndarray, rb: np.ndarray) -> np.ndarray:
    """min over capsules (a_k, b_k, ra_k, rb_k) of the gap between sphere (point, radius) and capsule."""
    ab = b - a  # (m, 3)
    ap = points[:, None, :] - a[None]  # (n, m, 3)
    denom = np.maximum((ab * ab).sum(-1), 1e-12)
    t = np.clip((ap * ab[None]).sum(-1) / denom[None], 0.0, 1.0)
    closest = a[None] + t[..., None] * ab[None]
    dist = np.linalg.norm(points[:, None, :] - closest, axis=-1)
    return (dist - (ra[None] + t * (rb - ra)[None]) - radii[:, None]).min(axis=1)


def to_object(rot: np.ndarray, wrist: np.ndarray, pts: np.ndarray) -> np.ndarray:
    return pts @ rot.T + wrist


def approach(prox: Proximity, rot: np.ndarray, start: np.ndarray, direction: np.ndarray, pts: np.ndarray,
             radii: np.ndarray) -> np.ndarray | None:
    """Sphere-trace the rigid point set along `direction` until its closest point is PALM_GAP away."""
    base = to_object(rot, start, pts)
    s = 0.0
    for _ in range(200):
        clear = float((prox.distance(base + s * direction) - radii).min())
        if clear <= PALM_GAP + 2e-5:
            return start + s * direction
        s += clear - PALM_GAP
        if s > 0.8:
            return None
    return start + s * direction


def close_digit(prox, rot, wrist, digit, obstacles=None, start=None, body=None, skin=None) -> tuple[tuple[float, float, float], bool, bool]:
    """Auto-grasp one digit; returns the angles, whether its distal link ended in contact and
    whether it could start clear of the object at all. `body` (a `PalmBody`) makes the hand's own palm an
    obstacle too, so a digit that misses the object curls onto the palm instead of through it."""
    lower = np.asarray(digit.lower)
    upper = np.asarray(digit.upper)
    rates = np.asarray(digit.rates)

    def clearances(angles):
        s = digit_samples(digit, angles)
        p = to_object(rot, wrist, s.points)
        c = prox.distance(p) - s.radii
        if obstacles is not None:
            c = np.minimum(c, segment_clearance(p, s.radii, *obstacles))
        if body is not None:
            c = np.minimum(c, body.clearance(s))
        links = s.link
        if skin is not None:  # the skinned digit's own vertices (the capsules are conservative proxies)
            pts, link = skin(angles)
            c = np.concatenate([c, prox.distance(to_object(rot, wrist, pts))])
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
        return vec3(theta), False, False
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
    return vec3(theta), touched, True


class PalmBody:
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


def capsules(model: HandModel, rot, wrist, pose: HandPose, digits: tuple[str, ...]):
    a, b, ra, rb = [], [], [], []
    for name in digits:
        d = model.digit(name)
        j = to_object(rot, wrist, d.joints(pose.angles[DIGITS.index(name)]))
        for i in range(3):
            a.append(j[i])
            b.append(j[i + 1])
            ra.append(d.radii[i])
            rb.append(d.radii[i + 1])
    return np.array(a), np.array(b), np.array(ra), np.array(rb)
