"""One frame, described once, for every pass: the exact label pass, the raster renderer and Cycles.

Why one record: a frame's labels and its RGB must show the same scene, and two RGB backends must see
the same frame (the same meshes at the same poses with the same materials, the same light, camera and
compositing draws). `chocaff.render.describe` builds a `FrameDescription` from the frame's random
streams (`chocaff.scene.streams`); then
- `chocaff.render.label_pass` draws its labels, instances, depth and NOCS (exact, no lighting);
- an RGB backend (`chocaff.render.raster` or `chocaff.render.cycles`) draws its meshes under its light
  into `Layers` (the rendered layer, and the photo with what the scene does to it: shadows, refraction);
- `chocaff.scene.look` composites the layers with the frame's camera and colour draws.
Nothing downstream draws a random number: every draw is here, and `record()` puts them in the manifest.

Frames: every pose is `camera_from_mesh`, a 4x4 in the OpenGL camera frame (x right, y up, looking
down -z), metres; Blender's camera axes are the same, so Cycles uses the poses unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Mapping

import numpy as np

from chocaff.core.camera import Intrinsics

if TYPE_CHECKING:
    import trimesh

    from chocaff.choc.poses import Annotation
    from chocaff.choc.tables import Grasp
    from chocaff.core.classes import Category
    from chocaff.mesh.labelled import LabelledMesh
    from chocaff.scene.backgrounds import Background
    from chocaff.scene.tables import TableDraw
    from chocaff.scene.environment import FrameLighting
    from chocaff.scene.sampler import FrameSpec, PosePlan
    from chocaff.scene.skin import ArmLook, SkinDraw
    from renderers.types import Lighting

#: The label renderer's clip planes; every backend uses the same ones.
ZNEAR, ZFAR = 0.01, 20.0
#: Instance ids, as the exact label renderer writes them (Cycles' object pass index too).
INSTANCE_OBJECT, INSTANCE_ARM, INSTANCE_DISTRACTOR = 1, 2, 3
#: What a mesh is in the frame: the held object, its arm, another container, an everyday object, a resting arm.
ROLES = ("object", "arm", "container", "everyday", "second_arm")


@dataclass(frozen=True, eq=False)
class FrameMesh:
    """One mesh before the camera, with what every pass needs of it.

    Labels: `class_id` is the mesh's one class in the full label pass (arm 3, everyday objects 0), or None
    for per-face labels of `labelled` (the held object; other containers with --distractor-labels
    affordance). The object-alone pass (CHOC-AFF's `affordance` image, CHOC's amodal NOCS) draws every
    mesh but the arms, distractors as background."""

    key: str  # cache key: the same key always means the same mesh, UVs and USD material ("object:29:<digest>");
    # `--materials random` gives a mesh another material per frame: the surface caches add the material's digest
    # (chocaff.scene.materials.surface_key)
    role: str  # one of ROLES
    mesh: "trimesh.Trimesh"
    camera_from_mesh: np.ndarray
    instance: int
    class_id: int | None = None
    labelled: "LabelledMesh | None" = None
    material: Mapping[str, Any] | None = None  # the USD material dict (chocaff.mesh.usd_io); arms have a tone
    skin_tone: tuple[float, float, float] | None = None
    appearance: "ArmLook | None" = None  # the held arm's per-frame look (chocaff.scene.skin)
    nocs_from_mesh: np.ndarray | None = None  # the held object: mesh -> CHOC's NOCS frame

    @property
    def is_arm(self) -> bool:
        return self.role in ("arm", "second_arm")

    @property
    def is_glass(self) -> bool:
        return str((self.material or {}).get("kind", "")).lower() == "glass"


@dataclass(frozen=True)
class SupportPlane:
    """The photo's support plane (table or floor) in the camera frame: points p with normal . (p - point) = 0."""

    normal: tuple[float, float, float]
    point: tuple[float, float, float]


def support_plane(camera_height_m: float, camera_pitch_deg: float) -> SupportPlane:
    """The sampler's support plane (CHOC world: normal (0, -sin p, cos p), n . x = -h) in the OpenGL camera
    frame (x, y, z)_gl = (x, z, -y)_world (pure)."""
    p = math.radians(camera_pitch_deg)
    n = (0.0, math.cos(p), math.sin(p))
    return SupportPlane(n, (0.0, -camera_height_m * n[1], -camera_height_m * n[2]))


@dataclass(frozen=True, eq=False)
class FrameDescription:
    """Everything one frame shows and every draw that made it (see the module docstring)."""

    index: str
    spec: "FrameSpec"
    intrinsics: Intrinsics
    annotation: "Annotation"  # the CHOC annotation (occlusion ratio filled in by the label pass's result)
    plan: "PosePlan"
    pose_attempts: int
    category: "Category"
    grasp: "Grasp | None"
    background: "Background"
    photo: np.ndarray  # (H, W, 3) uint8 sRGB: the photo the layer goes over (the table painted in)
    light_photo: np.ndarray  # the bare photo: what lights a photo-lit frame (one light per photo name)
    meshes: tuple[FrameMesh, ...]
    light: "FrameLighting | Lighting"  # environment light, or the flat key/fill/ambient
    shadows: bool  # plane shadows (where the photo's JSON gives a plane) and shadows of the meshes on each other
    support_plane: SupportPlane
    footprint_uv: np.ndarray | None  # table-top frames: the object's base outline in pixels (contact shadow)
    contact_shadow: float | None  # table-top frames: its strength (the raster stand-in for occlusion)
    camera: dict | None  # the camera effects' draw (chocaff.scene.camera_effects.draw_camera), None when off
    randomisation: dict | None  # the photometric randomisation's draw, None when off
    cycles_seed: int  # Cycles' sampling seed (unused by the raster backend)
    table: "TableDraw | None" = None  # the table laid on a virtual support plane (chocaff.scene.tables)
    #: (H, W) float32 0..1: where that table's top shows (shadows fall only there); None: the photo's own surface
    support_cover: np.ndarray | None = None
    clutter: tuple = ()  # the clutter draws (chocaff.scene.distractors), in the order of their meshes
    distractor_labels: str = "background"  # how other containers are labelled in `label` (or "affordance")
    skin: "SkinDraw | None" = None

    @property
    def object_mesh(self) -> FrameMesh:
        return self.meshes[0]

    @property
    def has_glass(self) -> bool:
        """The held object is glass (hybrid runs send these frames to Cycles)."""
        return self.object_mesh.is_glass

    def record(self) -> dict:
        """The frame's draws for the manifest row (`extra`): light, camera, colour, shadow, table, clutter, skin."""
        from chocaff.scene.distractors import clutter_json

        out: dict[str, Any] = {"lighting": self.light.to_json(), "camera": self.camera,
                               "randomisation": self.randomisation, "contact_shadow": self.contact_shadow}
        if self.table is not None:
            out["table"] = self.table.to_json()
        out.update(clutter_json(self.clutter, self.distractor_labels))
        if self.skin is not None:
            out["skin"] = self.skin.to_json()
        return out
