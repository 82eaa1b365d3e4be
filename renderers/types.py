"""What the renderers accept, as structural types (no import of chocaff).

Any object with these attributes works: chocaff passes its `Intrinsics` and
`LabelledMesh` records, tests may pass their own.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
import trimesh


class Pinhole(Protocol):
    """A pinhole camera in pixels (OpenCV axes): u = fx x/z + cx, v = fy y/z + cy.

    Read-only members, so frozen records (chocaff's `Intrinsics`) match."""

    @property
    def fx(self) -> float: ...
    @property
    def fy(self) -> float: ...
    @property
    def cx(self) -> float: ...
    @property
    def cy(self) -> float: ...
    @property
    def width(self) -> int: ...
    @property
    def height(self) -> int: ...


@runtime_checkable
class LabelledGeometry(Protocol):
    """A triangle mesh with one class id per face (read-only members, so frozen records match)."""

    @property
    def mesh(self) -> trimesh.Trimesh: ...
    @property
    def labels(self) -> np.ndarray: ...


@dataclass(frozen=True, eq=False)
class Surface:
    """A resolved PBR surface (chocaff.scene.materials makes these from a mesh's material): what the raster
    renderer draws and what the Cycles backend maps to a Principled BSDF. Colours are linear RGB."""

    kind: str = "plastic"  # plastic | ceramic | glass | cardboard | metal | skin | ...
    base_colour: tuple[float, float, float] = (0.8, 0.8, 0.8)  # white where `texture` gives the colour
    alpha: float = 1.0
    roughness: float = 0.5
    metallic: float = 0.0
    blend: bool = False  # alpha-blended (glass)
    smooth: bool = True  # smooth shading (merged vertex normals); flat for boxes and textured faces
    texture: np.ndarray | None = None  # (H, W, 3) uint8 sRGB base colour on the mesh's UVs (mesh.visual.uv)
    ior: float = 1.5
    tint: tuple[float, float, float] = (0.8, 0.8, 0.8)  # the material's own base colour (glass keeps its tint)
    normal_texture: np.ndarray | None = None  # (H, W, 3) uint8 tangent-space normal map on the same UVs (scans)
    roughness_texture: np.ndarray | None = None  # (H, W) uint8 linear roughness on the same UVs (scans)


@dataclass(frozen=True)
class LightSpec:
    """A directional light: `direction` is where the light travels (OpenGL camera frame)."""

    direction: tuple[float, float, float]
    colour: tuple[float, float, float]
    intensity: float


@dataclass(frozen=True)
class Lighting:
    """The flat light: key and fill directional lights and an ambient term (x the key's colour)."""

    key: LightSpec
    fill: LightSpec
    ambient: float
    temperature_k: float

    def to_json(self) -> dict:
        return {"temperature_k": self.temperature_k, "ambient": self.ambient,
                "key": {"direction": list(self.key.direction), "intensity": self.key.intensity},
                "fill": {"direction": list(self.fill.direction), "intensity": self.fill.intensity}}
