"""Two containers people hold in one hand that the bundled library has nothing like: a small wide dish
(8.9 cm across, 4.3 cm tall, like a ramekin or a sauce dish) and a 20 cm bottle with a narrow neck.
Closed (r, z) profiles revolved by chocaff.mesh.revolve (watertight, walls of a known thickness)."""

from __future__ import annotations

import numpy as np
import trimesh

from chocaff.mesh.revolve import revolve

#: (r, z) from the underside's centre, up the outside, over the rim, down the inside to the inner bottom's centre.
DISH = np.array([[0.0, 0.0], [0.030, 0.0], [0.032, 0.002], [0.0445, 0.041], [0.0445, 0.043], [0.0405, 0.043],
                 [0.0285, 0.007], [0.0, 0.007]])
BOTTLE = np.array([[0.0, 0.003], [0.030, 0.0], [0.033, 0.004], [0.033, 0.140], [0.026, 0.160], [0.014, 0.175],
                   [0.0135, 0.200], [0.0105, 0.200], [0.011, 0.175], [0.023, 0.159], [0.030, 0.140],
                   [0.030, 0.006], [0.0, 0.008]])


def shape(profile: np.ndarray, sections: int = 48) -> trimesh.Trimesh:
    v, f, _ = revolve(profile, np.ones(len(profile) - 1, np.uint8), sections)
    return trimesh.Trimesh(v, f, process=False)


def dish() -> trimesh.Trimesh:
    return shape(DISH)


def bottle() -> trimesh.Trimesh:
    return shape(BOTTLE)
