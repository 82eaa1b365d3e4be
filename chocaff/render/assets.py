"""The run's meshes in one worker process: containers, grasp meshes, their derived geometry, loaded once each.

Why: a worker renders hundreds of frames of a few dozen containers and grasps; reading a USD, a
grasp mesh or building a convex hull per frame would dominate. Everything here is derived from the
run's resolved inputs (`chocaff.render.inputs.RunInputs`) only, so it may be rebuilt in any process.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from chocaff.core.classes import Category
from chocaff.render.keys import mesh_key

if TYPE_CHECKING:
    import trimesh

    from chocaff.mesh.labelled import LabelledMesh
    from chocaff.scene.sampler import ObjectGeometry
    from chocaff.scene.skin import ArmGeometry


@dataclass(frozen=True)
class ObjectRef:
    """A container of the run: its id, labelled USD and category."""

    object_id: int
    path: Path
    category: Category


@dataclass(frozen=True)
class ArmInfo:
    """What the grasp table says of a grasp's arm: the forearm's direction (object frame) and the wrist-to-end
    length; None where the table has neither (CHOC's own grasps: no sleeves then)."""

    forearm_direction: tuple[float, float, float] | None = None
    wrist_to_end_m: float | None = None


class SceneAssets:
    """Per-process cache of the run's meshes (`objects`: id -> ObjectRef; grasp meshes from their folders)."""

    def __init__(self, objects: dict[int, ObjectRef], grasp_root: Path | None, grasp_roots: dict[int, Path],
                 arms: dict[int, ArmInfo]) -> None:
        self.objects = objects
        self.grasp_root = grasp_root
        self.grasp_roots = grasp_roots
        self.arms = arms
        self._meshes: dict[int, "LabelledMesh"] = {}
        self._geometry: dict[int, "ObjectGeometry"] = {}
        self._hands: dict[int, tuple["trimesh.Trimesh", np.ndarray]] = {}
        self._keys: dict[tuple[str, int], str] = {}
        self._samples: dict[tuple[str, int], np.ndarray] = {}
        self._arm_geometry: dict[int, "ArmGeometry"] = {}

    def object(self, object_id: int) -> tuple["LabelledMesh", "ObjectGeometry"]:
        lm = self._meshes.get(object_id)
        if lm is None:
            from chocaff.mesh.usd_io import read_labelled_usd
            from chocaff.scene.sampler import ObjectGeometry

            lm = self._meshes[object_id] = read_labelled_usd(self.objects[object_id].path)
            self._keys[("object", object_id)] = mesh_key("object", object_id, lm)
            open_top = lm.category != Category.BOX  # cups and glasses: hand-held poses show the cavity
            self._geometry[object_id] = ObjectGeometry.from_mesh(object_id, lm.mesh, open_top=open_top)
        return lm, self._geometry[object_id]

    def hand(self, grasp_id: int) -> tuple["trimesh.Trimesh", np.ndarray]:
        """The grasp's hand+arm mesh and its convex hull's vertices (the sampler keeps them in view)."""
        got = self._hands.get(grasp_id)
        if got is None:
            from chocaff.hands.grasps import read_grasp_mesh

            mesh = read_grasp_mesh(grasp_id, self.grasp_roots.get(grasp_id, self.grasp_root))
            try:
                hull = np.asarray(mesh.convex_hull.vertices)
            except Exception:  # noqa: BLE001 - a degenerate mesh (qhull refuses it): its vertices bound it as well
                hull = np.asarray(mesh.vertices)
            got = self._hands[grasp_id] = (mesh, hull)
            self._keys[("grasp", grasp_id)] = mesh_key("grasp", grasp_id, mesh)
        return got

    def key(self, kind: str, ident: int) -> str:
        """The GPU cache key of a loaded object or grasp mesh (chocaff.render.keys)."""
        if (kind, ident) not in self._keys:
            self.object(ident) if kind == "object" else self.hand(ident)
        return self._keys[(kind, ident)]

    def samples(self, kind: str, ident: int) -> np.ndarray:
        """Surface samples of an object or grasp mesh (the clutter placer's gap test), once each."""
        got = self._samples.get((kind, ident))
        if got is None:
            from chocaff.scene.distractors import surface_samples

            mesh = self.object(ident)[0].mesh if kind == "object" else self.hand(ident)[0]
            got = self._samples[(kind, ident)] = surface_samples(mesh)
        return got

    def arm_geometry(self, grasp_id: int) -> "ArmGeometry":
        """The grasp's chocaff.scene.skin.ArmGeometry, once: creases, and per vertex metres from the wrist along
        the forearm (None where the grasp table gives no forearm direction and arm length)."""
        got = self._arm_geometry.get(grasp_id)
        if got is None:
            from chocaff.scene.skin import arm_geometry, wrist_distance

            mesh = self.hand(grasp_id)[0]
            info = self.arms.get(grasp_id, ArmInfo())
            dist = None
            if info.forearm_direction is not None and info.wrist_to_end_m is not None:
                dist = wrist_distance(mesh.vertices, info.forearm_direction, info.wrist_to_end_m)
            got = self._arm_geometry[grasp_id] = arm_geometry(mesh.vertices, mesh.faces, dist)
        return got
