"""Anti-aliasing of a single-sample framebuffer: the silhouette over the photo and the edges between regions.

Why not multisampling: under Mesa llvmpipe (a CPU rasteriser) 4x MSAA doubles the cost of the RGB pass.
`feather_silhouette` instead replaces, in the one-pixel band on both sides of the coverage edge, the
premultiplied RGBA by an estimate of each edge pixel's true coverage (an alpha ramp of about one pixel:
0.75 inside, 0.25 outside a straight edge), keeping the covered area and taking the colour from the
object's own edge pixels. Labels are unaffected (they come from the exact label renderer). Pure numpy/OpenCV.
"""

from __future__ import annotations

from typing import Sequence

import cv2
import numpy as np


def _edge_band(img: np.ndarray, border: int) -> np.ndarray:
    """Pixels whose 3x3 neighbourhood holds more than one value of `img` (uint8)."""
    kernel = np.ones((3, 3), np.uint8)
    return cv2.dilate(img, kernel, borderType=border) != cv2.erode(img, kernel, borderType=border)


def feather_silhouette(fb: np.ndarray, regions: np.ndarray | None = None,
                       background: Sequence[float] | None = None) -> np.ndarray:
    """(H, W, 4) uint8 single-sample framebuffer -> a copy with anti-aliased edges (pure, deterministic).

    Silhouette (the edge of `alpha > 0`): the staircase is replaced by an estimate of each edge pixel's
    true coverage. The binary coverage is smoothed (Gaussian, sigma 1.5 px), whose 0.5 level line runs
    through the middle of the stairs; the signed distance of a pixel centre to that line, f - 0.5 over
    the gradient's length, gives coverage 0.5 + distance, clamped to [0.5, 1] for covered pixels and
    [0, 0.5] for the others (a sample at the centre says which half the true coverage is in, and thin
    parts do not vanish). Covered pixels keep their colour; uncovered ones take their covered
    neighbours' average (premultiplied 3x3 blur over the blurred coverage).
    Boundaries between the values of the optional (H, W) `regions` image (object/arm ids from the label
    renderer: occlusion edges inside the silhouette, where both sides are opaque) get a 3x3 binomial blur.
    `fb` holds premultiplied colour (drawn over transparent black), or colour drawn over the uniform
    `background` (0..1 RGB), converted to premultiplied in the edge band and back, so that `render_over`
    and compositing `render` agree."""
    a8 = fb[:, :, 3]
    cover = (a8 > 0).view(np.uint8)
    x, y, w, h = cv2.boundingRect(cover)
    out = fb.copy()
    if w == 0 or h == 0:
        return out
    H, W = cover.shape
    x0, y0, x1, y1 = max(x - 4, 0), max(y - 4, 0), min(x + w + 4, W), min(y + h + 4, H)
    m = cover[y0:y1, x0:x1]
    band = _edge_band(m, cv2.BORDER_REPLICATE)
    inner = None
    if regions is not None:
        if regions.shape != cover.shape:
            raise ValueError(f"regions {regions.shape} do not match the framebuffer {fb.shape}")
        inner = _edge_band(np.ascontiguousarray(regions[y0:y1, x0:x1], dtype=np.uint8), cv2.BORDER_REPLICATE)
        inner &= ~band
        inner &= m.astype(bool)
    sel = band if inner is None else band | inner
    ys, xs = np.nonzero(sel)
    if len(ys) == 0:
        return out
    roi8 = fb[y0:y1, x0:x1]
    bg = None
    if background is None:
        near: np.ndarray = cv2.GaussianBlur(roi8, (3, 3), 0, borderType=cv2.BORDER_REPLICATE)[ys, xs].astype(np.float32)
        px = roi8[ys, xs].astype(np.float32)
    else:  # colour over bg -> premultiplied, c - (1 - a) * bg (the reference path; speed does not matter)
        bg = np.asarray(background, np.float32)[:3] * 255.0
        pre = roi8.astype(np.float32)
        pre[:, :, :3] -= (1.0 - pre[:, :, 3:] / 255.0) * bg
        near = cv2.GaussianBlur(pre, (3, 3), 0, borderType=cv2.BORDER_REPLICATE)[ys, xs]
        px = pre[ys, xs]
    mf = m.astype(np.float32)
    f = cv2.GaussianBlur(mf, (0, 0), 1.5, borderType=cv2.BORDER_REPLICATE)
    gx = cv2.Sobel(f, cv2.CV_32F, 1, 0, ksize=3, scale=0.125, borderType=cv2.BORDER_REPLICATE)[ys, xs]
    gy = cv2.Sobel(f, cv2.CV_32F, 0, 1, ksize=3, scale=0.125, borderType=cv2.BORDER_REPLICATE)[ys, xs]
    near_cover = cv2.GaussianBlur(mf, (3, 3), 0, borderType=cv2.BORDER_REPLICATE)[ys, xs]
    covered = m[ys, xs] > 0
    cov = 0.5 + (f[ys, xs] - 0.5) / np.maximum(np.hypot(gx, gy), 1e-3)
    cov = np.where(covered, np.clip(cov, 0.5, 1.0), np.clip(cov, 0.0, 0.5))
    on_band = band[ys, xs]
    res = np.where(covered[:, None], px * cov[:, None], near * (cov / np.maximum(near_cover, 1e-6))[:, None])
    res = np.where(on_band[:, None], res, near)  # off the silhouette band: an inner (region) edge
    if bg is not None:
        res[:, :3] += (1.0 - res[:, 3:] / 255.0) * bg
    out[y0 + ys, x0 + xs] = np.clip(np.rint(res), 0, 255).astype(np.uint8)
    return out


