"""The contact rule a fitted grasp must meet, and the exact checks that measure it.

Why exact checks: the fitter closes digits against a fast approximation of the
container's surface (`chocaff.hands.closing.Proximity`); whether a grasp is held
is then decided on the real triangles: the inside test by ray parity, closest
points on the triangles, and (for skinned arms) edges crossing the arm's own
triangles. Each arm names the rule its grasps meet (`HandModel.contact_rule`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

#: Contact rule of the procedural hand: >= 99 % of hand vertices less than 2 mm inside, >= 3 fingertips
#: within 5 mm. The skinned arm must do better: every vertex less than 2 mm inside, >= 4 fingertips,
#: and a skin that never passes through itself.
MAX_PENETRATION = 0.002
MIN_SHARE_OK = 0.99
TIP_DISTANCE = 0.005
MIN_TIPS = 3
SKINNED_MIN_TIPS = 4


@dataclass(frozen=True)
class ContactRule:
    """When a fitted grasp counts as held, and how hard the fitter looks for a better one.

    `every_vertex`: no vertex MAX_PENETRATION or more inside (else MIN_SHARE_OK of them less than that);
    `min_tips`: fingertips within TIP_DISTANCE; `no_self_intersection`: the skin never passes through itself
    (checked only for a would-be winner: 0.4 s a grasp); `stop_at`: the fitter keeps trying placements until
    a valid grasp has this many tips, the thumb among them, and its deepest vertex less than this deep (None:
    the first valid grasp wins); `wider_search`: when no first placement is valid, a wider grid is tried.
    """

    name: str
    min_tips: int
    every_vertex: bool = False
    no_self_intersection: bool = False
    stop_at: tuple[int, float] | None = None
    wider_search: bool = False

    def met(self, m: GraspMetrics) -> bool:
        inside = m.max_penetration < MAX_PENETRATION if self.every_vertex else m.share_ok >= MIN_SHARE_OK
        return inside and m.n_tips >= self.min_tips and (not self.no_self_intersection or m.self_intersections == 0)

    def good_enough(self, m: GraspMetrics, thumb: bool) -> bool:
        """Valid, and good enough to stop looking."""
        if not m.valid:
            return False
        return self.stop_at is None or (m.n_tips >= self.stop_at[0] and thumb and m.max_penetration < self.stop_at[1])


#: Issue 4, the procedural arm: the capsules the fitter closes are its mesh.
PROCEDURAL_RULE = ContactRule("procedural", MIN_TIPS, stop_at=(4, 0.001))
#: Issue 15, the skinned arm: its skin is checked vertex by vertex, and must not fold through itself.
SKINNED_RULE = ContactRule("skinned", SKINNED_MIN_TIPS, every_vertex=True, no_self_intersection=True,
                           wider_search=True)


@dataclass(frozen=True)
class GraspMetrics:
    share_ok: float  # share of vertices less than MAX_PENETRATION inside
    max_penetration: float  # metres
    p99_penetration: float
    tip_distances: tuple[float, ...]  # per digit (DIGITS order), metres
    n_tips: int  # tips within TIP_DISTANCE
    self_intersections: int = 0  # mesh edges crossing a triangle of the same hand (see `self_intersections`)
    rule: ContactRule = PROCEDURAL_RULE  # the rule the grasp is judged by (its arm's)

    @property
    def valid(self) -> bool:
        return self.rule.met(self)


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


def grasp_metrics(container: trimesh.Trimesh, vertices: np.ndarray, fingertips, *, rule: ContactRule = PROCEDURAL_RULE) -> GraspMetrics:
    depth = penetration_depths(container, vertices)
    tips = surface_distances(container, vertices[list(fingertips)])
    return GraspMetrics(
        share_ok=float((depth < MAX_PENETRATION).mean()),
        max_penetration=float(depth.max()),
        p99_penetration=float(np.quantile(depth, 0.99)),
        tip_distances=tuple(float(t) for t in tips),
        n_tips=int((tips <= TIP_DISTANCE).sum()),
        rule=rule,
    )
