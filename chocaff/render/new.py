"""New mixed-reality frames: a valid CHOC root plus the CHOC-AFF split outputs, per frame.

Per frame (index i, generator frame_rng(seed, i)):
1. the sampler poses the container (hand-held with one of its grasps, or table-top)
   against the background's support plane;
2. the exact label renderer draws object + arm together (z-buffer: whoever is in
   front wins; the arm is class 3) and the object alone (amodal; the CHOC-AFF
   `affordance` image); poses whose object is (almost) hidden are resampled;
3. the RGB renderer draws the same scene with PBR materials, lit by the frame's
   environment (an HDRI or the photo itself), shadows on the photo's support
   plane, glass, camera effects, composited over the photo (`chocaff.scene.look`),
   then optionally randomised;
4. files: OUT/mixed-reality/{rgb,mask,depth,nocs,annotations,amodal,affordance}/<batch>/<index>
   in CHOC's encodings (mask 0/50/100/150/200 visible, depth uint16 mm x3
   channels, background 0; NOCS 8-bit RGB of the object alone, CHOC's frame,
   background 0; amodal = the object's mask value without the hand; affordance
   0/1/2 as the CHOC-AFF release lays it out), `mixed-reality/extra/` as CHOC
   ships it (chocaff.render.choc_root), and
   OUT/<split>/{rgb,mask,affordance,label,depth,amodal}/<index>.png
   (hard links to the CHOC files where the bytes are the same).

Because the CHOC mask comes from the same z-buffer, CHOC-AFF's subtraction rule
(object alone, then mask == 200 -> arm) reproduces `label` exactly, so
`chocaff render --choc OUT` on this root gives the same labels.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from chocaff.core import atomic
from chocaff.core.camera import CHOC_INTRINSICS, Intrinsics
from chocaff.core.classes import MASK_HAND, MASK_VALUE_BY_CATEGORY, Affordance, Category
from chocaff.core.errors import ChocaffError
from chocaff.render import defaults
from chocaff.render.keys import mesh_key
from chocaff.render.labels import occlusion_ratio
from chocaff.scene.look import FrameScene, Look, LookState

#: Resample the pose when less than this share of the object stays visible (CHOC keeps heavy occlusions too).
MIN_VISIBLE_SHARE = 0.15
MIN_OBJECT_PIXELS = 150
#: Resample when the arm fills more of the image than this (a forearm brushing the lens is a dark wall).
MAX_ARM_SHARE = 0.25
MAX_POSE_ATTEMPTS = 12
#: Instance id of distractor objects in the label renderer (object 1, arm 2); their class is background.
INSTANCE_DISTRACTOR = 3
CHOC_KINDS = ("rgb", "mask", "depth", "nocs", "annotations", "amodal", "affordance")
SPLIT_KINDS = ("rgb", "mask", "affordance", "label", "depth", "amodal")
#: How distractor containers are labelled in the split `label` images (everyday objects are background either way).
DISTRACTOR_LABEL_MODES = ("background", "affordance")


@dataclass(frozen=True)
class NewDataConfig:
    """A `chocaff render` run without --choc. Paths None mean the bundled assets."""

    out: Path = Path(defaults.NEW_OUT)
    seed: int = defaults.SEED
    frames_per_pair: int = defaults.FRAMES_PER_PAIR
    table_top_fraction: float = defaults.TABLE_TOP_FRACTION
    backgrounds: Path | None = None
    objects: Path | None = None  # folder of labelled USD (or a mapping file); None: cad_labels/
    grasps: Path | None = None  # grasp folder or CHOC root; None: bundled grasps
    protocol: str = defaults.NEW_PROTOCOL
    workers: int | None = defaults.WORKERS
    gl: str = defaults.GL_PLATFORM
    randomise: bool = defaults.RANDOMISE
    tablecloth: bool = defaults.TABLECLOTH
    distractors: bool = defaults.DISTRACTORS
    sleeves: bool = defaults.SLEEVES  # some frames' arms wear a sleeve (chocaff.scene.skin)
    arm_look: bool = True  # per-frame skin tone and texture (chocaff.scene.skin); False: the grasp's flat tone
    #: other containers among the distractors: "background" (class 0) or "affordance" (their own graspable/contain
    #: labels in the split `label` images; the CHOC root still describes the held object only)
    distractor_labels: str = defaults.DISTRACTOR_LABELS
    second_hand: bool = defaults.SECOND_HAND
    max_clip: float = defaults.MAX_CLIP
    intrinsics: Intrinsics = CHOC_INTRINSICS
    object_ids: tuple[int, ...] | None = None  # restrict to these objects
    background_names: tuple[str, ...] | None = None  # restrict to these photos
    limit: int | None = None  # only the first N planned frames (quick looks, tests)
    resume: bool = True
    progress: bool = True
    contact_sheet: bool = True
    executor: str = defaults.EXECUTOR
    ray_address: str | None = None
    strict: bool = False
    look: Look = field(default_factory=Look)  # light, shadows, camera effects of the RGB (chocaff.scene.look)
    #: RGB backend: raster (pyrender), cycles (Blender Cycles, chocaff.render.cycles) or hybrid (Cycles only for
    #: frames with a glass object); labels, masks, depth and amodal come from the exact renderer either way.
    renderer: str = defaults.RENDERER
    cycles: Any = None  # chocaff.render.cycles.CyclesOptions (None: its defaults) when renderer is not raster

    def __post_init__(self) -> None:
        if self.renderer not in defaults.RENDERERS:
            raise ChocaffError(f"--renderer must be one of {', '.join(defaults.RENDERERS)}, got {self.renderer!r}")
        if self.distractor_labels not in DISTRACTOR_LABEL_MODES:
            raise ChocaffError(f"--distractor-labels must be one of {', '.join(DISTRACTOR_LABEL_MODES)}, "
                               f"got {self.distractor_labels!r}")

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        if self.renderer == "raster":  # raster runs keep the configuration (and the bytes) they always had
            d.pop("renderer"), d.pop("cycles")
        else:
            d["cycles"] = self.cycles_options().to_json()
            d["cycles"].pop("threads")  # how, not what: any thread count gives the same bytes (tests check it)
        for k in ("out", "backgrounds", "objects", "grasps"):
            d[k] = None if d[k] is None else str(d[k])
        for k in ("progress", "resume", "contact_sheet", "workers", "executor", "ray_address", "strict"):
            d.pop(k)  # how, not what: they never change the bytes
        return d

    def cycles_options(self):
        from chocaff.render.cycles import CyclesOptions

        return self.cycles if self.cycles is not None else CyclesOptions()


@dataclass(frozen=True)
class _ObjectRef:
    object_id: int
    path: Path
    category: Category


# --------------------------------------------------------------------------- pure image helpers


def choc_mask(instance: np.ndarray, category: Category) -> np.ndarray:
    """Visible segmentation in CHOC's values: object (instance 1) -> 50/100/150, arm (instance 2) -> 200."""
    mask = np.zeros(instance.shape, np.uint8)
    mask[instance == 1] = MASK_VALUE_BY_CATEGORY[category]
    mask[instance == 2] = MASK_HAND
    return mask


def depth_mm(depth_m: np.ndarray) -> np.ndarray:
    """Metres (0 = nothing) -> CHOC depth: uint16 millimetres, 3 identical channels."""
    mm = np.clip(np.rint(depth_m.astype(np.float64) * 1000.0), 0, 65535).astype(np.uint16)
    return np.repeat(mm[:, :, None], 3, axis=2)


def nocs_u8(nocs: np.ndarray, covered: np.ndarray) -> np.ndarray:
    """Float NOCS (H,W,3, 0..1) -> CHOC's 8-bit RGB NOCS image: round(value * 255) on the object, 0 elsewhere.

    The CHOC toolkit decodes value / 255 - 0.5 (times the space diagonal), so rounding keeps the error
    within half a step (diagonal / 510, under 0.6 mm for a 30 cm object).
    """
    out = np.zeros(nocs.shape, np.uint8)
    out[covered] = np.rint(np.clip(nocs[covered].astype(np.float64), 0.0, 1.0) * 255.0).astype(np.uint8)
    return out


# --------------------------------------------------------------------------- the job


class NewFrameJob:
    """The runner's FrameJob for new data: picklable (config + plan only); renderers made in setup()."""

    def __init__(self, config: NewDataConfig, frames: Sequence[Any], objects: dict[int, _ObjectRef],
                 backgrounds: dict[str, Any], grasps: dict[int, Any], grasp_root: Path | None,
                 grasp_roots: dict[int, Path] | None = None) -> None:
        self.config = config
        self.frames = {f.index: f for f in frames}
        self.objects = objects
        self.backgrounds = backgrounds
        self.grasps = grasps
        self.grasp_root = grasp_root
        self.grasp_roots = dict(grasp_roots or {})  # grasp id -> folder, for grasps fitted to a user's container
        self._init_caches()

    def _init_caches(self) -> None:
        self._labels = None
        self._rgb = None
        self._cycles = None
        self._look = None
        self._meshes: dict[int, Any] = {}
        self._geometry: dict[int, Any] = {}
        self._hands: dict[int, tuple[Any, np.ndarray]] = {}
        self._keys: dict[tuple[str, int], str] = {}  # GPU cache key of each loaded mesh (chocaff.render.keys)
        self._photos: dict[str, np.ndarray] = {}
        self._samples: dict[int, np.ndarray] = {}
        self._arms: dict[int, Any] = {}  # grasp id -> chocaff.scene.skin.ArmGeometry
        self._grasp_tables: dict[Path, tuple[dict, dict]] = {}
        self._hand_samples: dict[int, np.ndarray] = {}

    def __getstate__(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in ("config", "frames", "objects", "backgrounds", "grasps", "grasp_root",
                                               "grasp_roots")}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._init_caches()

    def fingerprint(self) -> str:
        plan = [asdict(f) for f in sorted(self.frames.values(), key=lambda f: f.index)]
        payload = {"config": self.config.to_json(), "plan": plan,
                   "objects": {str(k): str(v.path) for k, v in sorted(self.objects.items())}}
        return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()

    def setup(self) -> None:
        from renderers.label_renderer import process_renderer
        from renderers.rgb_renderer import RgbRenderer

        self._labels = process_renderer(self.config.intrinsics, platform=self.config.gl)
        if self.config.renderer != "cycles":
            self._rgb = RgbRenderer(self.config.intrinsics, platform=self.config.gl)
            self._look = LookState(self.config.look, self.config.intrinsics)

    def teardown(self) -> None:
        # Label renderer first: pyrender's renderer terminates the EGL display both contexts share.
        if self._labels is not None:
            self._labels.close()
        if self._rgb is not None:
            self._rgb.close()
        if self._cycles is not None:
            self._cycles.close()
        self._init_caches()

    # ------------------------------------------------------------ cached inputs

    def _object(self, object_id: int):
        lm = self._meshes.get(object_id)
        if lm is None:
            from chocaff.scene.sampler import ObjectGeometry
            from chocaff.mesh.usd_io import read_labelled_usd

            ref = self.objects[object_id]
            lm = self._meshes[object_id] = read_labelled_usd(ref.path)
            self._keys[("object", object_id)] = mesh_key("object", object_id, lm)
            open_top = lm.category != Category.BOX  # cups and glasses: hand-held poses show the cavity
            self._geometry[object_id] = ObjectGeometry.from_mesh(object_id, lm.mesh, open_top=open_top)
        return lm, self._geometry[object_id]

    def _hand(self, grasp_id: int):
        got = self._hands.get(grasp_id)
        if got is None:
            from chocaff.hands.grasps import read_grasp_mesh

            mesh = read_grasp_mesh(grasp_id, self.grasp_roots.get(grasp_id, self.grasp_root))
            try:
                hull = np.asarray(mesh.convex_hull.vertices)
            except Exception:
                hull = np.asarray(mesh.vertices)
            got = self._hands[grasp_id] = (mesh, hull)
            self._keys[("grasp", grasp_id)] = mesh_key("grasp", grasp_id, mesh)
        return got

    def _photo(self, name: str) -> np.ndarray:
        img = self._photos.get(name)
        if img is None:
            img = self._photos[name] = self.backgrounds[name].read()
        return img

    # ------------------------------------------------------------ one frame

    def process(self, index: str):
        from chocaff.scene.composite import apply_randomisation, draw_randomisation
        from chocaff.runner.engine import FrameOutcome, frame_rng
        from chocaff.scene.sampler import SamplerConfig, sample_hand_pose, sample_table_pose

        if self._labels is None:
            self.setup()
        cfg = self.config
        spec = self.frames[index]
        rng = frame_rng(cfg.seed, index)
        lm, geom = self._object(spec.object_id)
        bg = self.backgrounds[spec.background]
        scfg = SamplerConfig(max_clip=cfg.max_clip)
        grasp = self.grasps.get(spec.grasp_id) if spec.grasp_id is not None else None
        if spec.grasp_id is not None and grasp is None:
            raise ChocaffError(f"frame {index}: unknown grasp id {spec.grasp_id}")
        hand_mesh, hand_hull = self._hand(spec.grasp_id) if grasp is not None else (None, np.zeros((0, 3)))
        cloth, table_rows = self._tablecloth(rng, bg)

        for attempt in range(1, MAX_POSE_ATTEMPTS + 1):
            if grasp is not None:
                plan = sample_hand_pose(rng, geom, grasp_id=grasp.id, alignment_angle=grasp.alignment_angle,
                                        hand_points=hand_hull, background=bg.name,
                                        camera_height_m=bg.camera_height_m, camera_pitch_deg=bg.camera_pitch_deg,
                                        intrinsics=cfg.intrinsics, config=scfg)
            else:
                plan = sample_table_pose(rng, geom, background=bg.name, camera_height_m=bg.camera_height_m,
                                         camera_pitch_deg=bg.camera_pitch_deg, intrinsics=cfg.intrinsics, config=scfg,
                                         rows=table_rows)
            views = self._label_views(plan.annotation, lm, hand_mesh)
            amodal = views["alone"] > 0
            visible = views["instance"] == 1
            n_amodal = int(np.count_nonzero(amodal))
            arm_share = np.count_nonzero(views["instance"] == 2) / views["instance"].size
            if (n_amodal >= MIN_OBJECT_PIXELS and np.count_nonzero(visible) >= MIN_VISIBLE_SHARE * n_amodal
                    and arm_share <= MAX_ARM_SHARE):
                break
        else:
            raise ChocaffError(f"frame {index}: object {spec.object_id} hidden by the arm, too small, or the arm "
                               f"filling the view in {MAX_POSE_ATTEMPTS} sampled poses (background {bg.name})")

        clutter = self._distractors(rng, bg, cloth, table_rows, plan.annotation, lm, hand_mesh, grasp)
        if clutter:  # they stand clear of object and arm: redraw the frame's z-buffer with them in it
            views = self._label_views(plan.annotation, lm, hand_mesh, clutter)
            amodal = views["alone"] > 0

        category = lm.category
        nocs = nocs_u8(views["nocs"], amodal)
        mask = choc_mask(views["instance"], category)
        label = views["labels"]
        affordance = views["alone"]
        amodal_img = np.where(amodal, np.uint8(MASK_VALUE_BY_CATEGORY[category]), np.uint8(0))
        occ = occlusion_ratio(amodal, mask)
        a = replace(plan.annotation, occlusion_ratio=float(occ))

        skin_draw, skin = self._skin(index, grasp, hand_mesh)
        glass = str((lm.meta.get("material") or {}).get("kind", "")).lower() == "glass"
        if self._backend(glass) == "cycles":  # Cycles: its scene description; the seed is the frame's last draw
            lighting = _draw_lighting(rng)
            scene = self.describe(a, lm, grasp, hand_mesh, views, lighting, bg, cloth, clutter, skin)
            shadow = float(rng.uniform(0.3, 0.55)) if grasp is None else None  # unused by Cycles, kept in step
            params = draw_randomisation(rng) if cfg.randomise else None
            renderer = self._cycles_rgb(index, scene, views["instance"], int(rng.integers(0, 2**31 - 1)))
            rgb = renderer.pop("rgb")
            if params is not None:
                rgb = apply_randomisation(rgb, params)
            look = {"lighting": lighting.to_json(), "randomisation": params, "contact_shadow": shadow,
                    "renderer": renderer}
        else:  # raster: light, shadows, glass, camera and compositing by chocaff.scene.look
            from renderers.rgb_renderer import RgbItem

            items = [RgbItem(m.key, m.mesh, m.camera_from_mesh, m.material, m.skin_tone,
                             None if m.appearance is None else m.appearance.arrays())
                     for m in self._scene_meshes(a, lm, grasp, hand_mesh, views, clutter, skin)]
            footprint = _footprint_uv(geom, views["cam_object"], cfg.intrinsics) if grasp is None else None
            frame = FrameScene(items, views["instance"], views["depth"], glass, footprint)
            rgb, look = self._look.frame_rgb(rng, self._rgb, frame, self._frame_photo(bg, cloth), bg, cfg.randomise,
                                             light_photo=self._photo(bg.name))
            if cfg.renderer != "raster":
                look["renderer"] = {"backend": "raster"}
        if skin_draw is not None:
            look["skin"] = skin_draw.to_json()

        return FrameOutcome(index, *self._write(index, spec, a, category, grasp, rgb, mask, views["depth"],
                                               amodal_img, affordance, label, occ, plan, look, attempt, cloth,
                                               clutter, nocs))

    def describe(self, a, lm, grasp, hand_mesh, views, lighting, bg, cloth=None, clutter=(), skin=None):
        """The frame's scene, once, for the Cycles backend (chocaff.scene.description)."""
        from chocaff.scene.description import SceneDescription, photo_environment, support_plane

        photo = self._frame_photo(bg, cloth)
        return SceneDescription(
            intrinsics=self.config.intrinsics, meshes=tuple(self._scene_meshes(a, lm, grasp, hand_mesh, views, clutter, skin)),
            lighting=lighting, environment=photo_environment(photo, lighting.ambient), photo=photo,
            photo_name=bg.name, support_plane=support_plane(bg.camera_height_m, bg.camera_pitch_deg))

    def _scene_meshes(self, a, lm, grasp, hand_mesh, views, clutter=(), skin=None) -> list:
        """What either RGB backend draws: the object, the arm (with the frame's look `skin`, an ArmLook, when
        given), the distractors (background class, instance 3)."""
        from chocaff.scene.description import INSTANCE_ARM, INSTANCE_OBJECT, SceneMesh

        meshes = [SceneMesh(self._keys[("object", a.object_id)], lm.mesh, views["cam_object"], INSTANCE_OBJECT,
                            material=lm.meta.get("material"))]
        if hand_mesh is not None:
            meshes.append(SceneMesh(self._keys[("grasp", grasp.id)], hand_mesh, views["cam_hand"], INSTANCE_ARM,
                                    skin_tone=tuple(float(c) for c in grasp.skin_tone), appearance=skin))
        from chocaff.scene.distractors import ContainerDraw, SecondHandDraw

        for d, mesh, pose in clutter:
            if isinstance(d, SecondHandDraw):
                tone = tuple(float(c) for c in self.grasps[d.grasp_id].skin_tone)
                meshes.append(SceneMesh(self._keys[("grasp", d.grasp_id)], mesh, pose, INSTANCE_ARM, skin_tone=tone))
            elif isinstance(d, ContainerDraw):
                meshes.append(SceneMesh(self._keys[("object", d.object_id)], mesh.mesh, pose, INSTANCE_DISTRACTOR,
                                        material=mesh.meta.get("material")))
            else:
                material = {"kind": "cardboard" if d.kind in ("book", "carton") else "plastic",
                            "base_color": list(d.colour), "roughness": 0.5}
                meshes.append(SceneMesh(_clutter_key(d) + f":{d.colour}", mesh, pose, INSTANCE_DISTRACTOR,
                                        material=material))
        return meshes

    def _skin(self, index: str, grasp, hand_mesh):
        """The frame's arm look (chocaff.scene.skin): its draw (recorded) and appearance, or (None, None) for
        table-top frames and runs with arm_look off. Drawn from the frame's skin generator, apart from the main
        one, so the labels and every other draw are the same with and without it and with and without sleeves."""
        if grasp is None or not self.config.arm_look:
            return None, None
        from chocaff.scene.skin import arm_look, draw_skin, skin_rng

        draw = draw_skin(skin_rng(self.config.seed, index), sleeves=self.config.sleeves)
        geom = self._arm(grasp.id, hand_mesh)
        if draw.sleeve is not None and geom.wrist_distance is None:
            draw = replace(draw, sleeve=None, sleeve_note="the grasp table gives no forearm direction and arm length")
        return draw, arm_look(geom, draw)

    def _arm(self, grasp_id: int, hand_mesh):
        """The grasp's chocaff.scene.skin.ArmGeometry, once: creases, and per vertex metres from the wrist along the
        forearm, from the grasp table's forearm direction and arm length (None where the table has neither: CHOC's
        own grasps)."""
        if grasp_id not in self._arms:
            from chocaff.core.jsonio import read_json
            from chocaff.hands.grasps import TABLE_NAME, grasp_extras, grasps_dir
            from chocaff.scene.skin import arm_geometry, wrist_distance, wrist_to_end

            folder = grasps_dir(self.grasp_roots.get(grasp_id, self.grasp_root))
            table = self._grasp_tables.get(folder)
            if table is None:
                raw = read_json(folder / TABLE_NAME, "grasp table") if (folder / TABLE_NAME).is_file() else {}
                hand = raw.get("hand") if isinstance(raw, dict) else None
                table = self._grasp_tables[folder] = (hand if isinstance(hand, dict) else {},
                                                      grasp_extras(folder) if raw else {})
            hand, rows = table
            direction = (rows.get(int(grasp_id)) or {}).get("forearm_direction")
            end = wrist_to_end(hand)
            dist = None if direction is None or end is None else wrist_distance(hand_mesh.vertices, direction, end)
            self._arms[grasp_id] = arm_geometry(hand_mesh.vertices, hand_mesh.faces, dist)
        return self._arms[grasp_id]

    def _frame_photo(self, bg, cloth=None) -> np.ndarray:
        """The background photo, with the frame's tablecloth painted in (below everything else: exact)."""
        photo = self._photo(bg.name)
        if cloth is not None:
            from chocaff.scene.distractors import paint_tablecloth

            photo = paint_tablecloth(photo, cloth, self.config.intrinsics, bg.camera_height_m, bg.camera_pitch_deg)
        return photo

    def backend_for(self, scene) -> str:
        """raster or cycles for this frame: hybrid runs send only frames with glass to Cycles."""
        return self._backend(scene.has_glass)

    def _backend(self, has_glass: bool) -> str:
        r = self.config.renderer
        return "cycles" if r == "cycles" or (r == "hybrid" and has_glass) else "raster"

    def cycles_backend(self):
        """This process's Blender worker (chocaff.render.cycles.CyclesBackend), started at its first Cycles frame:
        one per runner worker or Ray actor, closed in teardown; hybrid runs without glass frames start none."""
        if self._cycles is None:
            from chocaff.render.cycles import CyclesBackend

            self._cycles = CyclesBackend(self.config.cycles_options())
        return self._cycles

    def _cycles_rgb(self, index: str, scene, instance: np.ndarray, seed: int) -> dict[str, Any]:
        """The Cycles backend; also checks its object-index pass against the exact instances (recorded)."""
        from chocaff.render.cycles import index_iou
        from renderers.errors import RendererError

        try:
            image = self.cycles_backend().render(scene, seed, frame=index)
        except RendererError as exc:  # a Blender error or a crashed worker: this frame fails, the run goes on
            raise ChocaffError(f"frame {index}: {exc}") from None
        opts = self.config.cycles_options()
        return {"rgb": image.rgb, "backend": "cycles", "seed": seed, "samples": opts.samples,
                "denoise": opts.denoise, "device": opts.device.upper(), "blender": self._cycles.info.get("blender"),
                "index_iou": index_iou(image.passes["index"], instance)}

    def _tablecloth(self, rng, bg):
        """The frame's tablecloth (backgrounds that show no table, when enabled) and the image rows where
        table-top objects may stand: on the cloth, short of its far edge."""
        if not (self.config.tablecloth and bg.surface == "virtual"):
            return None, bg.support_rows
        from chocaff.scene.distractors import draw_tablecloth, far_edge_row

        cloth = draw_tablecloth(rng)
        edge = far_edge_row(cloth, self.config.intrinsics, bg.camera_height_m, bg.camera_pitch_deg)
        top = min(max(bg.support_rows[0], edge + 0.04), 0.9)
        return cloth, (top, 1.0)

    def _distractors(self, rng, bg, cloth, rows, a, lm, hand_mesh, grasp=None) -> tuple:
        """The frame's clutter on a virtual support plane (when enabled): everyday objects and other containers
        of the run's library (--distractors), a second arm (--second-hand); (draw, mesh, camera pose) each."""
        cfg = self.config
        from chocaff.scene.distractors import clutter_stands

        if not clutter_stands(cfg.tablecloth, cfg.distractors, cfg.second_hand, bg.surface):
            return ()
        from chocaff.choc.poses import transform, world_from_hand, world_from_object, world_to_camera
        from chocaff.scene.distractors import (Shape, distractor_mesh_cached, place_clutter, world_from_distractor,
                                               world_from_second_hand)

        keep = [transform(world_from_object(a), self._object_samples(a.object_id, lm))]
        if hand_mesh is not None:
            keep.append(transform(world_from_hand(a), np.asarray(hand_mesh.vertices)))
        others = tuple(oid for oid in sorted(self.objects) if oid != a.object_id) if cfg.distractors else ()
        hands = ()
        if cfg.second_hand:  # another grasp of the run's objects; the other hand side than the held arm's
            hands = tuple(gid for gid, g in sorted(self.grasps.items()) if g.object_id in self.objects
                          and gid != a.grasp_id and (grasp is None or g.hand_side != grasp.hand_side))

        def container_shape(oid):
            other, _ = self._object(oid)
            return Shape.of(self._object_samples(oid, other))

        drawn = place_clutter(rng, np.concatenate(keep), cfg.intrinsics, bg.camera_height_m, bg.camera_pitch_deg,
                              rows, far_m=None if cloth is None else cloth.far_m, everyday=cfg.distractors,
                              containers=others, container_shape=container_shape, hands=hands,
                              hand_shape=self._hand_shape)
        h, pitch = bg.camera_height_m, bg.camera_pitch_deg
        out = [(d, distractor_mesh_cached(d), world_to_camera(world_from_distractor(d, h, pitch)))
               for d in drawn.everyday]
        out += [(d, self._object(d.object_id)[0], world_to_camera(world_from_distractor(d, h, pitch)))
                for d in drawn.containers]
        if drawn.second_hand is not None:
            d = drawn.second_hand
            mesh = self._hand(d.grasp_id)[0]
            out.append((d, mesh, world_to_camera(world_from_second_hand(d, mesh.vertices, h, pitch))))
        return tuple(out)

    def _object_samples(self, object_id: int, lm) -> np.ndarray:
        samples = self._samples.get(object_id)
        if samples is None:
            from chocaff.scene.distractors import surface_samples

            samples = self._samples[object_id] = surface_samples(lm.mesh)
        return samples

    def _hand_shape(self, grasp_id: int) -> tuple[np.ndarray, np.ndarray]:
        """A grasp mesh's vertices and surface samples (for the second arm's resting frame and its gap test)."""
        mesh = self._hand(grasp_id)[0]
        samples = self._hand_samples.get(grasp_id)
        if samples is None:
            from chocaff.scene.distractors import surface_samples

            samples = self._hand_samples[grasp_id] = surface_samples(mesh)
        return np.asarray(mesh.vertices), samples

    def _label_views(self, a, lm, hand_mesh, clutter=()) -> dict[str, Any]:
        from chocaff.choc.poses import camera_from_hand, camera_from_object, nocs_matrix
        from chocaff.render.choc_root import object_dims
        from renderers.label_renderer import RenderItem

        cam_obj = camera_from_object(a, convention="opengl")
        obj_item = RenderItem(self._keys[("object", a.object_id)], lm, cam_obj, None, 1,
                              nocs_from_mesh=nocs_matrix(a, object_dims(lm.mesh)))
        items = [obj_item]
        cam_hand = None
        if hand_mesh is not None:
            cam_hand = camera_from_hand(a, convention="opengl")
            items.append(RenderItem(self._keys[("grasp", a.grasp_id)], hand_mesh, cam_hand, int(Affordance.ARM), 2))
        # distractors: instance 3 (CHOC mask 0), no NOCS frame; in the object-alone pass too, since the CHOC-AFF
        # `affordance` image leaves out the hand only. There they are background always (the CHOC root describes the
        # held object); in the full pass other containers carry their own face labels with --distractor-labels
        # affordance. A second arm is class arm, instance 2 (CHOC mask 200), full pass only (it is a hand). The
        # object alone (CHOC-AFF's affordance image and CHOC's amodal NOCS) is one exact pass: labels and NOCS
        # share its coverage and z-buffer.
        from chocaff.scene.distractors import ContainerDraw, SecondHandDraw

        own = None if self.config.distractor_labels == "affordance" else 0
        near, near_alone = [], []
        for d, mesh, pose in clutter:
            if isinstance(d, SecondHandDraw):
                near.append(RenderItem(self._keys[("grasp", d.grasp_id)], mesh, pose, int(Affordance.ARM), 2))
                continue
            key = self._keys[("object", d.object_id)] if isinstance(d, ContainerDraw) else _clutter_key(d)
            near.append(RenderItem(key, mesh, pose, own if isinstance(d, ContainerDraw) else 0, INSTANCE_DISTRACTOR))
            near_alone.append(RenderItem(key, mesh, pose, 0, INSTANCE_DISTRACTOR))
        if hand_mesh is not None or near:
            full = self._labels.render(items + near, outputs=("labels", "depth", "instance"))
            alone = self._labels.render([obj_item] + near_alone, outputs=("labels", "nocs"))
        else:
            full = alone = self._labels.render(items, outputs=("labels", "depth", "instance", "nocs"))
        # CHOC depth holds the object and the hand only
        depth = np.where(full.instance == INSTANCE_DISTRACTOR, 0.0, full.depth) if near else full.depth
        return {"labels": full.labels, "depth": depth, "instance": full.instance, "alone": alone.labels,
                "nocs": alone.nocs, "cam_object": cam_obj, "cam_hand": cam_hand}

    def _write(self, index, spec, a, category, grasp, rgb, mask, depth, amodal_img, affordance, label, occ, plan,
               look, attempts, cloth=None, clutter=(), nocs=None):
        from chocaff.choc.layout import frame_path
        from chocaff.core.images import encode_label_png, encode_png, sha256_bytes
        from chocaff.dataset.manifest import FrameRecord, class_pixel_counts, visible_bbox
        from chocaff.choc.poses import annotation_to_json, pose_fields

        out = self.config.out
        shared = {"rgb": encode_png(rgb), "mask": encode_png(mask), "depth": encode_png(depth_mm(depth)),
                  "nocs": encode_png(nocs), "amodal": encode_png(amodal_img), "affordance": encode_label_png(affordance)}
        extra_files: dict[str, str] = {}
        choc_paths: dict[str, Path] = {}
        for kind, data in shared.items():
            p = frame_path(out, kind, index)
            atomic.write_bytes(p, data)
            choc_paths[kind] = p
            extra_files[p.relative_to(out).as_posix()] = sha256_bytes(data)
        ann_path = frame_path(out, "annotations", index)
        atomic.write_json(ann_path, annotation_to_json(a))
        extra_files[ann_path.relative_to(out).as_posix()] = sha256_bytes(ann_path.read_bytes())

        files: dict[str, str] = {}
        sha: dict[str, str] = {}
        for kind in SPLIT_KINDS:
            rel = f"{spec.split}/{kind}/{index}.png"
            if kind in shared:
                atomic.link_or_write(choc_paths[kind], shared[kind], out / rel)
                digest = extra_files[choc_paths[kind].relative_to(out).as_posix()]
            else:
                data = encode_label_png(label)
                atomic.write_bytes(out / rel, data)
                digest = sha256_bytes(data)
            files[kind], sha[kind] = rel, digest
        angle = float(a.initial_rotation) if a.initial_rotation is not None else 0.0
        record = FrameRecord(
            index=index, split=spec.split, files=files, sha256=sha, object_id=int(a.object_id),
            category=category.label, grasp_id=a.grasp_id,
            hand_side=None if grasp is None else grasp.hand_side,
            grasp_type=None if grasp is None else grasp.grasp_type,
            background=a.background_id, pose={**pose_fields(a, angle), "alignment": "choc"},
            class_pixels=class_pixel_counts(label), bbox_xywh=visible_bbox(label),
            occlusion_ratio=round(float(occ), 6), qc_iou=None,
            extra={"source": "new", "mode": plan.mode, "sampler": {**plan.to_json(), "pose_attempts": attempts},
                   **look,  # lighting, randomisation, contact_shadow, plane_shadow, camera, renderer (chocaff.scene.look)
                   **({"tablecloth": cloth.to_json()} if cloth is not None else {}),
                   **_clutter_json(clutter, self.config.distractor_labels),
                   "choc_files": {k: p.relative_to(out).as_posix() for k, p in choc_paths.items()}
                   | {"annotations": ann_path.relative_to(out).as_posix()}}
        )
        return record, None, extra_files


def _clutter_json(clutter, labels_mode: str) -> dict:
    """The frame's clutter draws for the manifest row: `distractors` (everyday objects), `distractor_containers`
    (with `distractor_labels`, how they are labelled) and `second_hand`; each key only when drawn."""
    from chocaff.scene.distractors import ContainerDraw, SecondHandDraw

    everyday = [d.to_json() for d, _, _ in clutter if not isinstance(d, (ContainerDraw, SecondHandDraw))]
    containers = [d.to_json() for d, _, _ in clutter if isinstance(d, ContainerDraw)]
    hands = [d.to_json() for d, _, _ in clutter if isinstance(d, SecondHandDraw)]
    out: dict = {}
    if everyday:
        out["distractors"] = everyday
    if containers:
        out["distractor_containers"] = containers
        out["distractor_labels"] = labels_mode
    if hands:
        out["second_hand"] = hands[0]
    return out


def _clutter_key(d) -> str:
    """GPU cache key of a distractor's mesh: its kind and (quantised) size fix the geometry."""
    return f"distractor:{d.kind}:{d.size_m}"


def _footprint_uv(geom, camera_from_object: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """Pixel positions of the object's base outline, widened by 8% (the shadow reaches a little beyond it)."""
    from chocaff.choc.poses import project_points

    pts = geom.points[geom.points[:, 2] <= 0.02 * geom.height + 1e-4]
    if len(pts) < 3:
        return np.zeros((0, 2))
    pts = pts * np.array([1.08, 1.08, 1.0])
    cam = pts @ camera_from_object[:3, :3].T + camera_from_object[:3, 3]
    return project_points(cam, intrinsics.matrix(), "opengl")


def _draw_lighting(rng):
    from renderers.rgb_renderer import draw_lighting

    return draw_lighting(rng)


# --------------------------------------------------------------------------- the driver


@dataclass(frozen=True)
class NewRunInputs:
    """Everything resolved before rendering (tests and the CLI inspect it)."""

    objects: dict[int, _ObjectRef]
    backgrounds: dict[str, Any]
    grasps: dict[int, Any]
    grasp_root: Path | None
    protocol: Any
    frames: tuple[Any, ...]
    dropped_pairs: int = 0
    notes: tuple[str, ...] = field(default_factory=tuple)
    grasp_roots: dict[int, Path] = field(default_factory=dict)  # grasps fitted to a user's container
    assigned_ids: dict[str, int] = field(default_factory=dict)  # file (relative to --objects) -> id given by this run


def resolve_inputs(config: NewDataConfig) -> NewRunInputs:
    from chocaff.core.assets import cad_labels_dir
    from chocaff.scene.backgrounds import read_backgrounds
    from chocaff.hands.grasps import read_grasp_table
    from chocaff.mesh.label_library import read_label_library
    from chocaff.dataset.protocol import read_protocol
    from chocaff.scene.sampler import plan_frames
    from chocaff.mesh.usd_io import read_usd_info
    from chocaff.core.assets import backgrounds_dir

    k = config.intrinsics
    bgs = read_backgrounds(config.backgrounds or backgrounds_dir(), size=(k.width, k.height))
    if config.background_names is not None:
        missing = sorted(set(config.background_names) - {b.name for b in bgs})
        if missing:
            raise ChocaffError(f"background(s) {', '.join(missing)} not in the folder", config.backgrounds or backgrounds_dir())
        bgs = tuple(b for b in bgs if b.name in set(config.background_names))
    grasp_root = None if config.grasps is None else Path(config.grasps)
    grasps = read_grasp_table(grasp_root)
    # files that record no object id get one clear of the folder's other ids and of the grasp table's objects
    # and grasp ids (their fitted grasps are numbered 6 x id + 0..5): chocaff.mesh.label_library.assign_object_ids
    library = read_label_library(config.objects or cad_labels_dir(), unnumbered_ok=True).numbered(
        taken={g.object_id for g in grasps.values()}, grasp_ids=grasps)
    ids = sorted(library.paths)
    if config.object_ids is not None:
        library.require(config.object_ids)
        ids = sorted(set(int(i) for i in config.object_ids))
    if not ids:
        raise ChocaffError("no labelled objects (USD with an object_id) found", config.objects or cad_labels_dir())
    objects: dict[int, _ObjectRef] = {}
    for oid in ids:
        path = library.path_for(oid)
        info = read_usd_info(path)
        try:
            cat = Category.parse(info.get("category"))
        except ValueError as exc:
            raise ChocaffError(str(exc), path) from None
        objects[oid] = _ObjectRef(oid, Path(path).resolve(), cat)
    by_object: dict[int, list[int]] = {}
    for g in grasps.values():
        if g.object_id in objects:
            by_object.setdefault(g.object_id, []).append(g.id)
    assigned = {name: oid for name, oid in library.assigned.items() if oid in objects}
    grasps, grasp_roots, fit_notes = _own_grasps(objects, ids, by_object, dict(grasps), set(assigned.values()))
    protocol = read_protocol(config.protocol)
    cats = {oid: objects[oid].category for oid in ids}
    dropped = sum(protocol.assign(oid, b.name, cats[oid]) is None for oid in ids for b in bgs)
    pairs = protocol.pairs(cats, [b.name for b in bgs])
    frames = plan_frames(pairs, by_object, frames_per_pair=config.frames_per_pair,
                         table_top_fraction=config.table_top_fraction, limit=config.limit)
    if config.limit is not None:
        frames = frames[: max(0, int(config.limit))]
    notes = (tuple(f"{name} records no object id: rendered as object {oid}" for name, oid in assigned.items())
             + fit_notes + tuple(f"object {oid} has no grasps: table-top frames only" for oid in ids if oid not in by_object))
    return NewRunInputs(objects, {b.name: b for b in bgs}, {g.id: g for g in grasps.values()}, grasp_root, protocol,
                        tuple(frames), dropped, notes, grasp_roots, assigned)


def _own_grasps(objects, ids, by_object, grasps, assigned=frozenset()):
    """Grasps for every container the grasp table does not cover, fitted once and cached beside its USD
    (chocaff.hands.own; `assigned`: ids this run gave, which the file's bytes do not record); `by_object`
    gains their ids. Returns (grasps, grasp id -> folder, notes)."""
    from chocaff.choc.tables import read_grasp_table as load_table
    from chocaff.hands.own import own_grasps

    roots: dict[int, Path] = {}
    notes: list[str] = []
    for oid in ids:
        if oid in by_object:
            continue
        try:
            folder = own_grasps(objects[oid].path, oid, assigned=oid in assigned)
        except ValueError as exc:
            notes.append(f"object {oid}: no grasp fits ({exc})")
            continue
        table = load_table(folder)
        clash = sorted(set(table) & set(grasps))
        if clash:
            raise ChocaffError(f"grasps fitted to object {oid} reuse grasp ids {clash} of the grasp table; give the "
                               f"object an id whose grasps (6 x id + 0..5) are free", objects[oid].path)
        grasps.update(table)
        roots.update({gid: folder for gid in table})
        by_object[oid] = sorted(table)
        notes.append(f"object {oid}: {len(table)} grasps fitted, cached in {folder}")
    return grasps, roots, tuple(notes)


def _write_extra(out: Path, inputs: NewRunInputs) -> dict[str, str]:
    """CHOC's `mixed-reality/extra/` (object meshes and table, grasp meshes and tables) for this run's objects.
    Returns path relative to OUT -> sha256 of what it wrote (listed in files.sha256 for `check`)."""
    from chocaff.hands.grasps import grasps_dir
    from chocaff.mesh.usd_io import read_labelled_usd
    from chocaff.render.choc_root import write_extra

    meshes = {oid: read_labelled_usd(ref.path) for oid, ref in sorted(inputs.objects.items())}
    training = {oid for oid, ref in inputs.objects.items()
                if any(inputs.protocol.assign(oid, b, ref.category) == "training" for b in inputs.backgrounds)}
    # grasps fitted to the user's containers (cached beside them) join the table, so `render --choc OUT` knows them
    return write_extra(out, meshes, grasps_dir(inputs.grasp_root), inputs.grasps, training, inputs.grasp_roots,
                       assigned_ids=inputs.assigned_ids)


@dataclass(frozen=True)
class NewRun:
    result: Any  # chocaff.runner.engine.RunResult
    summary: dict[str, Any]
    inputs: NewRunInputs


def run_new(config: NewDataConfig):
    """Render every planned frame (see run_new_full); returns the runner's RunResult."""
    return run_new_full(config).result


def run_new_full(config: NewDataConfig) -> NewRun:
    """Render every planned frame, then manifests, dataset card, report.json and contact_sheet.png."""
    from chocaff.core import folder_lock
    from chocaff.core.paths import check_output_dir, make_output_dir, refuse_linked_folders

    out = check_output_dir(Path(config.out).resolve())
    config = replace(config, out=out)
    inputs = resolve_inputs(config)
    if not inputs.frames:
        raise ChocaffError("no frames to render (the protocol drops every object/background pair)", out)
    make_output_dir(out)
    refuse_linked_folders(out)
    with folder_lock.acquire(out):  # before the first write: a refused run leaves OUT as it was
        return _render_locked(config, out, inputs)


def _render_locked(config: NewDataConfig, out: Path, inputs: NewRunInputs) -> NewRun:
    from chocaff.render import report
    from chocaff.dataset.manifest import write_dataset_card, write_split_manifests
    from chocaff.runner.engine import run_frames

    tables = _write_extra(out, inputs)
    job = NewFrameJob(config, inputs.frames, inputs.objects, inputs.backgrounds, inputs.grasps, inputs.grasp_root,
                      inputs.grasp_roots)
    result = run_frames(job, [f.index for f in inputs.frames], out, workers=config.workers, executor=config.executor,
                        ray_address=config.ray_address, resume=config.resume, strict=config.strict,
                        progress=config.progress, description="render (new data)", extra_files=tables)
    splits = tuple(inputs.protocol.splits)
    write_split_manifests(out, result.records, splits=splits)
    summary = report.summarise(result.records, result.failures, splits=splits, run=result)
    report.write_report(out, summary)
    card_config = {**config.to_json(), "backgrounds_used": sorted(inputs.backgrounds),
                   "objects_used": sorted(inputs.objects), "sampler": _sampler_json(config)}
    if inputs.assigned_ids:
        card_config["assigned_object_ids"] = dict(inputs.assigned_ids)
    write_dataset_card(out, protocol=inputs.protocol, records=result.records, config=card_config, seed=config.seed,
                       splits=splits, extra={"source": "new", "notes": list(inputs.notes), **_renderer_card(config),
                                             "background_info": {n: _bg_json(b) for n, b in inputs.backgrounds.items()}})
    if config.contact_sheet and result.records:
        from chocaff.dataset.contact_sheet import write_contact_sheet

        write_contact_sheet(out, out / "contact_sheet.png")
    return NewRun(result, summary, inputs)


def _renderer_card(config: NewDataConfig) -> dict:
    """What the dataset card says about the RGB backend (nothing for raster runs, as before)."""
    if config.renderer == "raster":
        return {}
    from chocaff.render.cycles import REPRODUCIBILITY

    return {"renderer": {"name": config.renderer, "cycles": config.cycles_options().to_json(),
                         "rgb_bitwise_reproducible": REPRODUCIBILITY}}


def _sampler_json(config: NewDataConfig) -> dict:
    from chocaff.scene.sampler import SamplerConfig

    return SamplerConfig(max_clip=config.max_clip).to_json()


def _bg_json(b) -> dict:
    return {"licence": b.licence, "source": b.source, **b.plane_json()}
