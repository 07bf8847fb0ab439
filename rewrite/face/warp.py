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
    first halved (2x2 area averaging, OpenCV's fast path) until the remaining shrink is at most
    that; this also makes a crop from a 4K frame cheap.

    Parameters
    ----------
    frame : ndarray, shape (H, W, C)
    affine : ndarray, shape (2, 3)
        Map from frame pixels to output pixels.
    size : (width, height)
        Output size.
    """
    scale = math.sqrt(abs(np.linalg.det(affine[:, :2])))
    halvings = 0
    while scale * MAX_SHRINK * 2 ** halvings < 1.0:
        halvings += 1
    if halvings == 0:
        return cv2.warpAffine(frame, affine, size, flags=cv2.INTER_LINEAR)
    step = 2 ** halvings
    h, w = frame.shape[:2]
    back = cv2.invertAffineTransform(affine)
    corners = np.array([[0, 0], [size[0], 0], [0, size[1]], [size[0], size[1]]], np.float64)
    src = corners @ back[:, :2].T + back[:, 2]
    x0 = max(0, int(math.floor(src[:, 0].min())) - step)
    y0 = max(0, int(math.floor(src[:, 1].min())) - step)
    x1 = x0 + (min(w, int(math.ceil(src[:, 0].max())) + step) - x0) // step * step
    y1 = y0 + (min(h, int(math.ceil(src[:, 1].max())) + step) - y0) // step * step
    if x1 - x0 < step or y1 - y0 < step:
        return cv2.warpAffine(frame, affine, size, flags=cv2.INTER_LINEAR)
    small = frame[y0:y1, x0:x1]
    for _ in range(halvings):
        small = cv2.resize(small, (small.shape[1] // 2, small.shape[0] // 2), interpolation=cv2.INTER_AREA)
    # the centre of small pixel q lies at frame coordinate x0 + (q + 0.5) * step - 0.5
    small_to_frame = np.array([[step, 0, x0 + 0.5 * step - 0.5], [0, step, y0 + 0.5 * step - 0.5], [0, 0, 1]])
    return cv2.warpAffine(small, affine @ small_to_frame, size, flags=cv2.INTER_LINEAR)
