"""The exact label pass of a frame: labels, instances, depth and NOCS from the frame's meshes (no lighting, no AA).

Two z-buffered draws of one `chocaff.scene.frame.FrameDescription`'s meshes:
- full: every mesh; labels are the held object's per-face classes (1 graspable, 2 contain), arm 3,
  clutter 0 (other containers their own classes with --distractor-labels affordance); instances 1
  object, 2 arms, 3 distractors; depth;
- alone: the held object and the clutter, without the arms (CHOC-AFF's `affordance` image and CHOC's
  amodal NOCS: the release leaves out the hand only); clutter is background here always (the CHOC
  root describes the held object).
A frame without arms or clutter takes one draw for both. CHOC's depth holds the object and the hand
only (distractors are 0 there). Labels never come from an RGB backend, so they are the same bytes
whichever backend drew the RGB.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

import numpy as np

from chocaff.scene.frame import INSTANCE_DISTRACTOR, FrameMesh

if TYPE_CHECKING:
    from renderers.label_renderer import LabelRenderer


@dataclass(frozen=True, eq=False)
class LabelViews:
    """(H, W) arrays of one frame: `labels` (0..3), `instance` (0..3), `depth` (metres, 0 = nothing, object and
    arm only), `alone` (the object alone: 0/1/2), `nocs` (H, W, 3 float, the object alone)."""

    labels: np.ndarray
    instance: np.ndarray
    depth: np.ndarray
    alone: np.ndarray
    nocs: np.ndarray

    @property
    def amodal(self) -> np.ndarray:
        return self.alone > 0


def _item(m: FrameMesh, *, alone: bool):
    from renderers.label_renderer import RenderItem

    geometry = m.labelled if m.labelled is not None else m.mesh
    class_id = 0 if (alone and m.role != "object") else m.class_id
    return RenderItem(m.key, geometry, m.camera_from_mesh, class_id, m.instance, nocs_from_mesh=m.nocs_from_mesh)


def label_views(renderer: "LabelRenderer", meshes: Sequence[FrameMesh]) -> LabelViews:
    """The frame's exact views (`meshes`: the held object first)."""
    full_items = [_item(m, alone=False) for m in meshes]
    alone_items = [_item(m, alone=True) for m in meshes if not m.is_arm]
    if len(meshes) > 1:
        full = renderer.render(full_items, outputs=("labels", "depth", "instance"))
        alone = renderer.render(alone_items, outputs=("labels", "nocs"))
    else:
        full = alone = renderer.render(full_items, outputs=("labels", "depth", "instance", "nocs"))
    has_clutter = any(m.instance == INSTANCE_DISTRACTOR for m in meshes)
    instance, depth = full.need("instance"), full.need("depth")
    depth = np.where(instance == INSTANCE_DISTRACTOR, 0.0, depth) if has_clutter else depth
    return LabelViews(full.need("labels"), instance, depth.astype(np.float32, copy=False), alone.need("labels"), alone.need("nocs"))
