"""The procedural arm (chocaff 0.2's): a hand and arm built from primitives, as a HandModel.

Why procedural: MANO's licence forbids redistributing its model, and a grasp
dataset only needs a plausible, articulated arm silhouette with believable
contacts. The hand is built from primitives an adult hand is close to: a boxy
superellipsoid palm, fingers of three tapered capsules each (joint spheres of
equal radius on both sides of a joint, so bent fingers stay smooth), an
opposable thumb whose metacarpal doubles as the thenar eminence, and a swept
forearm plus upper arm with elliptical sections (long enough to leave the frame
toward the camera). The capsules the fitter closes are the mesh itself, so its
grasps meet the looser contact rule of chocaff 0.2 (`contact.PROCEDURAL_RULE`).
Frame and digit chains: `chocaff.hands.model`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from chocaff.hands.contact import PROCEDURAL_RULE
from chocaff.hands.model import Digit, HandMesh, HandModel, HandPose, arm_direction, unit


def _finger(name, base, splay_deg, lengths, radii) -> Digit:
    s = math.radians(splay_deg)
    return Digit(
        name=name,
        base=base,
        direction=(math.cos(s), math.sin(s), 0.0),
        axis=(-math.sin(s), math.cos(s), 0.0),
        lengths=lengths,
        radii=radii,
        lower=(-0.35, 0.0, 0.0),
        upper=(1.60, 1.85, 1.35),
        rates=(1.0, 1.15, 0.8),
        start=(-0.10, 0.10, 0.05),
    )


@dataclass(frozen=True)
class ProceduralHand(HandModel):
    """Dimensions of an adult hand and arm (metres); the default is about 18.8 cm long.

    Palm: superellipsoid from x = palm_x0 to palm_x1, half width tapering from
    wrist to knuckles, half thickness `palm_half_thickness`. Arm: sections
    (distance from the wrist, half width, half thickness) swept along -x.
    """

    palm_x0: float = -0.004
    palm_x1: float = 0.100
    palm_half_width_wrist: float = 0.030
    palm_half_width_knuckles: float = 0.041
    palm_half_thickness: float = 0.0135
    arm_sections: tuple[tuple[float, float, float], ...] = (
        (-0.012, 0.027, 0.0140),
        (0.012, 0.028, 0.0180),
        (0.040, 0.030, 0.0215),
        (0.080, 0.034, 0.026),
        (0.140, 0.039, 0.031),
        (0.200, 0.040, 0.033),
        (0.255, 0.038, 0.034),
        (0.290, 0.041, 0.039),
        (0.360, 0.046, 0.044),
        (0.460, 0.049, 0.047),
        (0.580, 0.050, 0.048),
    )

    contact_rule = PROCEDURAL_RULE

    @property
    def arm_length(self) -> float:
        return self.arm_sections[-1][0]

    def mesh(self, pose: HandPose) -> HandMesh:
        """A union of overlapping closed shells: palm, arm, and three capsules per digit."""
        verts, faces, part, tips, regions = [], [], [], [], []
        n = 0

        def add(v, f, pid):
            nonlocal n
            verts.append(v)
            faces.append(f + n)
            part.append(np.full(len(v), pid))
            n += len(v)

        add(*palm_mesh(self), 0)
        add(*arm_mesh(self, pose), 1)
        for k, (digit, angles) in enumerate(zip(self.posed_digits(pose), pose.angles)):
            j = digit.joints(angles)
            for i in range(3):
                u = unit(j[i + 1] - j[i])
                link_pad = unit(np.cross(unit(digit.axis), u))
                cap1 = 3 if i == 2 else 2
                v, f, pad_idx, region = capsule_mesh(j[i], j[i + 1], digit.radii[i], digit.radii[i + 1], link_pad, cap1=cap1)
                if i == 2:
                    tips.append(n + pad_idx)
                    regions.append(n + region)
                add(v, f, 2 + k)
        return HandMesh(np.concatenate(verts), np.concatenate(faces).astype(np.int64), tuple(tips), np.concatenate(part), tuple(regions))


def procedural_hand() -> ProceduralHand:
    """The procedural arm of chocaff 0.2 (`build-grasps --hand procedural`)."""
    thumb = Digit(
        name="thumb",
        base=(0.026, 0.024, -0.006),
        direction=(0.0, 0.30, -1.0),
        axis=(-0.25, -1.0, 0.0),
        lengths=(0.044, 0.031, 0.0175),
        radii=(0.0135, 0.0105, 0.0094, 0.0084),
        lower=(-0.9, -0.3, -0.2),
        upper=(1.0, 1.0, 1.3),
        rates=(1.0, 0.7, 0.9),
        start=(-0.6, 0.0, 0.0),
    )
    d = unit((0.85, 0.45, -0.25))
    adducted = Digit(
        name="thumb",
        base=(0.030, 0.027, -0.004),
        direction=tuple(d),
        axis=tuple(unit(np.cross(d, (0.0, 0.0, -1.0)))),
        lengths=thumb.lengths,
        radii=thumb.radii,
        lower=(-0.3, -0.2, -0.2),
        upper=(0.9, 0.9, 1.2),
        rates=(1.0, 0.7, 0.9),
        start=(-0.2, 0.0, 0.0),
    )
    return ProceduralHand(
        thumb_variants=(adducted,),
        digits=(
            thumb,
            _finger("index", (0.092, 0.0265, -0.001), 5.0, (0.040, 0.024, 0.0125), (0.0097, 0.0087, 0.0079, 0.0072)),
            _finger("middle", (0.096, 0.0075, -0.001), 1.0, (0.044, 0.027, 0.0135), (0.0100, 0.0090, 0.0082, 0.0074)),
            _finger("ring", (0.092, -0.0105, -0.001), -4.0, (0.041, 0.026, 0.0130), (0.0094, 0.0085, 0.0077, 0.0070)),
            _finger("little", (0.084, -0.0270, -0.001), -10.0, (0.033, 0.019, 0.0110), (0.0084, 0.0076, 0.0069, 0.0062)),
        )
    )


# ----------------------------------------------------------------------------------------------
# mesh


def _grid_faces(n_rings: int, n_around: int, offset: int = 0) -> np.ndarray:
    """Quads between consecutive closed rings, as triangles (outward for rings advancing along the
    axis with angle increasing right-handedly about it)."""
    i = np.arange(n_rings - 1)[:, None]
    j = np.arange(n_around)[None, :]
    a = i * n_around + j
    b = i * n_around + (j + 1) % n_around
    c = (i + 1) * n_around + (j + 1) % n_around
    d = (i + 1) * n_around + j
    tris = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return tris + offset


def _fan(centre: int, ring_start: int, n_around: int, reverse: bool) -> np.ndarray:
    j = np.arange(n_around)
    a = ring_start + j
    b = ring_start + (j + 1) % n_around
    c = np.full(n_around, centre)
    return np.stack([c, b, a] if reverse else [c, a, b], -1)


def capsule_mesh(p0, p1, r0: float, r1: float, pad_dir, n_around: int = 12, cap0: int = 2, cap1: int = 3):
    """A tapered capsule from sphere (p0, r0) to (p1, r1).

    Returns vertices, faces, the index of the pad vertex at the tip centre ring (the
    vertex on the side `pad_dir` points to) and the indices of the distal hemisphere's
    vertices (the fingertip region).
    """
    p0 = np.asarray(p0, float)
    p1 = np.asarray(p1, float)
    u = unit(p1 - p0)
    length = float(np.linalg.norm(p1 - p0))
    e1 = np.asarray(pad_dir, float) - np.dot(pad_dir, u) * u
    e1 = unit(e1)
    e2 = np.cross(u, e1)
    offs, rads = [], []
    for k in range(1, cap0 + 1):
        phi = 0.5 * math.pi * k / cap0
        offs.append(-r0 * math.cos(phi))
        rads.append(r0 * math.sin(phi))
    pad_ring = len(offs)
    for k in range(cap1):
        phi = 0.5 * math.pi * (1.0 - k / cap1)
        offs.append(length + r1 * math.cos(phi))
        rads.append(r1 * math.sin(phi))
    psi = 2 * math.pi * np.arange(n_around) / n_around
    ring_dirs = np.cos(psi)[:, None] * e1 + np.sin(psi)[:, None] * e2
    rings = [p0 + o * u + r * ring_dirs for o, r in zip(offs, rads)]
    n_r = len(rings)
    verts = np.concatenate([np.concatenate(rings), (p0 - r0 * u)[None], (p1 + r1 * u)[None]])
    faces = [_grid_faces(n_r, n_around)]
    pole0, pole1 = n_r * n_around, n_r * n_around + 1
    faces.append(_fan(pole0, 0, n_around, reverse=True))
    faces.append(_fan(pole1, (n_r - 1) * n_around, n_around, reverse=False))
    tip_region = np.concatenate([np.arange(pad_ring * n_around, n_r * n_around), [pole1]])
    return verts, np.concatenate(faces), pad_ring * n_around, tip_region


def _superellipse(psi: np.ndarray, e: float) -> tuple[np.ndarray, np.ndarray]:
    c, s = np.cos(psi), np.sin(psi)
    return np.sign(c) * np.abs(c) ** e, np.sign(s) * np.abs(s) ** e


def palm_mesh(model: ProceduralHand, n_lat: int = 12, n_around: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """Boxy superellipsoid palm, long axis x, width tapering from wrist to knuckles."""
    a = 0.5 * (model.palm_x1 - model.palm_x0)
    cx = 0.5 * (model.palm_x1 + model.palm_x0)
    eta = np.linspace(-0.5 * math.pi, 0.5 * math.pi, n_lat)[1:-1]
    psi = 2 * math.pi * np.arange(n_around) / n_around
    se, ce = np.sin(eta), np.cos(eta)
    fx = np.sign(se) * np.abs(se) ** 0.35
    fr = np.abs(ce) ** 0.35
    cy, cz = _superellipse(psi, 0.45)
    x = cx + a * fx[:, None] * np.ones_like(psi)[None]
    frac = np.clip((x - model.palm_x0) / (model.palm_x1 - model.palm_x0), 0, 1)
    half_w = model.palm_half_width_wrist + (model.palm_half_width_knuckles - model.palm_half_width_wrist) * np.sqrt(frac)
    y = half_w * fr[:, None] * cy[None]
    z = model.palm_half_thickness * fr[:, None] * cz[None]
    rings = np.stack([x, y, z], -1).reshape(-1, 3)
    n_r = len(eta)
    verts = np.concatenate([rings, [[model.palm_x0, 0, 0], [model.palm_x1, 0, 0]]])
    # rings advance along +x with psi turning from +y to +z: right-handed about +x
    faces = [_grid_faces(n_r, n_around)]
    faces.append(_fan(n_r * n_around, 0, n_around, reverse=True))
    faces.append(_fan(n_r * n_around + 1, (n_r - 1) * n_around, n_around, reverse=False))
    return verts, np.concatenate(faces)


def arm_mesh(model: ProceduralHand, pose: HandPose, n_around: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Forearm and upper arm swept from the wrist along `arm_direction`, open nowhere (end caps)."""
    d = arm_direction(pose)
    # section frame: width along the hand's y (made orthogonal to d), thickness completes it
    ew = unit(np.array([0.0, 1.0, 0.0]) - d[1] * d)
    et = np.cross(d, ew)
    psi = 2 * math.pi * np.arange(n_around) / n_around
    cw, ct = _superellipse(psi, 0.8)
    rings = []
    for s, hw, ht in model.arm_sections:
        rings.append(s * d + hw * cw[:, None] * ew + ht * ct[:, None] * et)
    n_r = len(rings)
    verts = np.concatenate([np.concatenate(rings), [model.arm_sections[0][0] * d, model.arm_sections[-1][0] * d]])
    # rings advance along d with psi turning from ew to et (ew x et = d): right-handed
    faces = [_grid_faces(n_r, n_around)]
    faces.append(_fan(n_r * n_around, 0, n_around, reverse=True))
    faces.append(_fan(n_r * n_around + 1, (n_r - 1) * n_around, n_around, reverse=False))
    return verts, np.concatenate(faces)
