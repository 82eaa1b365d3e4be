"""The one class table: affordance classes, container categories and CHOC mask values.

Every other module takes ids, names and colours from here so that a change of
convention (for example a new display colour) happens in exactly one place.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import SupportsInt

import numpy as np


class Affordance(IntEnum):
    """CHOC-AFF class ids (CHOC-FORMAT.md section 3)."""

    BACKGROUND = 0
    GRASPABLE = 1
    CONTAIN = 2
    ARM = 3


@dataclass(frozen=True)
class ClassInfo:
    id: int
    name: str
    colour: tuple[int, int, int]


CLASSES: tuple[ClassInfo, ...] = (
    ClassInfo(0, "background", (0, 0, 0)),
    ClassInfo(1, "graspable", (255, 0, 0)),
    ClassInfo(2, "contain", (0, 255, 0)),
    ClassInfo(3, "arm", (255, 255, 255)),
)
CLASS_NAMES: tuple[str, ...] = tuple(c.name for c in CLASSES)
NUM_CLASSES = len(CLASSES)

#: Per-face labels of a mesh only ever take these two values.
MESH_LABELS: tuple[Affordance, ...] = (Affordance.GRASPABLE, Affordance.CONTAIN)


def palette() -> list[int]:
    """A 256-entry flat RGB palette: class id -> display colour (unused entries black); previews only,
    class images themselves carry no palette (chocaff.core.images)."""
    flat = [0] * (256 * 3)
    for c in CLASSES:
        flat[3 * c.id : 3 * c.id + 3] = list(c.colour)
    return flat


def colour_lut() -> np.ndarray:
    """(256, 3) uint8 lookup table: class id -> display colour."""
    return np.asarray(palette(), dtype=np.uint8).reshape(256, 3)


class Category(IntEnum):
    """CHOC container categories (object_datastructure.json `category`)."""

    BOX = 0
    NONSTEM = 1
    STEM = 2

    @classmethod
    def parse(cls, value: object) -> "Category":
        """Accept a name ("box"), an id (0) or a Category; raise ValueError otherwise."""
        if isinstance(value, Category):
            return value
        if isinstance(value, str):
            key = value.strip().lower()
            for c in cls:
                if c.name.lower() == key:
                    return c
            if key.isdigit():
                value = int(key)
            else:
                raise ValueError(f"unknown category {value!r} (expected box, nonstem or stem)")
        if not isinstance(value, SupportsInt):  # None, a list: int() would raise TypeError, not this ValueError
            raise ValueError(f"unknown category {value!r} (expected box, nonstem or stem)")
        try:
            return cls(int(value))
        except ValueError:
            raise ValueError(f"unknown category {value!r} (expected box, nonstem or stem)") from None

    @property
    def label(self) -> str:
        return self.name.lower()

    @property
    def is_open(self) -> bool:
        """Open containers have a cavity, hence contain faces; boxes are closed."""
        return self is not Category.BOX


#: CHOC `mask` PNG values (visible segmentation).
MASK_BACKGROUND = 0
MASK_HAND = 200
MASK_VALUE_BY_CATEGORY: dict[Category, int] = {
    Category.BOX: 50,
    Category.NONSTEM: 100,
    Category.STEM: 150,
}
MASK_VALUES: frozenset[int] = frozenset({MASK_BACKGROUND, MASK_HAND, *MASK_VALUE_BY_CATEGORY.values()})
OBJECT_MASK_VALUES: frozenset[int] = frozenset(MASK_VALUE_BY_CATEGORY.values())

#: CHOC grasp table enumerations.
HAND_SIDES: tuple[str, ...] = ("right", "left")
GRASP_TYPES: tuple[str, ...] = ("bottom", "natural", "top")
