"""Anti-aliased affine warps of a frame region (face crops for the mesh, mouth images)."""

from __future__ import annotations

import math

import cv2
import numpy as np

MAX_SHRINK = 1.5
"""A warp that shrinks by more than this first area-averages the source region."""


def warp_region(frame: np.ndarray, affine: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``cv2.warpAffine(frame, affine, size)`` that stays sharp but does not alias when shrinking.

    Bilinear sampling of a region several times larger than the output skips most source
    pixels, so small movements of the face make the output flicker (and the mesh jitter). When
    ``affine`` shrinks by more than :data:`MAX_SHRINK`, the source region the output covers is
    first reduced with ``INTER_AREA`` to about 1.5 times the output resolution; this also makes
    the warp of a crop from a 4K frame cheap.

    Parameters
    ----------
    frame : ndarray, shape (H, W, C)
    affine : ndarray, shape (2, 3)
        Map from frame pixels to output pixels.
    size : (width, height)
        Output size.
    """
    linear = affine[:, :2]
    scale = math.sqrt(abs(np.linalg.det(linear)))
    shrink = 1.0 / (scale * MAX_SHRINK) if scale > 0 else 1.0
    h, w = frame.shape[:2]
    if shrink > 1.0:
        back = cv2.invertAffineTransform(affine)
        corners = np.array([[0, 0], [size[0], 0], [0, size[1]], [size[0], size[1]]], np.float64)
        src = corners @ back[:, :2].T + back[:, 2]
        x0, y0 = (max(0, int(math.floor(v)) - 1) for v in src.min(0))
        x1, y1 = min(w, int(math.ceil(src[:, 0].max())) + 2), min(h, int(math.ceil(src[:, 1].max())) + 2)
        if x1 - x0 >= 2 and y1 - y0 >= 2:
            small_size = (max(1, round((x1 - x0) / shrink)), max(1, round((y1 - y0) / shrink)))
            small = cv2.resize(frame[y0:y1, x0:x1], small_size, interpolation=cv2.INTER_AREA)
            sx, sy = (x1 - x0) / small_size[0], (y1 - y0) / small_size[1]
            # centre of small pixel q lies at frame coordinate x0 + (q + 0.5) * sx - 0.5
            small_to_frame = np.array([[sx, 0, x0 + 0.5 * sx - 0.5], [0, sy, y0 + 0.5 * sy - 0.5], [0, 0, 1]])
            return cv2.warpAffine(small, affine @ small_to_frame, size, flags=cv2.INTER_LINEAR)
    return cv2.warpAffine(frame, affine, size, flags=cv2.INTER_LINEAR)
