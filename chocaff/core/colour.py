"""sRGB <-> linear light (IEC 61966-2-1), the one place for the transfer function.

Why it matters: lighting, compositing and shadows multiply light, which is only right in linear
values; photos and PNGs are sRGB-encoded. Every stage converts through here.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

#: Rec. 709 / sRGB luminance weights of linear RGB.
LUMA = np.array([0.2126, 0.7152, 0.0722])


def srgb_to_linear(x: ArrayLike, dtype: type = np.float32) -> np.ndarray:
    """IEC 61966-2-1 decoding of 0..1 values (float32 by default; float64 where colours are computed exactly)."""
    x = np.asarray(x, dtype)
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4).astype(dtype)


def linear_to_srgb(x: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 encoding, clipped to 0..1 (float32)."""
    x = np.clip(np.asarray(x, np.float32), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055).astype(np.float32)
