"""The raster RGB backend: a frame's description -> `Layers` with pyrender (EGL or OSMesa), for the compositor.

What it draws, from `chocaff.scene.frame.FrameDescription` only: the frame's meshes with their surfaces
(`chocaff.scene.materials`), lit by the frame's light translated for the rasteriser (an environment
becomes SH irradiance + a prefiltered atlas + its directional lights with shadow maps,
`chocaff.scene.environment.EnvironmentCache.ibl`; the flat light is drawn as it is); the meshes' shadow on
the photo's support surface (only where its JSON gives one: a light view of the sun through the meshes,
`chocaff.scene.shadows`); a soft contact shadow under a standing object (the raster stand-in for the
occlusion a path tracer finds); and the photo bent by glass (`chocaff.scene.glass`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Sequence

import numpy as np

from chocaff.scene.frame import FrameDescription, FrameMesh
from chocaff.scene.look import Layers

if TYPE_CHECKING:
    from chocaff.core.camera import Intrinsics
    from chocaff.render.label_pass import LabelViews
    from chocaff.scene.environment import EnvironmentCache

#: Suns giving less than this share of the plane's light cast no plane shadow worth drawing.
MIN_SHADOW_STRENGTH = 0.02


class RasterBackend:
    """One pyrender renderer per process, with the caches of the frames' surfaces and support masks."""

    name = "raster"

    def __init__(self, intrinsics: "Intrinsics", environments: "EnvironmentCache", *, platform: str = "auto") -> None:
        from chocaff.scene.materials import SurfaceCache
        from renderers.rgb_renderer import RgbRenderer

        self.intrinsics = intrinsics
        self.environments = environments
        self.renderer = RgbRenderer(intrinsics, platform=platform)
        self.surfaces = SurfaceCache()
        self._support: dict[str, np.ndarray] = {}
        self._hulls: dict[str, np.ndarray] = {}

    def close(self) -> None:
        self.renderer.close()

    def items(self, meshes: Sequence[FrameMesh]) -> list:
        from chocaff.scene.materials import rgb_item

        return [rgb_item(m.key, m.mesh, m.camera_from_mesh, m.material, skin_tone=m.skin_tone,
                         appearance=None if m.appearance is None else m.appearance.arrays(), cache=self.surfaces)
                for m in meshes]

    def lighting(self, frame: FrameDescription):
        """The frame's light as the rasteriser takes it: the flat Lighting, or the environment's Ibl."""
        from renderers.types import Lighting

        if isinstance(frame.light, Lighting):
            return frame.light
        ibl = self.environments.ibl(frame.light, frame.light_photo)
        if not frame.shadows:
            from dataclasses import replace

            ibl = replace(ibl, lights=tuple(replace(l, shadows=False) for l in ibl.lights))
        return ibl

    def layers(self, frame: FrameDescription, views: "LabelViews") -> Layers:
        from chocaff.scene.composite import contact_shadow, glass_refraction
        from renderers.types import Lighting

        items = self.items(frame.meshes)
        lighting = self.lighting(frame)
        rgba = self.renderer.render(items, lighting, regions=views.instance, shadow_focus=_focus(items, frame))
        photo = frame.photo
        plane_shadow = None
        flat = isinstance(lighting, Lighting)
        if frame.shadows and not flat and frame.background.plane_from_json:
            photo, plane_shadow = self._plane_shadow(frame, items, lighting, photo, views)
        if flat and frame.contact_shadow is not None and frame.footprint_uv is not None:
            # the flat light has no environment to occlude: the footprint's soft shadow stands in for it
            photo = contact_shadow(photo, frame.footprint_uv, strength=frame.contact_shadow)
        if frame.has_glass and flat:  # the flat path's stand-in: a magnifier with a dark rim
            photo = glass_refraction(photo, views.instance == 1)
        elif frame.has_glass:  # the photo traced through the glass's walls and base (Snell), then the layer over it
            from chocaff.scene.glass import refract_photo

            obj = frame.object_mesh
            photo = refract_photo(photo, views.instance == 1,
                                  obj.mesh.copy().apply_transform(obj.camera_from_mesh), self.intrinsics)
        return Layers(rgba, photo, {"plane_shadow": plane_shadow, "renderer": {"backend": "raster"}})

    def _support_mask(self, frame: FrameDescription) -> np.ndarray:
        from chocaff.scene.shadows import Plane, support_mask

        bg = frame.background
        got = self._support.get(bg.name)
        if got is None:
            plane = Plane.support(bg.camera_height_m, bg.camera_pitch_deg)
            got = self._support[bg.name] = support_mask(self.intrinsics, plane, bg.support_rows)
        return got

    def _plane_shadow(self, frame: FrameDescription, items, ibl, photo: np.ndarray, views: "LabelViews"):
        """The frame's meshes' shadows on the photo's support surface, as a shadow catcher darkens it: the sun's
        shadow (a light view through the meshes, its penumbra from the sun's size) and the environment's light the
        meshes hide from the plane round them (`chocaff.scene.shadows.plane_occlusion`: the contact shadow of a
        standing object, the soft shade of a hand held near the table). The held object with its arm, and the
        clutter, each cast theirs from their own light view and height, so switching the clutter off leaves the
        held object's shadow as it was. Only where the plane shows: the support rows, and on a virtual plane the
        table painted there (`frame.support_cover`)."""
        from chocaff.scene.composite import shadow_catcher
        from chocaff.scene.shadows import Plane, light_shares, plane_occlusion

        bg = frame.background
        plane = Plane.support(bg.camera_height_m, bg.camera_pitch_deg)
        strength, env_share, travel = light_shares(ibl, plane)
        region = self._support_mask(frame)
        if frame.support_cover is not None:
            region = region & (frame.support_cover > 0)
        held = [i for i, m in zip(items, frame.meshes) if m.role in ("object", "arm")]
        clutter = [i for i, m in zip(items, frame.meshes) if m.role not in ("object", "arm")]
        sun = np.zeros(photo.shape[:2], np.float32)
        blurs = []
        if travel is not None and strength >= MIN_SHADOW_STRENGTH:
            for group in (held, clutter):
                if group:
                    c, blur_px = self._coverage(group, travel, strength, plane, frame, region)
                    sun = 1.0 - (1.0 - sun) * (1.0 - c)
                    blurs.append(blur_px)
        occ = np.zeros(photo.shape[:2], np.float32)
        for group in (held, clutter):  # each group its own light views, as the sun's: clutter moves no other shade
            if group:
                o = plane_occlusion([self._hull_points(i) for i in group], plane, self.intrinsics, region, ibl)
                occ = 1.0 - (1.0 - occ) * (1.0 - o)
        dark = np.clip(strength * sun + env_share * occ, 0.0, 0.95)
        if frame.support_cover is not None:
            dark *= frame.support_cover
        dark[views.instance > 0] = 0.0  # under the meshes themselves the layer covers the photo anyway
        if not dark.any():
            return photo, None
        out = shadow_catcher(photo, dark, 1.0)
        return out, {"strength": round(strength, 6), "environment_share": round(env_share, 6),
                     "blur_px": [round(b, 4) for b in blurs], "pixels": int(np.count_nonzero(sun > 0.5)),
                     "occlusion_max": round(float(occ.max()), 4),
                     "darkened_pixels": int(np.count_nonzero(dark > 0.05))}

    def _hull_points(self, item) -> np.ndarray:
        """The item's convex-hull vertices in the camera frame (cached per mesh key in its own frame)."""
        got = self._hulls.get(item.key)
        if got is None:
            try:
                got = np.asarray(item.mesh.convex_hull.vertices, np.float64)
            except (ValueError, RuntimeError):  # a degenerate mesh (Qhull's error is a RuntimeError): its vertices
                got = np.asarray(item.mesh.vertices, np.float64)
            self._hulls[item.key] = got
        m = np.asarray(item.camera_from_mesh, np.float64)
        return got @ m[:3, :3].T + m[:3, 3]

    def _coverage(self, items, travel: np.ndarray, strength: float, plane, frame: FrameDescription, region):
        """(H, W) shadow coverage of one group of meshes on the plane, and its penumbra in light-view pixels."""
        from chocaff.scene.shadows import light_view, light_view_lookup, shadow_window, sun_half_angle

        pts = np.concatenate([np.asarray(i.mesh.vertices) @ np.asarray(i.camera_from_mesh)[:3, :3].T
                              + np.asarray(i.camera_from_mesh)[:3, 3] for i in items])
        height = float(np.mean(pts @ np.asarray(plane.normal) + plane.offset))
        blur_m = math.tan(sun_half_angle(strength)) * max(height, 0.0)
        window = shadow_window(pts, travel, plane, self.intrinsics, region, pad_m=3.0 * blur_m)
        if not window.any():
            return np.zeros(window.shape, np.float32), 0.0
        view = light_view(_triangles(items), travel)
        blur_px = max(1.0, blur_m / view.texel_m)
        return light_view_lookup(view.mask, view.ndc_from_camera, plane, self.intrinsics, window, blur_px=blur_px), blur_px


def _triangles(items) -> np.ndarray:
    """(T, 3, 3) triangles of the items in the camera frame."""
    out = []
    for i in items:
        m = np.asarray(i.camera_from_mesh, np.float64)
        v = np.asarray(i.mesh.vertices) @ m[:3, :3].T + m[:3, 3]
        out.append(v[np.asarray(i.mesh.faces)])
    return np.concatenate(out)


#: The shadow maps reach this far round the held object and its arm (x their bounding diagonal).
SHADOW_REACH = 1.5


def _focus(items, frame: FrameDescription) -> tuple[np.ndarray, float]:
    """The shadow maps' (centre, scale): the held object and its arm, whatever clutter stands around them."""
    pts = np.concatenate([np.asarray(i.mesh.vertices) @ np.asarray(i.camera_from_mesh)[:3, :3].T
                          + np.asarray(i.camera_from_mesh)[:3, 3]
                          for i, m in zip(items, frame.meshes) if m.role in ("object", "arm")])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    return (lo + hi) / 2.0, float(SHADOW_REACH * np.linalg.norm(hi - lo))
