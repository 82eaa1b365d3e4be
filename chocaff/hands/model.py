"""The hand model's records: digits, poses, meshes, and the kinematics every arm shares.

Why a module of its own: the grasp fitter, the grasp builder and every arm
(`chocaff.hands.procedural`, `chocaff.hands.anatomy`) work on these records, so
they sit below all of them and import none of them. An arm is a `HandModel`
subclass: its digits here, and its own mesh, skin and contact rule as methods
and attributes; `chocaff.hands.arms.hand_model(name)` picks one by name.

Hand frame (right hand): origin at the wrist joint centre, +x distal (toward the
middle finger), +y radial (toward the thumb), +z dorsal (the back of the hand);
the palm faces -z. Units are metres. A left hand is the mirror image (y -> -y)
with reversed triangle winding, see `mirror_y`.

Each digit is a planar chain: every joint turns about the digit's own flexion
axis, positive angles curl toward the palm. That is all a grasp fitter needs
(close each joint until contact) and keeps the geometry pure and cheap.
"""

from __future__ import annotations

import abc
import functools
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, ClassVar

import numpy as np

from chocaff._compat import moved

if TYPE_CHECKING:
    from chocaff.hands.contact import ContactRule

DIGITS: tuple[str, ...] = ("thumb", "index", "middle", "ring", "little")

#: A digit's posed skin as the fitter sees it: angles -> (vertices in the hand frame, link of each vertex).
DigitSkin = Callable[[tuple[float, float, float]], tuple[np.ndarray, np.ndarray]]


def unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def rotation(axis, angle: float) -> np.ndarray:
    """Rotation matrix about a unit axis (Rodrigues)."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / math.sqrt(float(a @ a))
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)


@dataclass(frozen=True)
class Digit:
    """One finger or the thumb: joint centres follow base + sum(length_i * d_i).

    `radii` are the capsule radii at the first joint, the two inner joints and the
    tip centre; `lower`/`upper` the joint limits and `rates` the closing speeds
    (coupled flexion, as tendons couple PIP and DIP in a real finger).
    """

    name: str
    base: tuple[float, float, float]
    direction: tuple[float, float, float]
    axis: tuple[float, float, float]
    lengths: tuple[float, float, float]
    radii: tuple[float, float, float, float]
    lower: tuple[float, float, float]
    upper: tuple[float, float, float]
    rates: tuple[float, float, float]
    start: tuple[float, float, float]
    #: Measured joint centres at zero angles (base .. tip), for a skinned mesh whose rest chain is not
    #: straight; None: the straight chain base + sum(length_i * direction).
    rest_joints: tuple[tuple[float, float, float], ...] | None = None

    def link_transforms(self, angles) -> np.ndarray:
        """(3, 4, 4) rigid transforms taking the rest pose of links 0..2 to their posed place: joint i turns
        about `axis` through where the joints before it moved it (forward kinematics)."""
        rest = np.asarray(self.rest_joints if self.rest_joints is not None else self.joints((0.0, 0.0, 0.0)),
                          dtype=np.float64)
        out = np.zeros((3, 4, 4))
        m = np.eye(4)
        for i in range(3):
            r = rotation(self.axis, float(angles[i]))
            pivot = m[:3, :3] @ rest[i] + m[:3, 3]
            step = np.eye(4)
            step[:3, :3] = r
            step[:3, 3] = pivot - r @ pivot
            m = step @ m
            out[i] = m
        return out

    def joints(self, angles) -> np.ndarray:
        """(4, 3) joint centres: base, two inner joints, tip centre."""
        if self.rest_joints is not None:
            rest = np.asarray(self.rest_joints, dtype=np.float64)
            mats = self.link_transforms(angles)
            return np.concatenate([rest[:1], np.einsum("kij,kj->ki", mats[:, :3, :3], rest[1:]) + mats[:, :3, 3]])
        base = np.asarray(self.base, dtype=np.float64)
        d0 = unit(self.direction)
        pts = [base]
        total = 0.0
        for length, ang in zip(self.lengths, angles):
            total += float(ang)
            pts.append(pts[-1] + length * (rotation(self.axis, total) @ d0))
        return np.stack(pts)

    def pad_direction(self, angles) -> np.ndarray:
        """Unit vector from the distal axis toward the finger pad (the side that closes onto things)."""
        j = self.joints(angles)
        u = unit(j[3] - j[2])
        return unit(np.cross(unit(self.axis), u))


@dataclass(frozen=True)
class HandModel(abc.ABC):
    """An arm the fitter can close: its digits (kinematic chains) and how far its forearm reaches.

    Subclasses are the arms (`ProceduralHand`, `AnatomicalHand`); each says, as
    methods and class attributes, what differs between them: its mesh, the skin
    its digits move (checked while they close), whether its own palm is an
    obstacle to its fingers, the contact rule its grasps must meet, and how it
    is described in a grasp table.
    """

    digits: tuple[Digit, ...]
    #: Other thumb postures the fitter may choose (index 1..): e.g. adducted along the index finger
    #: when the palm lies flat on a face and an opposed thumb would have to enter the object.
    thumb_variants: tuple[Digit, ...] = ()
    #: Wrist to elbow, metres.
    elbow_at: float = 0.27
    #: Unit direction wrist -> elbow in the hand frame with the wrist straight.
    forearm: tuple[float, float, float] = (-1.0, 0.0, 0.0)

    #: The rule a fitted grasp of this arm must meet (chocaff.hands.contact).
    contact_rule: ClassVar[ContactRule]
    #: The distal links of every digit also stop at the arm's own palm (skin whose capsule proxies are
    #: conservative could otherwise curl through it).
    palm_is_obstacle: ClassVar[bool] = False
    #: What the grasp table says the arm is (None: nothing beyond its measurements).
    description: ClassVar[str | None] = None

    @property
    def hand_length(self) -> float:
        """Wrist centre to the middle fingertip, fingers straight."""
        m = self.digit("middle")
        return float(m.base[0] + sum(m.lengths) + m.radii[3])

    @property
    @abc.abstractmethod
    def arm_length(self) -> float:
        """Wrist to the farthest end of the arm mesh, metres."""

    @abc.abstractmethod
    def mesh(self, pose: HandPose) -> HandMesh:
        """The hand+arm triangle mesh in the hand frame, with its part and fingertip markers."""

    def digit_skin(self, k: int, digit: Digit) -> DigitSkin | None:
        """The skin vertices digit k (as `digit`) moves, posed by its angles, for the fitter to check while the
        digit closes; None where the capsule proxies are the skin."""
        return None

    def digit(self, name: str) -> Digit:
        return self.digits[DIGITS.index(name)]

    def thumb(self, variant: int = 0) -> Digit:
        return self.digits[0] if variant == 0 else self.thumb_variants[variant - 1]

    def posed_digits(self, pose: HandPose) -> tuple[Digit, ...]:
        return (self.thumb(pose.thumb_variant),) + self.digits[1:]


@dataclass(frozen=True)
class HandPose:
    """Joint angles (5 digits x 3 joints, radians, DIGITS order) and the forearm's bend at the wrist."""

    angles: tuple[tuple[float, float, float], ...]
    wrist_flex: float = 0.0  # + turns the forearm toward the back of the hand (dorsal)
    wrist_deviation: float = 0.0  # + turns the forearm toward the thumb side
    thumb_variant: int = 0  # 0: opposed thumb, k: model.thumb_variants[k - 1]

    @staticmethod
    def open(model: HandModel) -> HandPose:
        return HandPose(tuple(d.start for d in model.digits))


# ----------------------------------------------------------------------------------------------
# collision proxies


@dataclass(frozen=True)
class DigitSamples:
    """Axis sample points of one digit's links: point (n, 3), radius (n,), link index (n,)."""

    points: np.ndarray
    radii: np.ndarray
    link: np.ndarray


def digit_samples(digit: Digit, angles, spacing: float = 0.0025) -> DigitSamples:
    """Points along each link's axis with the capsule radius there (a capsule clears an
    obstacle when every axis point is farther than its radius). Links after the first start
    a little past their joint, so a touching joint sphere counts for the proximal link only
    and the distal link keeps closing until its own pad touches (the tip settles onto flat
    faces; the part skipped lies within a millimetre of the joint sphere)."""
    j = digit.joints(angles)
    t, link, radii = _sample_layout(digit, spacing)
    pts = j[link] + t[:, None] * (j[link + 1] - j[link])
    return DigitSamples(pts, radii, link)


@functools.lru_cache(maxsize=64)
def _sample_layout(digit: Digit, spacing: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ts, links, rads = [], [], []
    for i in range(3):
        n = max(2, math.ceil(digit.lengths[i] / spacing) + 1)
        t = np.linspace(0.0, 1.0, n)
        if i > 0:  # the joint sphere is the previous link's end: contact there is that link's
            t = t[t >= (0.3 if i == 1 else 0.5)]
        ts.append(t)
        links.append(np.full(len(t), i))
        rads.append(digit.radii[i] + t * (digit.radii[i + 1] - digit.radii[i]))
    return np.concatenate(ts), np.concatenate(links), np.concatenate(rads)


def arm_direction(pose: HandPose, forearm=(-1.0, 0.0, 0.0)) -> np.ndarray:
    """Unit direction from the wrist toward the elbow, in the hand frame (`forearm`: with the wrist straight)."""
    d = np.asarray(forearm, dtype=np.float64)
    d = rotation([0, 1, 0], -pose.wrist_flex) @ d  # flex: toward +z (dorsal)
    d = rotation([0, 0, 1], pose.wrist_deviation) @ d  # deviation: toward +y
    return unit(d)


@dataclass(frozen=True)
class HandMesh:
    """Triangle mesh of hand and arm plus markers the grasp checks use."""

    vertices: np.ndarray  # (n, 3) float64
    faces: np.ndarray  # (m, 3) int64
    fingertips: tuple[int, ...]  # pad vertex per digit, DIGITS order
    part: np.ndarray = field(repr=False)  # (n,) 0 palm, 1 arm, 2..6 digits
    tip_regions: tuple[np.ndarray, ...] = field(repr=False, default=())  # distal hemisphere vertices per digit


def build_hand_mesh(model: HandModel, pose: HandPose) -> HandMesh:
    """The hand+arm mesh of any arm in the hand frame (`model.mesh`)."""
    return model.mesh(pose)


def mirror_y(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mirror image across the plane y = 0, with reversed winding so normals stay outward."""
    v = np.array(vertices, dtype=np.float64, copy=True)
    v[:, 1] *= -1.0
    return v, np.asarray(faces)[:, ::-1].copy()


# 0.2 kept the procedural arm and the GLB writer here: their names answer for one release, with a warning.
__getattr__ = moved(__name__, "chocaff.hands.procedural", "chocaff.hands.glb", renames={"default_hand": "procedural_hand"})
