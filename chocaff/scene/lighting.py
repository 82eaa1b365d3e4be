"""The flat light of a frame (`--light flat`): a key light, a fill light and an ambient term.

Why it lives in chocaff: a frame's light is drawn once, from the frame's own light stream
(`chocaff.scene.streams`), and every backend translates the same record (the raster renderer draws
`renderers.types.Lighting` as it is, `chocaff.render.cycles` as two sun lamps and a uniform world).
The default light is the environment (`chocaff.scene.environment.draw_environment_lighting`); this
is the path before environments, kept as the benchmarks' baseline.
"""

from __future__ import annotations

import math

import numpy as np

from renderers.types import Lighting, LightSpec

#: Ranges of the flat key/fill/ambient lighting (`draw_flat_lighting`): uniform draws; angles in radians.
FLAT_TEMPERATURE_K = (3000.0, 7500.0)  # warm tungsten to overcast daylight
FLAT_KEY_AZIMUTH = (0.2, 1.1)  # off the view axis, on a random side
FLAT_KEY_ELEVATION = (0.3, 1.1)  # from above
FLAT_FILL_AZIMUTH = (0.3, 1.2)  # on the other side
FLAT_FILL_ELEVATION = (-0.1, 0.6)
FLAT_KEY_INTENSITY = (2.0, 3.6)
FLAT_FILL_RATIO = (0.3, 0.6)  # fill intensity / key intensity
FLAT_AMBIENT = (0.3, 0.5)  # x the light colour


def kelvin_to_rgb(kelvin: float) -> np.ndarray:
    """Approximate colour of a black body (Tanner Helland's fit), normalised to max 1."""
    t = kelvin / 100.0
    r = 255.0 if t <= 66 else 329.698727446 * (t - 60) ** -0.1332047592
    g = 99.4708025861 * math.log(t) - 161.1195681661 if t <= 66 else 288.1221695283 * (t - 60) ** -0.0755148492
    b = 255.0 if t >= 66 else (0.0 if t <= 19 else 138.5177312231 * math.log(t - 10) - 305.0447927307)
    rgb = np.clip(np.array([r, g, b]), 0, 255) / 255.0
    return rgb / rgb.max()


def light_direction(azimuth: float, elevation: float) -> tuple[float, float, float]:
    """Light travelling from a point at (azimuth, elevation) around the camera's view axis towards the scene."""
    src = np.array([math.sin(azimuth) * math.cos(elevation), math.sin(elevation), math.cos(azimuth) * math.cos(elevation)])
    d = -src / np.linalg.norm(src)  # from the source towards the scene (the scene is along -z)
    return (float(d[0]), float(d[1]), float(d[2]))


def draw_flat_lighting(rng: np.random.Generator) -> Lighting:
    """Key light from the upper front (left or right), fill from the other side, one colour temperature."""
    temp = float(rng.uniform(*FLAT_TEMPERATURE_K))
    colour = tuple(float(c) for c in kelvin_to_rgb(temp))
    side = 1.0 if rng.uniform() < 0.5 else -1.0
    key_dir = light_direction(side * rng.uniform(*FLAT_KEY_AZIMUTH), rng.uniform(*FLAT_KEY_ELEVATION))
    fill_dir = light_direction(-side * rng.uniform(*FLAT_FILL_AZIMUTH), rng.uniform(*FLAT_FILL_ELEVATION))
    key_i = float(rng.uniform(*FLAT_KEY_INTENSITY))
    fill_i = float(key_i * rng.uniform(*FLAT_FILL_RATIO))
    ambient = float(rng.uniform(*FLAT_AMBIENT))
    rgb = (colour[0], colour[1], colour[2])
    return Lighting(LightSpec(key_dir, rgb, key_i), LightSpec(fill_dir, rgb, fill_i), ambient, temp)
