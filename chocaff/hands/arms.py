"""The arms by name: the one place that knows every arm (`build-grasps --hand`, grasps of own containers).

Adding an arm: a `chocaff.hands.model.HandModel` subclass in its own module (its
mesh, skin and contact rule), and one line in `ARMS`.
"""

from __future__ import annotations

from typing import Callable

from chocaff.hands.anatomy import anatomical_hand
from chocaff.hands.model import HandModel
from chocaff.hands.procedural import procedural_hand

#: name -> the arm. anatomical: MakeHuman / MPFB2 (CC0), skinned, the bundled grasps' arm; procedural: the
#: box-and-capsule arm of chocaff 0.2, kept to rebuild old grasp folders.
ARMS: dict[str, Callable[[], HandModel]] = {"anatomical": anatomical_hand, "procedural": procedural_hand}
HANDS: tuple[str, ...] = tuple(ARMS)
#: The arm of the bundled grasps and of grasps fitted to a user's containers.
DEFAULT_HAND = "anatomical"


def hand_model(name: str = DEFAULT_HAND) -> HandModel:
    """The arm called `name` (one of HANDS); ValueError for any other name."""
    if name not in ARMS:
        raise ValueError(f"unknown hand model {name!r} (expected {' or '.join(HANDS)})")
    return ARMS[name]()
