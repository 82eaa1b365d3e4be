"""Cups and glasses: surfaces of revolution of one closed 2D profile, labelled by construction.

Construction: a closed (r, z) profile (underside, outer wall, rounded rim, inner
wall, inner bottom) is revolved about z, so the container is watertight with
walls of a known thickness, and the profile segment a face comes from gives its
ground-truth label. The rim is graspable (CHOC-FORMAT.md section 3: a hand
touches it), so the boundary is its inner edge: see `rim_boundary` for the exact
rule (cap segments whose material-outward normal is within 45 degrees of the
opening's axis are rim). From there the cavity, down the inner wall to the inner
bottom, is `contain`; the rest (rim, outer wall, underside, foot, stem, handle)
is `graspable`. Mug handles are a closed swept tube whose flat ends sit inside
the 3 mm wall (a second watertight component, nothing pokes into the cavity).

Frame: metres, z up, origin at the centre of the base, on the axis; mug handles
stick out along +x.
"""

from __future__ import annotations

import math

import numpy as np

from chocaff.core.classes import Affordance
from chocaff.mesh.catalogue import ContainerSpec, spec
from chocaff.mesh.solid import outward

#: Angular sections of every surface of revolution (0.3% radial chord error).
SECTIONS = 40

G = int(Affordance.GRASPABLE)
C = int(Affordance.CONTAIN)


def profile(object_id: int) -> tuple[np.ndarray, np.ndarray]:
    """The closed (r, z) profile revolved for an open container, and each segment's label.

    The profile runs from the underside's centre to the inner bottom's centre
    (both on the axis); closing it along the axis gives a simple polygon, the
    cross-section of the material. Boxes have none (ValueError).
    """
    s = spec(object_id)
    if s.shape == "cup":
        pts, labels, _ = cup_profile(s)
        return pts, labels
    if s.shape == "stem":
        return stem_profile(s)
    raise ValueError(f"object {object_id} ({s.kind}) is not a surface of revolution")


def _arc(centre: np.ndarray, radius: float, a0: float, a1: float, n: int) -> np.ndarray:
    t = np.linspace(a0, a1, n + 1)
    return np.stack([centre[0] + radius * np.cos(t), centre[1] + radius * np.sin(t)], axis=1)


def _offset(curve: np.ndarray, d: float) -> np.ndarray:
    """Offset a 2D (r, z) polyline by `d` along its right-hand normal (dz, -dr), mitred.

    For a wall drawn upwards the right-hand normal points away from the axis; for
    a cavity drawn from the axis outwards it points into the material.
    A first point on the axis moves straight down (the profile is mirror-symmetric there).
    """
    seg = np.diff(curve, axis=0)
    seg /= np.linalg.norm(seg, axis=1, keepdims=True)
    n_seg = np.stack([seg[:, 1], -seg[:, 0]], axis=1)
    normals = np.empty_like(curve)
    normals[0], normals[-1] = n_seg[0], n_seg[-1]
    mid = n_seg[:-1] + n_seg[1:]
    mid /= np.linalg.norm(mid, axis=1, keepdims=True)
    normals[1:-1] = mid / np.clip(np.sum(mid * n_seg[1:], axis=1), 0.5, None)[:, None]
    out = curve + d * normals
    if curve[0, 0] == 0.0:
        out[0] = (0.0, curve[0, 1] + d * -1.0 / max(abs(n_seg[0, 1]), 0.3))
    return out


def _interp_r(curve: np.ndarray, z: float) -> float:
    """Radius of a curve whose z increases, at height z."""
    return float(np.interp(z, curve[:, 1], curve[:, 0]))


def _level_top(curve: np.ndarray, z: float) -> np.ndarray:
    """Cut or extend a curve whose z increases so that it ends exactly at height z."""
    keep = curve[curve[:, 1] < z - 1e-6]
    a, b = (keep[-1], curve[len(keep)]) if len(keep) < len(curve) else (keep[-2], keep[-1])
    end = a + (b - a) * (z - a[1]) / (b[1] - a[1])
    return np.concatenate([keep, end[None]])


def _rim(outer_end: np.ndarray, inner_end: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Half-round rim from the outer wall's top to the inner wall's top, bulging along `up`.

    Three points: halfway to the apex, the apex (the rim's highest point, where a
    lid over the opening rests), halfway down to the inner wall.
    """
    centre = (outer_end + inner_end) / 2
    radius = float(np.linalg.norm(outer_end - centre))
    u = (outer_end - centre) / radius
    w = up - np.dot(up, u) * u
    w /= np.linalg.norm(w)
    apex = math.atan2(w[1], u[1]) % (2 * math.pi)
    ang = np.array([apex / 2, apex, (apex + math.pi) / 2])
    return centre + radius * (np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * w)


#: A rim-cap segment whose material-outward normal is within this angle of the opening's axis
#: (+z) is rim (graspable); the labeller uses the same angle (labeller.DEFAULTS["rim_max_angle_deg"]).
RIM_MAX_ANGLE_DEG = 45.0


def segment_normals(profile: np.ndarray) -> np.ndarray:
    """Material-outward unit normals (r, z) of the segments of a closed profile.

    Profiles run counter-clockwise in the (r, z) half-plane (out along the
    underside, up the outer wall, inwards over the rim, down the cavity), so the
    material is on the left and the outward normal of a step (dr, dz) is (dz, -dr).
    """
    d = np.diff(profile, axis=0)
    n = np.stack([d[:, 1], -d[:, 0]], axis=1)
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def rim_boundary(profile: np.ndarray, first_cap: int, n_cap: int) -> int:
    """Index of the first `contain` segment: the inner edge of the rim.

    The rim cap is the rounded top joining the outer and the inner wall, segments
    `first_cap .. first_cap + n_cap - 1` (outer to inner). The rim is the part of
    the cap a hand resting on the opening touches: its segments whose
    material-outward normal points within RIM_MAX_ANGLE_DEG (45 degrees) of the
    opening's axis (+z). Contain starts at the first cap segment after the last
    such segment, where the surface turns down into the cavity (on a half-round
    cap over a vertical wall: the segment from 45 to 90 degrees off the axis),
    and runs down the inner wall to the inner bottom. Cap segments on the outer
    side, before the rim, are outer wall and stay graspable.
    """
    cos_max = math.cos(math.radians(RIM_MAX_ANGLE_DEG))
    up = segment_normals(profile)[first_cap : first_cap + n_cap, 1] >= cos_max
    if not up.any():
        raise AssertionError("rim cap without an upward-facing segment")
    return first_cap + int(np.flatnonzero(up)[-1]) + 1


def cup_profile(s: ContainerSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closed (r, z) profile of a cup/mug/tumbler/glass, per-segment labels, and its outer wall."""
    h, rb, rt, t, b = s.param("h"), s.param("rb"), s.param("rt"), s.param("t"), s.param("b")
    bulge, flare, foot = s.param("bulge", 0.0), s.param("flare", 1.0), s.param("foot", 0.0)
    chamfer = min(0.002, 0.5 * b)
    # Outer wall: from the chamfer at the base up to where the rim's half-round starts.
    top = h - t / 2
    q = np.linspace(0.0, 1.0, 15)
    z = chamfer + (top - chamfer) * q
    r = rb + (rt - rb) * q**flare + bulge * np.sin(math.pi * q)
    wall = np.stack([r, z], axis=1)
    inner = _level_top(_offset(wall, -t), top)
    # Underside: flat, or a foot ring with a recessed centre.
    if foot > 0:
        ring = max(0.006, 0.15 * rb)
        under = [(0.0, foot), (rb - ring, foot), (rb - ring + foot, 0.0), (rb - chamfer, 0.0)]
    else:
        under = [(0.0, 0.0), (rb - chamfer, 0.0)]
    # Level rim: a half-ellipse over the horizontal gap, t/2 high, so its top is exactly at h.
    half_gap = (wall[-1, 0] - inner[-1, 0]) / 2
    ang = np.linspace(0.0, math.pi, 5)[1:-1]
    rim = np.stack([wall[-1, 0] - half_gap * (1 - np.cos(ang)), top + t / 2 * np.sin(ang)], axis=1)
    # Inner wall from the rim down to the base, then a fillet into the inner bottom.
    fillet = min(0.004, 0.25 * rb)
    keep = inner[inner[:, 1] > b + fillet + 1e-4]
    r_f = _interp_r(inner, b + fillet)
    corner = _arc(np.array([r_f - fillet, b + fillet]), fillet, 0.0, -math.pi / 2, 3)
    inner_part = np.concatenate([keep[::-1], corner, [(0.0, b)]])
    profile = np.concatenate([np.array(under), wall, rim, inner_part])
    # The rim cap runs from the outer wall's top (wall[-1]) over rim[0..2] to the inner wall's top.
    first_cap = len(under) + len(wall) - 1
    labels = np.full(len(profile) - 1, G, dtype=np.uint8)
    labels[rim_boundary(profile, first_cap, len(rim) + 1):] = C
    return profile, labels, wall


def stem_profile(s: ContainerSpec) -> tuple[np.ndarray, np.ndarray]:
    """Closed (r, z) profile of a stemmed glass: foot, stem, bowl, rim, cavity."""
    fr, ft, frise = s.param("fr"), s.param("ft"), s.param("frise")
    sr, sh, knob, t = s.param("sr"), s.param("sh"), s.param("knob", 0.0), s.param("t")
    bowl, A, B = int(s.param("bowl")), s.param("A"), s.param("B")
    z0 = ft + frise + sh + t  # lowest point of the cavity
    # Cavity curve from the axis up to the rim's inner edge.
    if bowl == 1:  # cocktail (martini) cone
        q = np.linspace(0.0, 1.0, 12)
        cavity = np.stack([A * q, z0 + B * q], axis=1)
    else:  # ellipse: wine (cut above the widest point: tulip), flute, goblet; coupe = shallow half
        cut = 0.0 if bowl == 2 else s.param("cut")
        phi = np.linspace(0.0, math.pi / 2 + math.asin(min(cut, 0.95)), 22)
        cavity = np.stack([A * np.sin(phi), z0 + B - B * np.cos(phi)], axis=1)
    outer = _offset(cavity, t)
    # Stem joins the bowl's outside where that reaches the stem radius.
    j = int(np.argmax(outer[:, 0] > sr))
    z_join = float(np.interp(sr, outer[j - 1 : j + 1, 0], outer[j - 1 : j + 1, 1]))
    e = ft / 2
    foot = [(0.0, 0.0), (fr - e, 0.0)]
    foot += [tuple(p) for p in _arc(np.array([fr - e, e]), e, -math.pi / 2, math.pi / 2, 4)[1:]]
    q = np.linspace(0.0, 1.0, 7)[1:]
    foot_top = np.stack([fr - e - (fr - e - sr - 0.004) * q, ft + frise * q**2.5], axis=1)
    neck = [(sr + 0.004 * (1 - math.sin(a)), ft + frise + 0.004 * (1 - math.cos(a))) for a in np.linspace(0, math.pi / 2, 4)[1:]]
    zs = ft + frise + 0.004
    stem_pts = []
    if knob > 0:
        zk = zs + 0.45 * (z_join - zs)
        for k in np.linspace(-1.0, 1.0, 7):
            stem_pts.append((sr + (knob - sr) * math.cos(k * math.pi / 2), zk + 0.6 * knob * k))
    stem_pts.append((sr, z_join))
    rim = _rim(outer[-1], cavity[-1], outer[-1] - outer[-2])
    profile = np.concatenate([np.array(foot), foot_top, np.array(neck), np.array(stem_pts), outer[j:], rim, cavity[::-1]])
    labels = np.full(len(profile) - 1, G, dtype=np.uint8)
    # The rim cap runs from the bowl's outer top (outer[-1]) over rim[0..2] to the cavity's top.
    first_cap = len(profile) - len(cavity) - len(rim) - 1
    labels[rim_boundary(profile, first_cap, len(rim) + 1):] = C
    return profile, labels


def revolve(profile: np.ndarray, seg_labels: np.ndarray, sections: int = SECTIONS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Revolve a closed (r, z) profile (first and last point on the axis) about z.

    Axis points become single vertices (triangle fans), so the surface is watertight
    with no degenerate faces. Faces are oriented outwards (positive volume).
    """
    if profile[0, 0] != 0.0 or profile[-1, 0] != 0.0 or np.any(profile[1:-1, 0] <= 0):
        raise AssertionError("profile must start and end on the axis and stay off it in between")
    ang = 2 * math.pi * np.arange(sections) / sections
    cos, sin = np.cos(ang), np.sin(ang)
    verts = [np.array([[0.0, 0.0, profile[0, 1]]])]
    index = [np.array([0])]
    nxt = 1
    for r, z in profile[1:-1]:
        verts.append(np.stack([r * cos, r * sin, np.full(sections, z)], axis=1))
        index.append(np.arange(nxt, nxt + sections))
        nxt += sections
    verts.append(np.array([[0.0, 0.0, profile[-1, 1]]]))
    index.append(np.array([nxt]))
    k = np.arange(sections)
    k1 = (k + 1) % sections
    faces, labels = [], []
    for i in range(len(profile) - 1):
        a, b = index[i], index[i + 1]
        if len(a) == 1:
            f = np.stack([np.full(sections, a[0]), b[k1], b[k]], axis=1)
        elif len(b) == 1:
            f = np.stack([a[k], a[k1], np.full(sections, b[0])], axis=1)
        else:
            f = np.concatenate([np.stack([a[k], a[k1], b[k1]], axis=1), np.stack([a[k], b[k1], b[k]], axis=1)])
        faces.append(f)
        labels.append(np.full(len(f), seg_labels[i], dtype=np.uint8))
    v, f = np.concatenate(verts), np.concatenate(faces)
    f = outward(v, f)
    return v, f, np.concatenate(labels)


def cup_mesh(s: ContainerSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    profile, seg_labels, wall = cup_profile(s)
    v, f, lab = revolve(profile, seg_labels)
    if not s.has_handle:
        return v, f, lab
    hv, hf = _handle(s, wall)
    return np.concatenate([v, hv]), np.concatenate([f, hf + len(v)]), np.concatenate([lab, np.full(len(hf), G, np.uint8)])


def _handle(s: ContainerSpec, wall: np.ndarray, n_path: int = 28, n_ring: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """A closed elliptical tube along a D-shaped Bezier loop in the x-z plane (+x side).

    Both ends run horizontally into the wall and are capped `inset` inside the
    outer surface, so they stay inside the wall material and the cavity is clean.
    """
    h, t = s.param("h"), s.param("t")
    zl, zh = s.param("hlo") * h, s.param("hhi") * h
    reach, ha, hb = s.param("hreach"), s.param("ha"), s.param("hb")
    inset = 0.45 * t

    def end(z: float, rise: float) -> tuple[np.ndarray, np.ndarray]:
        # The tube leaves the wall along the wall's normal, so its flat cap lies parallel to the wall.
        r = _interp_r(wall, z)
        slope = (_interp_r(wall, z + 1e-4) - _interp_r(wall, z - 1e-4)) / 2e-4
        n = np.array([1.0, -slope]) / math.hypot(1.0, slope)
        p = np.array([r, z]) - inset * n
        return p, p + n * (inset + reach) / n[0] + np.array([0.0, rise])

    p0, p1 = end(zl, -0.1 * (zh - zl))
    p3, p2 = end(zh, 0.1 * (zh - zl))
    u = np.linspace(0.0, 1.0, n_path)[:, None]
    path = (1 - u) ** 3 * p0 + 3 * (1 - u) ** 2 * u * p1 + 3 * (1 - u) * u**2 * p2 + u**3 * p3
    d = (1 - u) ** 2 * (p1 - p0) + 2 * (1 - u) * u * (p2 - p1) + u**2 * (p3 - p2)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    # Frame: tangent (dx, 0, dz); in-plane normal (-dz, 0, dx); y across the handle.
    centre = np.stack([path[:, 0], np.zeros(n_path), path[:, 1]], axis=1)
    nrm = np.stack([-d[:, 1], np.zeros(n_path), d[:, 0]], axis=1)
    ang = 2 * math.pi * np.arange(n_ring) / n_ring
    ring = hb * np.cos(ang)[None, :, None] * nrm[:, None, :] + ha * np.sin(ang)[None, :, None] * np.array([0.0, 1.0, 0.0])
    tube = (centre[:, None, :] + ring).reshape(-1, 3)
    verts = np.concatenate([tube, centre[[0, -1]]])
    k = np.arange(n_ring)
    k1 = (k + 1) % n_ring
    faces = []
    for i in range(n_path - 1):
        a, b = i * n_ring + k, i * n_ring + k1
        c, e = (i + 1) * n_ring + k, (i + 1) * n_ring + k1
        faces += [np.stack([a, b, e], axis=1), np.stack([a, e, c], axis=1)]
    c0, c1 = len(tube), len(tube) + 1
    last = (n_path - 1) * n_ring
    faces += [np.stack([np.full(n_ring, c0), k1, k], axis=1), np.stack([np.full(n_ring, c1), last + k, last + k1], axis=1)]
    f = np.concatenate(faces)
    f = outward(verts, f)
    return verts, f


def stem_mesh(s: ContainerSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    profile, seg_labels = stem_profile(s)
    return revolve(profile, seg_labels)
