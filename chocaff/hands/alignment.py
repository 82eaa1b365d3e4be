"""Which way the forearm points in a frame: the grasp's alignment angle.

CHOC turns object and hand together about the object's z axis by a grasp's
alignment angle before the annotation pose applies (`chocaff.choc.poses`, which
reads it back per frame). For the bundled grasps that angle is chosen so the
forearm runs toward the camera and to the viewer's side, as a person holding a
container in front of them would hold it.
"""

from __future__ import annotations

import math

import numpy as np

#: Horizontal direction (object frame, after the alignment turn) the right forearm should point
#: to: toward the camera (-y in Blender world) and to the viewer's right. The left hand mirrors it.
RIGHT_ARM_TARGET = (0.45, -1.0)


def forearm_alignment(arm_direction: np.ndarray, hand_side: str, offset: float = 0.0) -> float:
    """Turn about object z (radians, in (-pi, pi]) that points the forearm's horizontal part to
    RIGHT_ARM_TARGET turned by `offset` (right hand) or to its mirror image across the world
    yz plane (left hand), so left = pi - right for mirrored grasps."""
    tx, ty = RIGHT_ARM_TARGET
    target = math.atan2(ty, tx) + offset
    if hand_side == "left":
        target = math.pi - target
    ang = target - math.atan2(float(arm_direction[1]), float(arm_direction[0]))
    return float(math.atan2(math.sin(ang), math.cos(ang)))
