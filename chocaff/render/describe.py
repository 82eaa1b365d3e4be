"""A new frame's description: every draw of one frame, each from its own stream, checked by the exact pass.

Per frame (index i, streams of (run seed, i): `chocaff.scene.streams`), in this order:
1. cloth: the table on a virtual support plane (`chocaff.scene.tables`; and the image rows where table-top
   objects stand);
2. pose: the sampler poses the container, hand-held with one of its grasps or table-top, against the
   background's support plane; the exact label pass draws object + arm, and poses whose object is
   (almost) hidden, too small, or whose arm fills the view are resampled;
3. clutter: everyday objects, other containers and a second arm on a virtual plane, clear of both;
4. skin: the held arm's look (tone, texture, sleeve);
5. light, camera, shadow, colour, cycles: the frame's light (an environment or the flat light; the table is
   painted under it), the camera effects, the contact shadow's strength, the photometric randomisation,
   Cycles' seed.
The result is a `chocaff.scene.frame.FrameDescription` and its `LabelViews` (the exact pass of exactly
its meshes); no later stage draws a random number.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING, Any, Mapping

import numpy as np

from chocaff.core.classes import Affordance
from chocaff.core.errors import ChocaffError
from chocaff.render.label_pass import LabelViews, label_views
from chocaff.scene.frame import (INSTANCE_ARM, INSTANCE_DISTRACTOR, INSTANCE_OBJECT, FrameDescription, FrameMesh,
                                 support_plane)
from chocaff.scene.streams import FrameStreams

if TYPE_CHECKING:
    from chocaff.choc.poses import Annotation
    from chocaff.choc.tables import Grasp
    from chocaff.mesh.labelled import LabelledMesh
    from chocaff.render.assets import SceneAssets
    from chocaff.render.config import RenderConfig
    from chocaff.scene.backgrounds import Background
    from chocaff.scene.tables import TableDraw
    from chocaff.scene.environment import EnvironmentCache
    from chocaff.scene.sampler import FrameSpec, ObjectGeometry
    from renderers.label_renderer import LabelRenderer

#: Resample the pose when less than this share of the object stays visible (CHOC keeps heavy occlusions too).
MIN_VISIBLE_SHARE = 0.15
MIN_OBJECT_PIXELS = 150
#: Resample when the arm fills more of the image than this (a forearm brushing the lens is a dark wall).
MAX_ARM_SHARE = 0.25
MAX_POSE_ATTEMPTS = 12


class FrameDescriber:
    """Builds frames of one run in one process (the assets, photos and environments are cached)."""

    def __init__(self, config: "RenderConfig", frames: Mapping[str, "FrameSpec"], backgrounds: Mapping[str, "Background"],
                 grasps: Mapping[int, "Grasp"], assets: "SceneAssets", labels: "LabelRenderer",
                 environments: "EnvironmentCache") -> None:
        self.config = config
        self.frames = frames
        self.backgrounds = backgrounds
        self.grasps = grasps
        self.assets = assets
        self.labels = labels
        self.environments = environments
        self._photos: dict[str, np.ndarray] = {}

    def photo(self, name: str) -> np.ndarray:
        img = self._photos.get(name)
        if img is None:
            img = self._photos[name] = self.backgrounds[name].read()
        return img

    # ------------------------------------------------------------------ the frame

    def describe(self, index: str) -> tuple[FrameDescription, LabelViews]:
        cfg = self.config
        spec = self.frames[index]
        streams = FrameStreams(cfg.seed, index)
        lm, geom = self.assets.object(spec.object_id)
        bg = self.backgrounds[spec.background]
        grasp = self.grasps.get(spec.grasp_id) if spec.grasp_id is not None else None
        if spec.grasp_id is not None and grasp is None:
            raise ChocaffError(f"frame {index}: unknown grasp id {spec.grasp_id}")
        table, rows = self._table(streams, bg)
        plan, attempts, meshes, views = self._pose(streams, index, lm, geom, bg, grasp, rows)
        clutter, clutter_meshes = self._clutter(streams, bg, table, rows, plan.annotation, lm, grasp)
        skin, look_arm = self._skin(streams, grasp)
        if look_arm is not None:
            meshes[1] = replace(meshes[1], appearance=look_arm)
        if cfg.materials == "random":  # after the pose: materials change no label, so no pose is resampled
            meshes[0] = replace(meshes[0], material=self._random_material(streams, lm))
            clutter_meshes = [replace(m, material=self._random_material(streams, m.labelled))
                              if m.role == "container" and m.labelled is not None else m for m in clutter_meshes]
        if clutter_meshes:  # they stand clear of object and arm: the frame's z-buffer again, with them in it
            meshes += clutter_meshes
            views = label_views(self.labels, meshes)
        photo = self.photo(bg.name)
        look = cfg.look
        light = self._light(streams, bg, photo)
        framed, cover = (photo, None) if table is None else self._paint_table(photo, table, bg, light)
        from chocaff.scene.camera_effects import CameraEffects, draw_camera
        from chocaff.scene.composite import draw_randomisation

        camera = None if look.camera == CameraEffects.off() else draw_camera(streams["camera"], look.camera)
        footprint = contact = None
        # standing on a known plane under the flat light: the footprint's contact shadow (an environment's light
        # casts its own: chocaff.scene.shadows.plane_occlusion, drawn by the backends)
        if grasp is None and look.shadows and bg.plane_from_json and look.light == "flat":
            footprint = _footprint_uv(geom, meshes[0].camera_from_mesh, cfg.intrinsics)
            contact = float(streams["shadow"].uniform(0.3, 0.55))
        randomisation = draw_randomisation(streams["colour"]) if cfg.randomise else None
        frame = FrameDescription(
            index=index, spec=spec, intrinsics=cfg.intrinsics, annotation=plan.annotation, plan=plan,
            pose_attempts=attempts, category=lm.category, grasp=grasp, background=bg, photo=framed,
            light_photo=photo, meshes=tuple(meshes), light=light, shadows=look.shadows,
            support_plane=support_plane(bg.camera_height_m, bg.camera_pitch_deg), footprint_uv=footprint,
            contact_shadow=contact, camera=camera, randomisation=randomisation,
            cycles_seed=int(streams["cycles"].integers(0, 2**31 - 1)), table=table, support_cover=cover,
            clutter=clutter, distractor_labels=cfg.distractor_labels, skin=skin)
        return frame, views

    # ------------------------------------------------------------------ its parts

    def _pose(self, streams: FrameStreams, index: str, lm: "LabelledMesh", geom: "ObjectGeometry", bg: "Background",
              grasp: "Grasp | None", rows: tuple[float, float]):
        """The pose (resampled until the exact pass shows enough of the object), its meshes and views."""
        from chocaff.scene.sampler import SamplerConfig, sample_hand_pose, sample_table_pose

        cfg = self.config
        rng = streams["pose"]
        scfg = SamplerConfig(max_clip=cfg.max_clip)
        hull = self.assets.hand(grasp.id)[1] if grasp is not None else np.zeros((0, 3))
        for attempt in range(1, MAX_POSE_ATTEMPTS + 1):
            if grasp is not None:
                plan = sample_hand_pose(rng, geom, grasp_id=grasp.id, alignment_angle=grasp.alignment_angle,
                                        hand_points=hull, background=bg.name, camera_height_m=bg.camera_height_m,
                                        camera_pitch_deg=bg.camera_pitch_deg, intrinsics=cfg.intrinsics, config=scfg)
            else:
                plan = sample_table_pose(rng, geom, background=bg.name, camera_height_m=bg.camera_height_m,
                                         camera_pitch_deg=bg.camera_pitch_deg, intrinsics=cfg.intrinsics, config=scfg,
                                         rows=rows)
            meshes = self.held(plan.annotation, lm, grasp)
            views = label_views(self.labels, meshes)
            n_amodal = int(np.count_nonzero(views.amodal))
            arm_share = np.count_nonzero(views.instance == INSTANCE_ARM) / views.instance.size
            if (n_amodal >= MIN_OBJECT_PIXELS
                    and np.count_nonzero(views.instance == INSTANCE_OBJECT) >= MIN_VISIBLE_SHARE * n_amodal
                    and arm_share <= MAX_ARM_SHARE):
                return plan, attempt, meshes, views
        raise ChocaffError(f"frame {index}: object {lm.object_id} hidden by the arm, too small, or the arm "
                           f"filling the view in {MAX_POSE_ATTEMPTS} sampled poses (background {bg.name})")

    def held(self, a: "Annotation", lm: "LabelledMesh", grasp: "Grasp | None") -> list[FrameMesh]:
        """The held object (per-face labels, CHOC's NOCS frame) and its arm."""
        from chocaff.choc.poses import camera_from_hand, camera_from_object, nocs_matrix
        from chocaff.render.choc_root import object_dims

        meshes = [FrameMesh(self.assets.key("object", a.object_id), "object", lm.mesh,
                            camera_from_object(a, convention="opengl"), INSTANCE_OBJECT, None, lm,
                            material=lm.meta.get("material"), nocs_from_mesh=nocs_matrix(a, object_dims(lm.mesh)))]
        if grasp is not None:
            hand_mesh = self.assets.hand(grasp.id)[0]
            meshes.append(FrameMesh(self.assets.key("grasp", grasp.id), "arm", hand_mesh,
                                    camera_from_hand(a, convention="opengl"), INSTANCE_ARM, int(Affordance.ARM),
                                    skin_tone=_tone(grasp)))
        return meshes

    def _random_material(self, streams: FrameStreams, lm: "LabelledMesh") -> dict:
        """`--materials random`: the container's material for this frame, from the frame's material stream."""
        from chocaff.scene.random_material import draw_material

        return draw_material(streams["material"], lm.category)

    def _table(self, streams: FrameStreams, bg: "Background"):
        """The frame's table (backgrounds that show none, when enabled: `chocaff.scene.tables`) and the image rows
        where table-top objects may stand: on the table, short of its far and near edges."""
        if not (self.config.tablecloth and bg.surface == "virtual"):
            return None, bg.support_rows
        from chocaff.scene.tables import draw_table, table_rows

        table = draw_table(streams["cloth"], self.config.table_patterns)
        top, bottom = table_rows(table, self.config.intrinsics, bg.camera_height_m, bg.camera_pitch_deg)
        return table, (max(bg.support_rows[0], top), bottom)

    def _paint_table(self, photo: np.ndarray, table: "TableDraw", bg: "Background", light):
        """The photo with the frame's table painted in (below everything else: exact), lit by the frame's light,
        and the coverage of its top."""
        from chocaff.scene.frame import support_plane as plane_of
        from chocaff.scene.tables import TableLight, paint_table
        from renderers.types import Lighting

        if isinstance(light, Lighting):
            table_light = TableLight.flat(photo)
        else:
            plane = plane_of(bg.camera_height_m, bg.camera_pitch_deg)
            p = np.radians(bg.camera_pitch_deg)
            table_light = TableLight.of(light, self.environments.ibl(light, photo),
                                        self.environments.map_image(light, photo), plane.normal,
                                        (0.0, -float(np.sin(p)), float(np.cos(p))))
        return paint_table(photo, table, self.config.intrinsics, bg.camera_height_m, bg.camera_pitch_deg, table_light)

    def _clutter(self, streams: FrameStreams, bg: "Background", cloth, rows, a: "Annotation", lm: "LabelledMesh",
                 grasp: "Grasp | None") -> tuple[tuple, list[FrameMesh]]:
        """The frame's clutter on a virtual support plane (when enabled): everyday objects and other containers
        of the run's library (--distractors), a second arm (--second-hand); its draws and meshes."""
        from chocaff.scene.distractors import clutter_stands

        cfg = self.config
        if not clutter_stands(cfg.tablecloth, cfg.distractors, cfg.second_hand, bg.surface):
            return (), []
        from chocaff.choc.poses import transform, world_from_hand, world_from_object, world_to_camera
        from chocaff.scene.distractors import (Shape, distractor_mesh_cached, place_clutter, world_from_distractor,
                                               world_from_second_hand)

        keep = [transform(world_from_object(a), self.assets.samples("object", a.object_id))]
        if grasp is not None:
            keep.append(transform(world_from_hand(a), np.asarray(self.assets.hand(grasp.id)[0].vertices)))
        objects = self.assets.objects
        others = tuple(oid for oid in sorted(objects) if oid != a.object_id) if cfg.distractors else ()
        hands: tuple[int, ...] = ()
        if cfg.second_hand:  # another grasp of the run's objects; the other hand side than the held arm's
            hands = tuple(gid for gid, g in sorted(self.grasps.items()) if g.object_id in objects
                          and gid != a.grasp_id and (grasp is None or g.hand_side != grasp.hand_side))
        drawn = place_clutter(streams["clutter"], np.concatenate(keep), cfg.intrinsics, bg.camera_height_m,
                              bg.camera_pitch_deg, rows, far_m=None if cloth is None else cloth.far_m,
                              everyday=cfg.distractors, containers=others,
                              container_shape=lambda oid: Shape.of(self.assets.samples("object", oid)),
                              hands=hands, hand_shape=lambda gid: (np.asarray(self.assets.hand(gid)[0].vertices),
                                                                   self.assets.samples("grasp", gid)))
        h, pitch = bg.camera_height_m, bg.camera_pitch_deg
        own = None if cfg.distractor_labels == "affordance" else 0
        draws: list[Any] = []
        meshes: list[FrameMesh] = []
        for d in drawn.everyday:
            material = {"kind": "cardboard" if d.kind in ("book", "carton") else "plastic",
                        "base_color": list(d.colour), "roughness": 0.5}
            draws.append(d)
            meshes.append(FrameMesh(f"distractor:{d.kind}:{d.size_m}:{d.colour}", "everyday", distractor_mesh_cached(d),
                                    world_to_camera(world_from_distractor(d, h, pitch)), INSTANCE_DISTRACTOR, 0,
                                    material=material))
        for container in drawn.containers:
            other, _ = self.assets.object(container.object_id)
            draws.append(container)
            meshes.append(FrameMesh(self.assets.key("object", container.object_id), "container", other.mesh,
                                    world_to_camera(world_from_distractor(container, h, pitch)), INSTANCE_DISTRACTOR, own, other,
                                    material=other.meta.get("material")))
        if drawn.second_hand is not None:
            second = drawn.second_hand
            mesh = self.assets.hand(second.grasp_id)[0]
            draws.append(second)
            meshes.append(FrameMesh(self.assets.key("grasp", second.grasp_id), "second_arm", mesh,
                                    world_to_camera(world_from_second_hand(second, mesh.vertices, h, pitch)), INSTANCE_ARM,
                                    int(Affordance.ARM), skin_tone=_tone(self.grasps[second.grasp_id])))
        return tuple(draws), meshes

    def _skin(self, streams: FrameStreams, grasp: "Grasp | None"):
        """The held arm's look (chocaff.scene.skin): its draw (recorded) and appearance, or Nones for table-top
        frames and runs with arm_look off."""
        if grasp is None or not self.config.arm_look:
            return None, None
        from chocaff.scene.skin import arm_look, draw_skin

        draw = draw_skin(streams["skin"], sleeves=self.config.sleeves)
        geom = self.assets.arm_geometry(grasp.id)
        if draw.sleeve is not None and geom.wrist_distance is None:
            draw = replace(draw, sleeve=None, sleeve_note="the grasp table gives no forearm direction and arm length")
        return draw, arm_look(geom, draw)

    def _light(self, streams: FrameStreams, bg: "Background", photo: np.ndarray):
        """The frame's light, drawn once: the flat light, or an environment matched to the bare photo (the
        light is cached per photo name, so it never comes from a photo with this frame's cloth painted in)."""
        rng = streams["light"]
        if self.config.look.light == "flat":
            from chocaff.scene.lighting import draw_flat_lighting

            return draw_flat_lighting(rng)
        from chocaff.scene.environment import draw_environment_lighting

        scene = bg.scene if bg.scene in ("indoor", "outdoor") else None
        return draw_environment_lighting(rng, background_name=bg.name, photo=photo, pitch_deg=bg.camera_pitch_deg,
                                         scene=scene, cache=self.environments, own=bg.environment)


def _tone(grasp: "Grasp") -> tuple[float, float, float]:
    r, g, b = (float(c) for c in grasp.skin_tone)
    return (r, g, b)


def _footprint_uv(geom: "ObjectGeometry", camera_from_object: np.ndarray, intrinsics) -> np.ndarray:
    """Pixel positions of the object's base outline, widened by 8% (the shadow reaches a little beyond it)."""
    from chocaff.choc.poses import project_points

    pts = geom.points[geom.points[:, 2] <= 0.02 * geom.height + 1e-4]
    if len(pts) < 3:
        return np.zeros((0, 2))
    pts = pts * np.array([1.08, 1.08, 1.0])
    cam = pts @ camera_from_object[:3, :3].T + camera_from_object[:3, 3]
    return project_points(cam, intrinsics.matrix(), "opengl")
