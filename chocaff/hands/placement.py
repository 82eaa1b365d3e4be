"""Where the hand goes before its digits close: a short, fixed list of placements per grasp type.

Why a fixed list: a grasp only has to look held, and a deterministic list gives
the same grasp for the same container every time. Bottom: around the lower
part, forearm pointing down; natural: around the body; top: palm over the
opening, fingers hooked over the rim. `extra_placements` is a wider grid for the
containers the first list cannot hold under a strict contact rule. A low, wide container (a dish) is held
from below first: the palm under its base (`under_placements`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from chocaff.core.classes import Category
from chocaff.hands.model import HandModel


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


def _frame(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    return np.stack([x, y, z], axis=1)


@dataclass(frozen=True)
class Shape:
    """What the placements need of a container: its height, category and vertices (object frame)."""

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


def _body_extent(shape: Shape, direction: np.ndarray, z0: float, z1: float) -> float:
    if shape.category is Category.BOX:
        v = shape.vertices
        sel = (v[:, 2] >= z0) & (v[:, 2] <= z1)
        if not sel.any():
            sel = np.ones(len(v), bool)
        return float((v[sel, :2] @ direction[:2]).max())
    return shape.radius(z0, z1)


def _wrap_placement(model: HandModel, shape: Shape, phi: float, h: float, beta: float, label: str) -> Placement:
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


def _top_placement(model: HandModel, shape: Shape, phi: float, gamma: float, reach: float, label: str) -> Placement:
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

#: A container no taller than this share of its width is held from below by its base (a dish, a ramekin, a
#: saucer, a shallow bowl): the palm under it, the fingers curled up round its far side. None of the bundled
#: cups and glasses is this low (the lowest, mug 34, stands 0.76 of its width), so their grasps stay as fitted.
LOW_WIDE_RATIO = 0.6


def _under_placement(model: HandModel, shape: Shape, phi: float, gamma: float, reach: float, label: str) -> Placement:
    """Palm under the base, facing up, fingers toward azimuth `phi` tilted up by `gamma`, knuckles `reach`
    beyond the base's edge: the hand rises until the base rests on the palm."""
    e = np.array([math.cos(phi), math.sin(phi), 0.0])
    up = np.array([0.0, 0.0, 1.0])
    x = math.cos(gamma) * e + math.sin(gamma) * up
    z = math.sin(gamma) * e - math.cos(gamma) * up  # the palm faces -z: up, into the base
    y = np.cross(z, x)
    rot = _frame(x, y, z)
    knuckle = np.array([model.digit("middle").base[0], 0.0, 0.0])
    base = shape.radius(0.0, 0.006) or shape.radius(0.0, shape.height)
    target = e * (base + reach) - up * 0.35
    start = target - rot @ knuckle
    return Placement(rot, start, up, label)


def low_and_wide(shape: Shape) -> bool:
    """An open container held from below (see LOW_WIDE_RATIO)."""
    return shape.category is Category.NONSTEM and shape.height <= LOW_WIDE_RATIO * 2 * shape.radius(0.0, shape.height)


def under_placements(model: HandModel, shape: Shape, azimuths: tuple[float, ...], *, lifted: bool = False
                     ) -> list[Placement]:
    """Palm-under placements of a low, wide container, in order of preference: a bottom grasp's, or (`lifted`)
    a natural grasp's, the hand tipped up more and reaching further (a cup carried on its saucer)."""
    gammas, reaches = ((0.3, 0.45, 0.15), (0.01, 0.0, 0.02)) if lifted else ((0.15, 0.3, 0.0), (0.0, -0.01, 0.01))
    return [_under_placement(model, shape, phi, gamma, reach, f"under phi={phi:.2f} gamma={gamma:.2f} reach={reach:.3f}")
            for phi in azimuths for gamma in gammas for reach in reaches]


def placements(model: HandModel, shape: Shape, grasp_type: str, tilts: tuple[float, ...] | None = None) -> list[Placement]:
    """The candidate placements of one grasp type, in order of preference (`tilts`: other wrap tilts)."""
    H = shape.height
    out: list[Placement] = []
    cat = shape.category
    if cat is Category.BOX:
        azimuths: tuple[float, ...] = (0.0, math.pi, 0.5 * math.pi, -0.5 * math.pi)
    elif shape.has_handle:
        azimuths = (-0.5 * math.pi, 0.5 * math.pi, math.pi, 0.75 * math.pi, -0.75 * math.pi)
    else:  # a surface of revolution: the azimuth hardly matters
        azimuths = (-0.5 * math.pi, -0.25 * math.pi)
    if grasp_type == "bottom" and low_and_wide(shape):
        out.extend(under_placements(model, shape, azimuths))  # then the wraps below, as for any cup
    if grasp_type in ("natural", "bottom"):
        if cat is Category.STEM:
            stem = _stem_range(shape)
            heights: tuple[float, ...] = (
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
        if grasp_type == "natural" and low_and_wide(shape):  # a hand round a dish's side, else carried from below
            out.extend(under_placements(model, shape, azimuths, lifted=True))
    elif grasp_type == "top":
        if cat is Category.BOX:
            tops: tuple[float, ...] = (0.5 * math.pi, 0.0, -0.5 * math.pi, math.pi)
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


def extra_placements(model: HandModel, shape: Shape, grasp_type: str) -> list[Placement]:
    """A wider grid, tried only when `placements` finds no valid grasp: more heights (the lower bowl of a
    stemmed glass included), tilts and azimuths, then the first placements again with hooked fingers
    (`HOOK_PRESHAPE`; last, so a grasp the grid finds stays as it was)."""
    H = shape.height
    out: list[Placement] = []
    azimuths = tuple(i * math.pi / 4 for i in range(-4, 4))
    if grasp_type in ("natural", "bottom"):
        fr: tuple[float, ...] = (0.15, 0.25, 0.35) if grasp_type == "bottom" else (0.4, 0.5, 0.6, 0.7, 0.8)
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


def _stem_range(shape: Shape) -> tuple[float, float]:
    """Heights where a stemmed glass is thinner than 1.2 cm (the stem between foot and bowl)."""
    z = np.linspace(0.0, shape.height, 120)
    r = np.array([shape.radius(a - 0.002, a + 0.002) for a in z])
    thin = np.where((r > 0) & (r < 0.012))[0]
    if len(thin) == 0:
        return 0.2 * shape.height, 0.4 * shape.height
    return float(z[thin[0]]), float(z[thin[-1]])
