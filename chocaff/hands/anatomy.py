"""The anatomical arm: MakeHuman's CC0 forearm and hand, posed by linear blend skinning.

Why: a box-and-capsule mannequin arm is far from the forearms a model sees in
real photos. The mesh and skin weights come from MakeHuman / MPFB2 (CC0-1.0),
extracted once by `chocaff.hands.extract` into `data/mpfb2_arm.npz`. The grasp
fitter keeps working on the same kinematic chain as before (`Digit`: every joint
of a digit turns about the digit's flexion axis, positive toward the palm), so
the fitter's contact rule is met by the skinned mesh it actually checks.

Skinning: segment 0 (arm, wrist, metacarpals) moves with the wrist; segment
1 + 3 d + i follows link i of digit d. Link i's transform is the product of the
rotations of joints 0..i about the digit axis, each about its joint's current
position (forward kinematics on MakeHuman's rest joints, so a rest chain that
is not straight stays as modelled). A vertex moves by the weighted sum of its
segments' transforms (linear blend skinning).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from chocaff._compat import renamed
from chocaff.core.vectors import vec3
from chocaff.hands.contact import SKINNED_RULE
from chocaff.hands.model import DIGITS, Digit, DigitSkin, HandMesh, HandModel, HandPose, unit

#: Joint limits and coupled closing rates (radians): the same tendon coupling as the procedural fingers.
#: Upper limits: about 0.92 of the flexion at which linear blend skinning first folds a crease of
#: MakeHuman's skin through itself (measured joint by joint, see tests/test_anatomy.py).
FINGER_LOWER = (-0.35, 0.0, 0.0)
UPPER = {"thumb": (0.55, 1.25, 1.15), "index": (0.78, 1.15, 0.97), "middle": (1.05, 1.1, 0.92),
         "ring": (0.97, 0.97, 1.2), "little": (1.0, 1.05, 1.15)}
FINGER_RATES = (1.0, 1.15, 0.8)
FINGER_START = (-0.10, 0.10, 0.05)
#: Fingertip region: distal-link vertices within this distance of the tip joint.
TIP_REGION_M = 0.012



@dataclass(frozen=True)
class AnatomicalHand(HandModel):
    """MakeHuman's skinned arm: the digits sit on its joints, with capsule proxies fitted inside its skin.

    The capsules are conservative, so the fitter checks the skin itself as each digit closes, keeps the
    fingers off the arm's own palm, and holds its grasps to the strict rule (`contact.SKINNED_RULE`).
    """

    contact_rule = SKINNED_RULE
    palm_is_obstacle = True
    description = "MakeHuman / MPFB2 arm (CC0-1.0), linear blend skinning (chocaff.hands.anatomy)"

    @property
    def arm_length(self) -> float:
        return arm_reach()

    def mesh(self, pose: HandPose) -> HandMesh:
        return skinned_mesh(self, pose)

    def digit_skin(self, k: int, digit: Digit) -> DigitSkin | None:
        return functools.partial(digit_skin, k, digit)


@functools.lru_cache(maxsize=1)
def read_asset() -> dict[str, np.ndarray]:
    """The bundled arrays (read-only); see chocaff.hands.extract for their meaning."""
    from chocaff.hands.extract import ASSET

    with np.load(ASSET) as z:
        out = {k: np.array(z[k]) for k in z.files}
    for a in out.values():
        a.flags.writeable = False
    return out


def _radii(verts: np.ndarray, seg: np.ndarray, joints: np.ndarray, first: int) -> tuple[float, float, float, float]:
    """Conservative capsule radii at the 4 joints of a digit: a low percentile of the distances of the
    digit's own vertices to its bone axis (the proxies then stay inside the skin; the skin itself is
    checked vertex by vertex)."""
    out = []
    for j in range(4):
        i = min(j, 2)
        a, b = joints[i], joints[i + 1]
        mine = verts[seg == first + i]
        ab = b - a
        t = np.clip((mine - a) @ ab / (ab @ ab), 0.0, 1.0)
        d = np.linalg.norm(mine - (a + t[:, None] * ab), axis=1)
        near = np.abs(t - (0.0 if j < 3 else 1.0)) < 0.3
        sel = d[near] if near.any() else d
        out.append(float(np.quantile(sel, 0.1)))
    return out[0], out[1], out[2], out[3]


def _digit(name: str, joints: np.ndarray, axis: np.ndarray, radii, **limits) -> Digit:
    lengths = vec3(np.linalg.norm(joints[i + 1] - joints[i]) for i in range(3))
    return Digit(
        name=name,
        base=vec3(joints[0]),
        direction=vec3(unit(joints[1] - joints[0])),
        axis=vec3(unit(axis)),
        lengths=lengths,
        radii=radii,
        rest_joints=tuple(vec3(p) for p in joints),
        **limits,
    )


def _flexion_axis(direction: np.ndarray, toward: np.ndarray | tuple[float, float, float]) -> np.ndarray:
    """The axis about which `direction` turns toward `toward` (made perpendicular to it)."""
    d = unit(direction)
    m = np.asarray(toward, dtype=np.float64) - (np.asarray(toward) @ d) * d
    return unit(np.cross(d, unit(m)))


@functools.lru_cache(maxsize=1)
def anatomical_hand() -> AnatomicalHand:
    """The MakeHuman hand as a HandModel: digits on MakeHuman's joints, capsule proxies fitted to its skin."""
    asset = read_asset()
    verts = asset["vertices"].astype(np.float64)
    seg = asset["weights"].argmax(axis=1)
    joints = asset["joints"].astype(np.float64)
    palmar = np.array([0.0, 0.0, -1.0])
    digits = []
    for k, name in enumerate(DIGITS):
        j = joints[k]
        radii = _radii(verts, seg, j, 1 + 3 * k)
        if name == "thumb":
            d = j[3] - j[0]
            # opposition: the thumb swings palmar and across toward the little finger
            digits.append(_digit(name, j, _flexion_axis(d, (0.0, -0.55, -0.85)), radii, lower=(-0.5, -0.3, -0.2),
                                 upper=UPPER["thumb"], rates=(1.0, 0.7, 0.9), start=(-0.4, 0.0, 0.0)))
        else:
            digits.append(_digit(name, j, _flexion_axis(j[1] - j[0], palmar), radii, lower=FINGER_LOWER,
                                 upper=UPPER[name], rates=FINGER_RATES, start=FINGER_START))
    thumb = digits[0]
    adducted = _digit("thumb", joints[0], _flexion_axis(joints[0, 3] - joints[0, 0], palmar), thumb.radii,
                      lower=(-0.3, -0.2, -0.2), upper=UPPER["thumb"], rates=(1.0, 0.7, 0.9), start=(-0.2, 0.0, 0.0))
    elbow = asset["elbow"].astype(np.float64)
    return AnatomicalHand(digits=tuple(digits), thumb_variants=(adducted,),
                          forearm=vec3(unit(elbow)), elbow_at=float(np.linalg.norm(elbow)))


def skinned_mesh(model: HandModel, pose: HandPose) -> HandMesh:
    """The arm and hand posed by `pose` (hand frame, metres), with the part and fingertip markers."""
    asset = read_asset()
    verts = asset["vertices"].astype(np.float64)
    w = asset["weights"].astype(np.float64)
    mats = [np.eye(4)]
    for digit, angles in zip(model.posed_digits(pose), pose.angles):
        mats.extend(digit.link_transforms(angles))
    blend = np.einsum("vs,sij->vij", w, np.stack(mats))  # mats: (16, 4, 4)
    posed = np.einsum("vij,vj->vi", blend[:, :3, :3], verts) + blend[:, :3, 3]
    part, tips, regions = _markers()
    return HandMesh(posed, asset["faces"].astype(np.int64), tips, part, regions)


@functools.lru_cache(maxsize=1)
def _markers() -> tuple[np.ndarray, tuple[int, ...], tuple[np.ndarray, ...]]:
    """Part per vertex (0 palm, 1 arm, 2.. digits, as the procedural mesh), the pad vertex of each fingertip
    (rest pose: the palmar-most vertex near the tip) and the fingertip regions."""
    asset = read_asset()
    verts = asset["vertices"].astype(np.float64)
    seg = asset["weights"].argmax(axis=1)
    part = np.where(seg == 0, np.where(verts[:, 0] > 0.0, 0, 1), 2 + (seg - 1) // 3)
    tips, regions = [], []
    for k in range(5):
        tip = asset["joints"][k, 3].astype(np.float64)
        region = np.where((seg == 3 + 3 * k) & (np.linalg.norm(verts - tip, axis=1) < TIP_REGION_M))[0]
        regions.append(region)
        tips.append(int(region[np.argmin(verts[region, 2])]))
    return part, tuple(tips), tuple(regions)


def arm_reach() -> float:
    """Distance from the wrist to the farthest point of the arm (the upper-arm cut), metres."""
    return float(np.linalg.norm(read_asset()["vertices"], axis=1).max())


@functools.lru_cache(maxsize=8)
def _digit_vertices(k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rest positions, weights on (rigid, link 0, link 1, link 2) and dominant link of the vertices that digit
    k moves (any weight on its links)."""
    asset = read_asset()
    w = asset["weights"].astype(np.float64)
    cols = np.array([0, 1 + 3 * k, 2 + 3 * k, 3 + 3 * k])
    mine = np.nonzero(w[:, cols[1:]].sum(axis=1) > 0.05)[0]
    ww = w[np.ix_(mine, cols)]
    ww /= ww.sum(axis=1, keepdims=True)
    return asset["vertices"][mine].astype(np.float64), ww, ww[:, 1:].argmax(axis=1)


def digit_skin(k: int, digit: Digit, angles) -> tuple[np.ndarray, np.ndarray]:
    """The skin vertices digit k moves, posed (hand frame), and the link each belongs to: the fitter checks
    these against the container as well as the capsule proxies."""
    rest, w, link = _digit_vertices(k)
    mats = digit.link_transforms(angles)
    out = w[:, :1] * rest
    for i in range(3):
        out = out + w[:, 1 + i:2 + i] * (rest @ mats[i, :3, :3].T + mats[i, :3, 3])
    return out, link


__getattr__ = renamed(__name__, {"load_asset": "read_asset"})  # 0.1's verbs, for one release
