"""The lip shape of one frame: the Video Rewrite paper's 4-vector.

``(width, height, inner_height, teeth)``: mouth width (corner to corner), outer lip height, inner
lip height (the opening) and the height of visible teeth, each in reference pixels divided by
:data:`rewrite.face.reference.REFERENCE_IOD`, i.e. in units of the inter-ocular distance. They are
measured on landmarks already mapped to reference space by the frame's M, so head rotation, scale
and small turns do not change them.

The teeth are found in the pose-normalised mouth image: pixels inside the inner lip contour that
are as light as the lips around them but far less red (teeth are whitish or yellowish, the lips
red, the mouth cavity dark, the tongue red).
"""

from __future__ import annotations

from dataclasses import dataclass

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

TEETH_MAX_REDNESS = 0.5
"""Teeth pixels have at most this fraction of the lips' mean redness (CIELAB a*) ..."""
TEETH_MIN_LIGHTNESS = 0.9
"""... and at least this fraction of their mean lightness."""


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


@dataclass(frozen=True)
class MouthPixels:
    """The lips' neighbourhood in a mouth image, in CIELAB, with the regions the measures use.

    All arrays cover the bounding box of the outer lip contour (plus a margin), not the whole
    mouth image: ``lab`` float32 (h, w, 3); boolean ``opening`` (inside the inner contour),
    ``lips`` (between the contours) and ``skin`` (a band just outside the outer contour);
    ``origin`` is the box's top-left corner in mouth-image pixels.
    """

    lab: np.ndarray
    opening: np.ndarray
    lips: np.ndarray
    skin: np.ndarray
    origin: tuple[int, int]


_SKIN_BAND = 5
"""Width in reference pixels of the skin band around the lips (outside a 2-pixel gap)."""


def mouth_pixels(mouth_bgr: np.ndarray, reference_landmarks: np.ndarray) -> MouthPixels | None:
    """Cut out and label the lips' neighbourhood of a mouth image; None if the lips are off it."""
    height, width = mouth_bgr.shape[:2]
    offset = np.array(MOUTH_BOX[:2], np.float64)
    outer = reference_landmarks[OUTER_LIP] - offset
    margin = _SKIN_BAND + 3
    x0, y0 = np.clip(np.floor(outer.min(0)).astype(int) - margin, 0, None)
    x1, y1 = np.minimum(np.ceil(outer.max(0)).astype(int) + margin + 1, (width, height))
    if x1 - x0 < 2 * margin or y1 - y0 < 2 * margin:
        return None
    corner = offset + (x0, y0)
    shape = (y1 - y0, x1 - x0)

    def filled(contour: np.ndarray) -> np.ndarray:
        mask = np.zeros(shape, np.uint8)
        cv2.fillPoly(mask, [np.round((contour - corner) * 4).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=2)
        return mask

    opening, outer_mask = filled(reference_landmarks[INNER_LIP]), filled(reference_landmarks[OUTER_LIP])
    near = cv2.dilate(outer_mask, np.ones((5, 5), np.uint8))
    around = cv2.dilate(outer_mask, np.ones((2 * _SKIN_BAND + 5,) * 2, np.uint8))
    lab = cv2.cvtColor(np.ascontiguousarray(mouth_bgr[y0:y1, x0:x1]), cv2.COLOR_BGR2LAB).astype(np.float32)
    return MouthPixels(lab=lab, opening=opening.astype(bool), lips=(outer_mask & ~opening).astype(bool),
                       skin=(around & ~near).astype(bool), origin=(int(x0), int(y0)))


def teeth_mask(pixels: MouthPixels) -> np.ndarray:
    """Boolean mask of visible-teeth pixels (over ``pixels``' box).

    Inside the inner lip contour, a pixel is teeth when it is far less red than the lips (CIELAB
    a*, at most :data:`TEETH_MAX_REDNESS` of the lips' mean) and about as light as them (at least
    :data:`TEETH_MIN_LIGHTNESS`): the mouth cavity is dark, the tongue and gums as red as the
    lips. Redness rather than chroma, because teeth are often yellowish (as much b* as the lips).
    The lips of the same frame set the scale, so lighting and skin tone need no fixed thresholds.
    """
    if not pixels.opening.any() or pixels.lips.sum() < 8:
        return np.zeros(pixels.opening.shape, bool)
    lightness = pixels.lab[..., 0]
    redness = pixels.lab[..., 1] - 128
    lips = pixels.lips.view(np.uint8)
    lip_redness, lip_lightness = cv2.mean(redness, lips)[0], cv2.mean(lightness, lips)[0]
    return (pixels.opening & (redness < TEETH_MAX_REDNESS * lip_redness)
            & (lightness > TEETH_MIN_LIGHTNESS * lip_lightness))


def teeth_height(pixels: MouthPixels, reference_landmarks: np.ndarray) -> float:
    """Height of the visible teeth in inter-ocular distances.

    The mean, over the columns of the middle half of the mouth, of the number of teeth pixels in
    the column: the upper and lower teeth together, as seen between the lips.
    """
    mask = teeth_mask(pixels)
    left, right = reference_landmarks[MOUTH_CORNERS[0], 0], reference_landmarks[MOUTH_CORNERS[1], 0]
    quarter = (right - left) / 4
    first = MOUTH_BOX[0] + pixels.origin[0]
    c0 = int(np.clip(np.floor(left + quarter - first), 0, mask.shape[1]))
    c1 = int(np.clip(np.ceil(right - quarter - first), c0, mask.shape[1]))
    if c1 <= c0:
        return 0.0
    return float(mask[:, c0:c1].sum(axis=0).mean()) / REFERENCE_IOD


def lip_contrast(pixels: MouthPixels) -> float:
    """CIELAB distance between the mean colour of the lips and of the skin around them.

    Lips differ from the skin next to them in colour or lightness on every face; a hand, a
    microphone or a cup in front of the mouth makes the two regions alike, so a contrast far
    below the video's usual value means the mouth is hidden (the mesh then still draws lips,
    guessed from the rest of the face).
    """
    if pixels.lips.sum() < 8 or pixels.skin.sum() < 8:
        return 0.0
    lips = np.array(cv2.mean(pixels.lab, pixels.lips.view(np.uint8))[:3])
    skin = np.array(cv2.mean(pixels.lab, pixels.skin.view(np.uint8))[:3])
    return float(np.linalg.norm(lips - skin))


def mouth_appearance(mouth_bgr: np.ndarray, reference_landmarks: np.ndarray) -> tuple[float, float]:
    """``(teeth_height, lip_contrast)`` of a mouth image whose landmarks are in reference pixels."""
    pixels = mouth_pixels(mouth_bgr, reference_landmarks)
    if pixels is None:
        return 0.0, 0.0
    return teeth_height(pixels, reference_landmarks), lip_contrast(pixels)
