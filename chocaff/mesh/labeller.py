"""The geometric affordance labeller: which faces of a container are `contain`.

Definition (CHOC-FORMAT.md section 3): contain is the inner surface of the
cavity of an open container; everything a hand can touch from outside (outer
walls, rims, handles, stems, feet, bases) is graspable; boxes are all graspable.

Why rays and a lid: an inner face is visible from outside too (through the
opening), so visibility alone does not separate the two. We therefore close the
opening with a virtual lid, the upward-facing facets of the convex hull (for a
cup that is the disc over the rim; for a top cut at an angle, the tilted disc).
With the lid in place the cavity is an enclosed pocket, while the outside stays
open to infinity. Each face is probed from both of its sides (input winding and
normals are not trusted): from a point just off the face, rays over that side's
hemisphere either escape to infinity (the side faces the outside), or stay
enclosed and some of them reach the lid (the side faces the cavity), or stay
enclosed and never see the lid (inside the material, a hidden internal face, or
deep in a narrow flute). A face with an outside side is graspable; otherwise a
face with a cavity side is contain; the rest take the label of the surface they
are connected to (flood fill over face adjacency on welded vertices), which is
what a person would say about the bottom of a deep flute or an internal face.

The lid, made right:
- hull facets may span air beside the body (rim down to a mug handle); the lid
  is cut into small pieces and a piece whose underside sees the sky is dropped;
- when something rises above the rim (a handle, a spout) the hull top floats
  above the opening; lids from the hull of the mesh cut off at the highest
  vertex rings (a rim), then at fixed heights, are tried in a quick coarse run,
  and the highest one enclosing nearly the most cavity wins (a cut-off lid with
  mesh above it, as for a cup lying on its side, does not count).

The rim: the top joining the outer and the inner wall is graspable (a hand
rests on it), but the inner half of a rounded rim lies under the lid and sees
only the lid and the cavity, so the rays call it contain. `rim_faces` gives it
back: cavity faces whose material-outward normal points within 45 degrees of the
nearest lid piece's outward normal, at most 0.3 local wall thicknesses below the
lid, and connected to graspable surface. This is chocaff.mesh.revolve's construction
rule (`rim_boundary`) seen from the mesh: contain starts at the rim's inner
edge, where the surface turns down into the cavity. The lid is lifted a hair
(half the probe offset) off the hull, so that hull facets lying on the rim's
top do not shadow the outer rim from inside the material.

Faces open to the sky on one side and to the cavity on the other ("two-faced")
are single-sheet walls, or a wall behind a hole in its twin: they follow the
clean surface they continue smoothly (not across sharp edges, so never around
a rim), else count as graspable; `thicken_single_sheet` can then give a
zero-thickness wall an inner contain skin.

This works on non-watertight meshes (a ray leaking through a seam rarely meets
the escape threshold), duplicated vertices (rays do not care; adjacency welds
them), flipped or inconsistent winding (both sides are probed), internal faces,
several components, thin walls (the probe offset is far below 1 mm), handles,
stems and tilted openings. It assumes z is up (the CLI converts other frames).
Cost: about 2 x 64 rays per face plus the lid search, ~1 s for 5k faces (embree).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import trimesh

from chocaff.core.classes import Affordance, Category

G = int(Affordance.GRASPABLE)
C = int(Affordance.CONTAIN)
METHOD_NAME = "chocaff-geometric-lid-rays"
METHOD_VERSION = 2  # 2: the whole rim is graspable
#: The largest mesh the labeller takes. Cost grows linearly with faces (benchmarks/bench_label_scaling.py:
#: 47k faces 26 s CPU, 189k faces 109 s, peak memory about 2.7 GB flat): 250k faces label in about
#: 2.5 minutes on one core. Larger scans are refused at once (the face count is read from the file header)
#: with the line below on how to decimate; affordance labels need far fewer faces than a photogrammetry scan.
MAX_FACES = 250_000


def too_many_faces(n_faces: int) -> str:
    return (f"{n_faces:,} faces, above the labeller's limit of {MAX_FACES:,} (labelling time grows with faces); "
            f"decimate it first, e.g. MeshLab 'Quadric Edge Collapse Decimation' or Blender's Decimate modifier "
            f"to {MAX_FACES // 1000}k faces or fewer, or in Python: pip install fast-simplification; "
            f"trimesh.load(path).simplify_quadric_decimation(face_count={MAX_FACES}).export(out)")

#: Defaults, recorded in the output's customData with the method name.
DEFAULTS: dict[str, Any] = {
    "rays_per_side": 64,  # rays over each side's hemisphere
    "max_rays": 4_000_000,  # budget for one mesh; rays_per_side drops (>= 16) on huge meshes
    "escape_fraction": 0.05,  # a side escaping with >= this share of its rays faces the outside
    "lid_max_tilt_deg": 40.0,  # hull facets within this angle of +z form the lid (tilted tops up to ~30 deg)
    "cavity_lid_fraction": 0.03,  # an enclosed side seeing the lid with >= this share faces the cavity
    "lid_escape_fraction": 0.1,  # a lid candidate whose underside sees this much sky is not over a cavity
    "lid_subdivisions": 25.0,  # lid pieces are at most diagonal / this long (pruned one by one)
    "lid_levels": (0.95, 0.88, 0.8),  # cut-off hull heights tried after vertex rings (share of height)
    "lid_max_roofed": 0.1,  # a cut-off lid may have mesh above at most this share of its area
    "lid_level_gain": 0.25,  # a lower lid is used only if the higher ones enclose 1/(1+gain) less
    "lid_dominance": 0.5,  # outside needs escape >= this times the lid share
    "rim_max_angle_deg": 45.0,  # a cavity face near the lid whose outward normal is this close to the lid's is rim
    "rim_max_depth": 0.3,  # ... and lies at most this share of the local wall thickness below the lid
    "smooth_angle_deg": 30.0,  # two-faced faces follow neighbours across edges flatter than this
    "min_elevation": 0.05,  # skip rays closer than ~3 deg to the face plane (numerically fragile)
    "offset": 1e-5,  # probe offset off the face, as a fraction of the bounding-box diagonal
    "seed": 0,
}


@dataclass(frozen=True)
class LabelResult:
    """Per-face labels (1 graspable, 2 contain) and how they were made (for customData)."""

    labels: np.ndarray
    method: dict[str, Any]
    stats: dict[str, Any] = field(default_factory=dict)
    #: per face: +1 / -1 when the face is a single sheet between the outside and the cavity,
    #: which of its sides (+1 the normal's) faces the cavity; 0 otherwise. See thicken_single_sheet.
    single_sheet: np.ndarray | None = None


# ----------------------------------------------------------------------------- geometry helpers


def hemisphere_directions(n: int, min_elevation: float = 0.0) -> np.ndarray:
    """(n, 3) unit directions spread evenly over the +z hemisphere (Fibonacci spiral).

    z is uniform in (min_elevation, 1), hence equal solid angle per ray: the
    escaping share of rays estimates the open solid angle of that side.
    """
    i = np.arange(n, dtype=np.float64) + 0.5
    z = 1.0 - i / n * (1.0 - min_elevation)
    r = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    phi = i * math.pi * (3.0 - math.sqrt(5.0))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def _frames(normals: np.ndarray, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two tangents per normal, rotated by `angles` about it (decorrelates ray patterns)."""
    helper = np.where(np.abs(normals[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t1 = np.cross(normals, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(normals, t1)
    c, s = np.cos(angles)[:, None], np.sin(angles)[:, None]
    return c * t1 + s * t2, -s * t1 + c * t2


def _unit_normals(tris: np.ndarray) -> np.ndarray:
    """(k, 3) unit normals of (k, 3, 3) triangles; zero for degenerate ones (kept in place)."""
    cross = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    norm = np.linalg.norm(cross, axis=1, keepdims=True)
    return np.divide(cross, norm, out=np.zeros_like(cross), where=norm > 0)


def lid_triangles(
    mesh: trimesh.Trimesh, max_tilt_deg: float, *, level: float | None = None, max_edge: float | None = None,
    lift: float = 0.0,
) -> np.ndarray:
    """(k, 3, 3) candidate lid triangles: convex-hull facets facing +z.

    `level` (a height) builds the hull of the part of the mesh below that
    height only (plus its cross-section there), for containers where something
    rises above the rim (a handle, a spout) and the full hull's top would float
    above the opening. Facets are split to `max_edge` so that pruning can keep
    the pieces over the opening and drop those beside it.

    `lift` raises every piece that far along its normal. Hull facets often
    coincide with mesh faces (the top of a rounded rim): unlifted, a ray from
    inside the material would hit the lid copy instead of the surface, and the
    outer rim would look enclosed. Lifted by less than the probe offset, a face
    under such a facet still sees the sky from its outer side.
    """
    verts = np.asarray(mesh.vertices, dtype=np.float64)
    if level is not None:
        from trimesh.intersections import mesh_plane

        seg = mesh_plane(mesh, plane_normal=[0.0, 0.0, 1.0], plane_origin=[0.0, 0.0, level])
        verts = np.concatenate([verts[verts[:, 2] <= level], np.asarray(seg).reshape(-1, 3)])
    try:
        hull = trimesh.convex.convex_hull(verts)
    except Exception:  # noqa: BLE001 - flat or degenerate point set (qhull): no lid
        return np.zeros((0, 3, 3))
    keep = hull.face_normals[:, 2] > math.cos(math.radians(max_tilt_deg))
    tris = hull.triangles[keep]
    if max_edge and len(tris):
        v, f = trimesh.remesh.subdivide_to_size(
            tris.reshape(-1, 3), np.arange(3 * len(tris)).reshape(-1, 3), max_edge=max_edge, max_iter=8
        )
        tris = np.asarray(v)[np.asarray(f)]
    if lift and len(tris):
        tris = tris + lift * _unit_normals(tris)[:, None, :]
    return tris


def lid_levels(verts: np.ndarray, fractions: tuple[float, ...], max_rings: int = 4) -> list[float | None]:
    """Lid heights to try: None (the full hull), then the highest horizontal vertex rings in
    the top 40% (a rim modelled as a ring sits exactly there), then fixed shares of the height."""
    lo, hi = float(verts[:, 2].min()), float(verts[:, 2].max())
    span = hi - lo
    if span <= 0:
        return [None]
    # weld first: an unwelded mesh repeats each vertex once per face
    welded = np.unique(np.round((verts - verts.min(axis=0)) / (span * 1e-6)).astype(np.int64), axis=0)
    heights, counts = np.unique(welded[:, 2], return_counts=True)
    rings = [lo + h * span * 1e-6 for h, c in zip(heights[::-1], counts[::-1]) if c >= 8]
    rings = [z for z in rings if lo + 0.6 * span <= z < hi - 1e-4 * span][:max_rings]
    return [None, *rings, *(lo + f * span for f in fractions)]


def weld_adjacency(mesh: trimesh.Trimesh) -> np.ndarray:
    """(m, 2) pairs of faces sharing an edge once coincident vertices are welded."""
    scale = float(np.linalg.norm(mesh.extents)) or 1.0
    q = np.round(np.asarray(mesh.vertices) / (scale * 1e-7)).astype(np.int64)
    _, inverse = np.unique(q, axis=0, return_inverse=True)
    faces = inverse.reshape(-1)[np.asarray(mesh.faces)]
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    owner = np.tile(np.arange(len(faces)), 3)
    ok = edges[:, 0] != edges[:, 1]
    edges, owner = edges[ok], owner[ok]
    order = np.lexsort((edges[:, 1], edges[:, 0]))
    edges, owner = edges[order], owner[order]
    same = np.all(edges[1:] == edges[:-1], axis=1)
    # consecutive duplicates pair up; a non-manifold edge (3+ faces) links its faces in a chain
    pairs = np.stack([owner[:-1][same], owner[1:][same]], axis=1)
    return pairs[pairs[:, 0] != pairs[:, 1]]


def fill_unknown(labels: np.ndarray, adjacency: np.ndarray, areas: np.ndarray, default: int = G) -> np.ndarray:
    """Give unlabelled faces (0) the area-weighted majority label of labelled neighbours, repeatedly."""
    labels = labels.copy()
    n = len(labels)
    if len(adjacency):
        a, b = adjacency[:, 0], adjacency[:, 1]
        for _ in range(n):
            unknown = labels == 0
            if not unknown.any():
                break
            votes = np.zeros((n, 3))
            for src, dst in ((a, b), (b, a)):
                m = unknown[dst] & (labels[src] != 0)
                np.add.at(votes, (dst[m], labels[src[m]]), areas[src[m]] + 1e-30)
            decided = unknown & (votes[:, 1:].sum(axis=1) > 0)
            if not decided.any():
                break
            labels[decided] = np.where(votes[decided, 2] > votes[decided, 1], C, G)
    labels[labels == 0] = default
    return labels


# ----------------------------------------------------------------------------- probing


def _probe(
    intersector, origins_c: np.ndarray, normals: np.ndarray, offset: float, dirs_local: np.ndarray,
    angles: np.ndarray, n_mesh_faces: int, chunk_rays: int = 400_000,
) -> tuple[np.ndarray, np.ndarray]:
    """Escape and lid-hit shares for one side of each face (side given by the sign of `normals`)."""
    n, k = len(origins_c), len(dirs_local)
    escape = np.zeros(n)
    lid = np.zeros(n)
    step = max(1, chunk_rays // k)
    for s in range(0, n, step):
        e = min(n, s + step)
        nrm = normals[s:e]
        t1, t2 = _frames(nrm, angles[s:e])
        dirs = (
            dirs_local[None, :, 0:1] * t1[:, None, :]
            + dirs_local[None, :, 1:2] * t2[:, None, :]
            + dirs_local[None, :, 2:3] * nrm[:, None, :]
        ).reshape(-1, 3)
        orig = np.repeat(origins_c[s:e] + offset * nrm, k, axis=0)
        hit = intersector.intersects_first(orig, dirs).reshape(e - s, k)
        escape[s:e] = (hit < 0).mean(axis=1)
        lid[s:e] = (hit >= n_mesh_faces).mean(axis=1)
    return escape, lid


def _intersector(mesh: trimesh.Trimesh, lid: np.ndarray):
    """Ray intersector over the mesh plus lid triangles (lid faces numbered after the mesh's)."""
    verts = np.asarray(mesh.vertices, dtype=np.float64)
    scene = trimesh.Trimesh(
        vertices=np.concatenate([verts, lid.reshape(-1, 3)]),
        faces=np.concatenate([np.asarray(mesh.faces), np.arange(3 * len(lid)).reshape(-1, 3) + len(verts)]),
        process=False,
    )
    if trimesh.ray.has_embree:
        return trimesh.ray.ray_pyembree.RayMeshIntersector(scene)
    return trimesh.ray.ray_triangle.RayMeshIntersector(scene)


def _prune_lid(
    mesh: trimesh.Trimesh, lid: np.ndarray, dirs_local: np.ndarray, offset: float, max_escape: float
) -> tuple[np.ndarray, int]:
    """Drop lid candidates that are not over a cavity.

    An up-facing hull facet may span air beside the container (from the rim down
    to a mug handle, say). Seen from just under it, a facet over the opening sees
    only the cavity walls, while one beside the body sees the sky past the
    handle; the latter would wrongly enclose outside surface, so it goes.
    """
    pruned = 0
    for _ in range(4):
        if len(lid) == 0:
            break
        normals = trimesh.triangles.normals(lid)[0]
        centres = lid.mean(axis=1)
        esc, _ = _probe(_intersector(mesh, lid), centres, -normals, offset, dirs_local,
                        np.zeros(len(lid)), len(mesh.faces))
        keep = esc < max_escape
        if keep.all():
            break
        pruned += int((~keep).sum())
        lid = lid[keep]
    return lid, pruned


def _roofed_share(mesh: trimesh.Trimesh, lid: np.ndarray, offset: float) -> float:
    """Area share of lid triangles with mesh straight above them."""
    if len(lid) == 0:
        return 1.0
    normals, _ = trimesh.triangles.normals(lid)
    area = trimesh.triangles.area(lid)
    hit = _intersector(mesh, np.zeros((0, 3, 3))).intersects_first(lid.mean(axis=1) + offset * normals, normals)
    return float(area[hit >= 0].sum() / max(area.sum(), 1e-30))


def _classify(mesh, lid, centroids, normals, idx, dirs_local, angles, offset, p):
    """(outside, cavity, cavity_front) per face: does either side see the sky, or (enclosed)
    the lid; cavity_front: the side the face normal points to is a cavity side."""
    n = len(mesh.faces)
    intersector = _intersector(mesh, lid)
    outside = np.zeros(n, bool)
    cavity = np.zeros(n, bool)
    cavity_front = np.zeros(n, bool)
    for sign in (1.0, -1.0):
        esc, lid_share = _probe(intersector, centroids[idx], sign * normals[idx], offset, dirs_local, angles[idx], n)
        # a side that sees the lid far more than the sky is in the cavity (a hole leaks a little sky)
        out_side = (esc >= p["escape_fraction"]) & (esc >= p["lid_dominance"] * lid_share)
        outside[idx] |= out_side
        # a stray ray slipping through an edge crack is not evidence: ask for a few
        cav_side = ~out_side & (lid_share >= p["cavity_lid_fraction"])
        cavity[idx] |= cav_side
        if sign > 0:
            cavity_front[idx] = cav_side
    return outside, cavity, cavity_front


def _closest_on(mesh: trimesh.Trimesh, points: np.ndarray, chunk: int = 4096) -> tuple[np.ndarray, np.ndarray]:
    """(distance, triangle) of the closest point of `mesh` to each point, in chunks.

    Why chunks: trimesh builds a candidate list of (point, nearby triangle) pairs for all points
    at once; against the few large lid triangles every point is near most of them, so on a
    fine mesh that list alone took gigabytes (a MemoryError on 2 M faces)."""
    depth = np.empty(len(points))
    tri = np.empty(len(points), dtype=np.int64)
    for s in range(0, len(points), chunk):
        _, depth[s : s + chunk], tri[s : s + chunk] = trimesh.proximity.closest_point(mesh, points[s : s + chunk])
    return depth, tri


def rim_faces(
    mesh: trimesh.Trimesh, lid: np.ndarray, labels: np.ndarray, cavity_side: np.ndarray, cavity_front: np.ndarray,
    normals: np.ndarray, centroids: np.ndarray, offset: float, p: dict[str, Any], adjacency: np.ndarray | None = None,
) -> np.ndarray:
    """Faces of the rim that the rays call cavity: they become graspable.

    Why: the rim (the top joining the outer and the inner wall) is graspable, a
    hand rests on it, but its inner half lies under the lid and sees only the lid
    and the cavity, so the rays call it contain. The rim is told apart from the
    cavity as in chocaff.mesh.revolve.rim_boundary: a rim face's material-outward
    normal (towards its cavity side, winding is not trusted) points within
    `rim_max_angle_deg` of the nearest lid piece's outward normal, the face lies
    at most `rim_max_depth` times the local wall thickness below the lid (the
    thickness is measured by a ray into the material, so thin and thick walls
    scale alike), and a chain of such faces connects it to graspable surface.
    Inner walls fail the angle test, cavity floors and steep cones the depth
    test, and meshes whose inner and outer walls are not joined (no rim faces)
    have no candidate at all.
    """
    n = len(labels)
    rim = np.zeros(n, dtype=bool)
    cand = np.flatnonzero((labels == C) & cavity_side)
    if len(lid) == 0 or len(cand) == 0:
        return rim
    out_n = normals[cand] * np.where(cavity_front[cand], 1.0, -1.0)[:, None]
    lid_mesh = trimesh.Trimesh(vertices=lid.reshape(-1, 3), faces=np.arange(3 * len(lid)).reshape(-1, 3), process=False)
    lid_normals = _unit_normals(lid)
    lid_normals *= np.where(lid_normals[:, 2] < 0, -1.0, 1.0)[:, None]  # hull facets face up; make sure
    depth, tri = _closest_on(lid_mesh, centroids[cand])
    facing = np.einsum("ij,ij->i", out_n, lid_normals[tri]) >= math.cos(math.radians(p["rim_max_angle_deg"]))
    pick = cand[facing]
    if len(pick) == 0:
        return rim
    inward = -out_n[facing]
    hits = _intersector(mesh, np.zeros((0, 3, 3))).intersects_first(centroids[pick] + offset * inward, inward)
    thickness = np.full(len(pick), np.inf)
    ok = hits >= 0
    if ok.any():
        # distance to the hit face's plane along the ray (the face a ray hits first)
        h = hits[ok]
        tri_pts = np.asarray(mesh.triangles)[h]
        hn = normals[h]
        denom = np.einsum("ij,ij->i", inward[ok], hn)
        num = np.einsum("ij,ij->i", tri_pts[:, 0] - centroids[pick][ok], hn)
        with np.errstate(divide="ignore", invalid="ignore"):
            thickness[ok] = np.where(np.abs(denom) > 1e-12, num / denom, np.inf)
    near = np.isfinite(thickness) & (depth[facing] <= p["rim_max_depth"] * thickness)
    rim_cand = np.zeros(n, dtype=bool)
    rim_cand[pick[near]] = True
    if not rim_cand.any():
        return rim
    # keep only candidates connected, through candidates, to graspable (outer) surface
    if adjacency is None:
        adjacency = weld_adjacency(mesh)
    if len(adjacency) == 0:
        return rim
    a, b = adjacency[:, 0], adjacency[:, 1]
    reached = labels == G
    while True:
        grow = rim_cand & ~rim & ((np.bincount(a[reached[b]], minlength=n) > 0) | (np.bincount(b[reached[a]], minlength=n) > 0))
        if not grow.any():
            break
        rim |= grow
        reached |= grow
    return rim


def label_faces(mesh: trimesh.Trimesh, category: Category, **params: Any) -> LabelResult:
    """Label every face of `mesh` (metres, z up) as graspable (1) or contain (2)."""
    category = Category.parse(category)
    p = {**DEFAULTS, **params}
    unknown_keys = set(params) - set(DEFAULTS)
    if unknown_keys:
        raise ValueError(f"unknown labeller parameters: {sorted(unknown_keys)}")
    n = len(mesh.faces)
    method: dict[str, Any] = {"name": METHOD_NAME, "version": METHOD_VERSION, "category": category.label}
    if category is Category.BOX:
        method["rule"] = "closed box: every face graspable"
        return LabelResult(np.full(n, G, dtype=np.uint8), method, {"unresolved": 0})
    method["params"] = dict(p)

    verts = np.asarray(mesh.vertices, dtype=np.float64)
    tris = verts[np.asarray(mesh.faces)]
    cross = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    norm = np.linalg.norm(cross, axis=1)
    areas = 0.5 * norm
    scale = float(np.linalg.norm(verts.max(axis=0) - verts.min(axis=0))) or 1.0
    valid = norm > (scale * 1e-9) ** 2
    normals = np.zeros_like(cross)
    normals[valid] = cross[valid] / norm[valid, None]
    centroids = tris.mean(axis=1)

    idx = np.flatnonzero(valid)
    k = int(max(16, min(p["rays_per_side"], p["max_rays"] // max(1, 2 * len(idx)))))
    rng = np.random.default_rng(p["seed"])
    offset = p["offset"] * scale
    angles = rng.uniform(0.0, 2.0 * math.pi, n)
    max_edge = scale / p["lid_subdivisions"]

    # Where to put the lid: the full hull's top, unless a cut-off hull (something rises
    # above the rim) encloses clearly more cavity in a quick, coarse run.
    levels = lid_levels(verts, p["lid_levels"])
    scores: list[float]
    best_level, scores = None, []
    if len(levels) > 1:
        quick = hemisphere_directions(16, p["min_elevation"])
        sample = idx if len(idx) <= 1200 else np.sort(rng.choice(idx, 1200, replace=False, p=areas[idx] / areas[idx].sum()))
        for level in levels:
            lid, n_pruned = _prune_lid(mesh, lid_triangles(mesh, p["lid_max_tilt_deg"], level=level,
                                                           max_edge=1.5 * max_edge, lift=0.5 * offset), quick, offset, p["lid_escape_fraction"])
            if level is None and n_pruned == 0:
                # every piece of the full hull's lid sits over the cavity: nothing rises above the rim
                scores = []
                break
            if level is not None and _roofed_share(mesh, lid, offset) > p["lid_max_roofed"]:
                # mesh above most of a cut-off lid: not a rim with a handle rising over it, but
                # e.g. a cup lying on its side, whose lower half would look like a trough
                scores.append(0.0)
                continue
            outside, cavity, _ = _classify(mesh, lid, centroids, normals, sample, quick, angles, offset, p)
            scores.append(float(areas[cavity & ~outside].sum() / max(areas.sum(), 1e-30)))
        if scores:
            # the first candidate (full hull, then rings, then fixed heights) close to the best one
            good = max(scores) / (1.0 + p["lid_level_gain"])
            best_level = next(lv for lv, sc in zip(levels, scores) if sc >= good)
            scores = [round(sc, 4) for sc in scores]
    dirs_local = hemisphere_directions(k, p["min_elevation"])
    lid, pruned = _prune_lid(mesh, lid_triangles(mesh, p["lid_max_tilt_deg"], level=best_level, max_edge=max_edge,
                                           lift=0.5 * offset),
                             dirs_local, offset, p["lid_escape_fraction"])
    outside, cavity, cavity_front = _classify(mesh, lid, centroids, normals, idx, dirs_local, angles, offset, p)

    labels = np.zeros(n, dtype=np.uint8)
    labels[cavity & ~outside] = C
    labels[outside & ~cavity] = G
    two_faced = outside & cavity
    unresolved = int((labels == 0).sum())
    if unresolved:
        adjacency = weld_adjacency(mesh)
        # A face open to the sky on one side and to the cavity on the other is a single-sheet
        # wall, or a wall face behind a hole in its twin: it follows the clean surface it
        # continues smoothly (across edges that are not sharp, so never around a rim) ...
        if two_faced.any() and len(adjacency):
            dots = np.abs(np.einsum("ij,ij->i", normals[adjacency[:, 0]], normals[adjacency[:, 1]]))
            smooth = adjacency[dots >= math.cos(math.radians(p["smooth_angle_deg"]))]
            filled = fill_unknown(np.where(two_faced, 0, labels), smooth, areas, default=0)
            labels[two_faced] = filled[two_faced]
            labels[two_faced & (labels == 0)] = G  # ... and else counts as outer surface
        # enclosed faces (internal, or deep in a narrow flute) take their surroundings' label
        labels = fill_unknown(labels, adjacency, areas, default=G)
    sheet = np.zeros(n, dtype=np.int8)
    lone = two_faced & (labels == G)
    sheet[lone] = np.where(cavity_front[lone], 1, -1)
    rim = rim_faces(mesh, lid, labels, cavity & ~outside, cavity_front, normals, centroids, offset, p,
                    adjacency if unresolved else None)
    labels[rim] = G
    method["rays_per_side_used"] = k
    stats = {
        "unresolved": unresolved,
        "two_faced": int(two_faced.sum()),
        "lid_facets": int(len(lid)),
        "lid_facets_pruned": pruned,
        "lid_level": None if best_level is None else round(best_level, 6),
        "lid_level_scores": scores,
        "rim_faces": int(rim.sum()),
        "area_contain": float(areas[labels == C].sum()),
        "area_total": float(areas.sum()),
    }
    stats["single_sheet_area"] = float(areas[lone].sum())
    return LabelResult(labels, method, stats, sheet)


def thicken_single_sheet(
    mesh: trimesh.Trimesh, result: LabelResult, thickness: float
) -> tuple[trimesh.Trimesh, np.ndarray, int]:
    """Give single-sheet walls an inner skin, so both sides can carry their own label.

    A zero-thickness wall is the outer and the inner surface at once, and one
    label per face cannot be right from both sides. This appends, for every
    such face, a copy moved `thickness` (metres) towards the cavity, labelled
    contain, while the original stays graspable. Input vertices and faces keep
    their indices (new ones are appended); the copy is welded across faces so
    the skin has no cracks. Returns (mesh, labels, faces added).
    """
    sheet = np.zeros(len(mesh.faces), np.int8) if result.single_sheet is None else result.single_sheet
    pick = np.flatnonzero(sheet != 0)
    if len(pick) == 0 or thickness <= 0:
        return mesh, result.labels.copy(), 0
    verts = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces)
    scale = float(np.linalg.norm(verts.max(axis=0) - verts.min(axis=0))) or 1.0
    _, weld = np.unique(np.round(verts / (scale * 1e-7)).astype(np.int64), axis=0, return_inverse=True)
    weld = weld.reshape(-1)
    tri = verts[faces[pick]]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # area-weighted normals
    towards = cross * sheet[pick, None].astype(np.float64)
    acc = np.zeros((weld.max() + 1, 3))
    for k in range(3):
        np.add.at(acc, weld[faces[pick, k]], towards)
    used = np.unique(weld[faces[pick]])
    n = acc[used]
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
    rep = np.zeros(weld.max() + 1, dtype=np.int64)
    rep[weld] = np.arange(len(verts))  # one input vertex per welded vertex
    new_index = np.full(weld.max() + 1, -1, dtype=np.int64)
    new_index[used] = len(verts) + np.arange(len(used))
    new_verts = verts[rep[used]] + thickness * n
    new_faces = new_index[weld[faces[pick]]]
    # wind the skin so its normal faces into the cavity
    flip = sheet[pick] < 0
    new_faces[flip] = new_faces[flip][:, ::-1]
    visual = None
    uv = getattr(mesh.visual, "uv", None)
    if uv is not None and len(uv) == len(verts):
        visual = trimesh.visual.TextureVisuals(
            uv=np.concatenate([uv, np.asarray(uv)[rep[used]]]), material=getattr(mesh.visual, "material", None)
        )
    out = trimesh.Trimesh(
        vertices=np.concatenate([verts, new_verts]), faces=np.concatenate([faces, new_faces]),
        process=False, visual=visual,
    )
    labels = np.concatenate([result.labels, np.full(len(pick), C, dtype=np.uint8)])
    return out, labels, int(len(pick))


# ----------------------------------------------------------------------------- plausibility


def _widths(mesh: trimesh.Trimesh, levels: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal extent (max of x, y spans) of cross-sections at evenly spaced heights."""
    from trimesh.intersections import mesh_plane

    lo, hi = mesh.bounds[:, 2]
    zs = lo + (hi - lo) * (np.arange(levels) + 0.5) / levels
    widths = np.zeros(levels)
    for i, z in enumerate(zs):
        seg = mesh_plane(mesh, plane_normal=[0, 0, 1], plane_origin=[0, 0, z])
        if len(seg):
            pts = seg.reshape(-1, 3)[:, :2]
            widths[i] = float((pts.max(axis=0) - pts.min(axis=0)).max())
    return zs, widths


def plausibility_problem(mesh: trimesh.Trimesh, category: Category, result: LabelResult) -> str | None:
    """Why `mesh` cannot be a `category` container (None when it can).

    Open containers need a cavity (a closed box labelled nonstem/stem finds none);
    stem glasses also need a narrow stem: some cross-section in the lower part at
    most half as wide as the widest one.
    """
    category = Category.parse(category)
    if category is Category.BOX:
        return None
    area = mesh.area_faces
    share = float(area[result.labels == C].sum() / max(area.sum(), 1e-30))
    sheet_share = float(result.stats.get("single_sheet_area", 0.0)) / max(float(area.sum()), 1e-30)
    if share < 0.05 and sheet_share > 0.6:
        return (
            f"the walls are single surfaces without thickness ({100 * sheet_share:.0f}% of the area): "
            "one label per face cannot be graspable outside and contain inside; pass --thicken 1 "
            "(adds a contain skin 1 mm inside) or give the walls thickness"
        )
    if share < 0.05:
        return (
            f"no open cavity found ({100 * share:.1f}% of the area faces an opening) for category "
            f"{category.label}: is it closed (a box), or not z-up (try --up)?"
        )
    if category is Category.STEM:
        zs, widths = _widths(mesh)
        lower = widths[: int(0.7 * len(widths))]
        if widths.max() <= 0 or lower.min() > 0.5 * widths.max():
            return (
                f"no narrow stem found (narrowest lower cross-section {lower.min():.4g} vs widest "
                f"{widths.max():.4g}) for category stem: use nonstem or box"
            )
    return None
