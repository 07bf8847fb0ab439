"""The lip shape of one frame: the Video Rewrite paper's 4-vector.

``(width, height, inner_height, teeth)``: mouth width (corner to corner), outer lip height, inner
lip height (the opening) and the height of visible teeth, each in reference pixels divided by
:data:`rewrite.face.reference.REFERENCE_IOD`, i.e. in units of the inter-ocular distance. They are
measured on landmarks already mapped to reference space by the frame's M, so head rotation, scale
and small turns do not change them.

The teeth are found in the pose-normalised mouth image: pixels inside the inner lip contour that
are bright and unsaturated compared with the lips around them (teeth are whitish, the lips red,
the mouth cavity and tongue dark or red).
"""

from __future__ import annotations

import cv2
import numpy as np

from rewrite.face.reference import MOUTH_BOX, REFERENCE_IOD

#: Outer lip contour, clockwise on screen from the right mouth corner (image left).
OUTER_LIP = np.array([61, 185, 40, 39, 37, 0, 267, 269, 270, 409, 291,
                      375, 321, 405, 314, 17, 84, 181, 91, 146])
#: Inner lip contour, same order.
INNER_LIP = np.array([78, 191, 80, 81, 82, 13, 312, 311, 310, 415, 308,
                      324, 318, 402, 317, 14, 87, 178, 88, 95])
MOUTH_POINTS = np.unique(np.concatenate([OUTER_LIP, INNER_LIP]))
"""Indices of the 40 mouth landmarks."""

MOUTH_CORNERS = (61, 291)
#: (upper, lower) landmark pairs across the outer lips, left of centre, centre, right of centre.
OUTER_PAIRS = ((37, 84), (0, 17), (267, 314))
#: (upper, lower) pairs across the inner lips.
INNER_PAIRS = ((82, 87), (13, 14), (312, 317))

LIP_NAMES = ("width", "height", "inner_height", "teeth")

TEETH_MAX_CHROMA = 0.6
"""Teeth pixels have at most this fraction of the lips' median chroma ..."""
TEETH_MIN_LIGHTNESS = 0.9
"""... and at least this fraction of their median lightness."""


def lip_geometry(reference_landmarks: np.ndarray) -> np.ndarray:
    """Width, outer height and inner height of the lips, in inter-ocular distances.

    Heights average three vertical chords (centre and either side) so a slightly asymmetric
    mouth, or one misplaced point, counts less. A closed mouth has an inner height near 0.

    Parameters
    ----------
    reference_landmarks : ndarray, shape (..., 468, 2)
        Landmarks in reference pixels.

    Returns
    -------
    ndarray, shape (..., 3)
    """
    p = np.asarray(reference_landmarks, np.float64)

    def chord(pairs: tuple[tuple[int, int], ...]) -> np.ndarray:
        upper = p[..., [a for a, _ in pairs], :]
        lower = p[..., [b for _, b in pairs], :]
        return np.clip(lower[..., 1] - upper[..., 1], 0.0, None).mean(axis=-1)

    width = np.linalg.norm(p[..., MOUTH_CORNERS[1], :] - p[..., MOUTH_CORNERS[0], :], axis=-1)
    return np.stack([width, chord(OUTER_PAIRS), chord(INNER_PAIRS)], axis=-1) / REFERENCE_IOD


def teeth_mask(mouth_bgr: np.ndarray, reference_landmarks: np.ndarray) -> np.ndarray:
    """Boolean mask of visible-teeth pixels in a mouth image.

    Inside the inner lip contour, a pixel is teeth when its colour is much weaker than the lips'
    (CIELAB chroma) and it is about as light as them (the mouth cavity is dark, the tongue and
    gums as red as the lips): the lips of the same frame (the ring between the outer and inner
    contour) set the scale, so lighting, white balance and skin tone need no fixed thresholds.
    """
    offset = np.array(MOUTH_BOX[:2], np.float64)
    inner = np.round((reference_landmarks[INNER_LIP] - offset) * 4).astype(np.int32)
    outer = np.round((reference_landmarks[OUTER_LIP] - offset) * 4).astype(np.int32)
    shape = mouth_bgr.shape[:2]
    opening = np.zeros(shape, np.uint8)
    cv2.fillPoly(opening, [inner], 1, lineType=cv2.LINE_8, shift=2)
    if not opening.any():
        return opening.astype(bool)
    lips = np.zeros(shape, np.uint8)
    cv2.fillPoly(lips, [outer], 1, lineType=cv2.LINE_8, shift=2)
    lips &= 1 - opening
    lab = cv2.cvtColor(mouth_bgr, cv2.COLOR_BGR2LAB).astype(np.float32)
    lightness = lab[..., 0]
    chroma = np.hypot(lab[..., 1] - 128, lab[..., 2] - 128)
    ring = lips.astype(bool)
    if ring.sum() < 8:
        return np.zeros(shape, bool)
    lip_chroma, lip_lightness = np.median(chroma[ring]), np.median(lightness[ring])
    return opening.astype(bool) & (chroma < TEETH_MAX_CHROMA * lip_chroma) & (lightness > TEETH_MIN_LIGHTNESS * lip_lightness)


def teeth_height(mouth_bgr: np.ndarray, reference_landmarks: np.ndarray) -> float:
    """Height of the visible teeth in inter-ocular distances.

    The mean, over the columns of the middle half of the mouth, of the number of teeth pixels in
    the column: the upper and lower teeth together, as seen between the lips.
    """
    mask = teeth_mask(mouth_bgr, reference_landmarks)
    left, right = reference_landmarks[MOUTH_CORNERS[0], 0], reference_landmarks[MOUTH_CORNERS[1], 0]
    quarter = (right - left) / 4
    c0 = int(np.clip(np.floor(left + quarter - MOUTH_BOX[0]), 0, mask.shape[1]))
    c1 = int(np.clip(np.ceil(right - quarter - MOUTH_BOX[0]), c0, mask.shape[1]))
    if c1 <= c0:
        return 0.0
    return float(mask[:, c0:c1].sum(axis=0).mean()) / REFERENCE_IOD
