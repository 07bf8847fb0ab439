"""The feathered mask through which the new mouth, chin and jaw are blended into the background.

All geometry here is in *mouth-image pixels*: the pose-normalised mouth images (a fixed box of the
reference face, see :mod:`rewrite.face`), where up is always up and the face always has the same
size, so one set of proportions fits every frame and every video.

The mask is the lower face below the nose, bounded by the jaw line. Along the jaw it follows the
Video Rewrite rule: near the ears the jaw line is the background's (the mask fades out there and the
mouth image is warped onto the background's jaw, see :func:`rewrite.composite.warp.jaw_field`); near the
chin it is the mouth image's own (the chin moves with the mouth), so there the mask reaches a margin
beyond the chin, and it is the union of the mouth image's and the background's jaw regions so that a
lower background chin is covered too.
"""

from __future__ import annotations

from functools import cache

import cv2
import numpy as np

# MediaPipe face-mesh indices of the jaw line, from the subject's right ear-side cheek over the chin
# (152) to the left; all on the face oval.
JAW_LINE = (93, 132, 58, 172, 136, 150, 149, 176, 148, 152, 377, 400, 378, 379, 365, 397, 288, 361, 323)
CHIN = 152
SUBNASALE = 2  # where the nose meets the upper lip
UPPER_LIP_TOP = 0
# The upper lip's outer contour (corner to corner over the Cupid's bow): the mask must be fully
# opaque from above all of it, for both mouths.
UPPER_LIP = (61, 185, 40, 39, 37, 0, 267, 269, 270, 409, 291)
LIP_CLEARANCE = 1.5  # mouth-image pixels above the highest upper-lip point where the mask is full
# Mouth landmarks that the jaw warp must leave where they are (lip centres and corners).
MOUTH_ANCHORS = (0, 13, 14, 17, 61, 291)

# The same as index arrays: fancy indexing with a tuple would convert it on every call.
_JAW_INDEX, _ANCHOR_INDEX, _UPPER_LIP_INDEX = (np.array(points) for points in (JAW_LINE, MOUTH_ANCHORS, UPPER_LIP))

# Mask proportions, as fractions of the jaw width (distance between the jaw line's two ends).
CHIN_MARGIN = 0.22   # how far beyond the chin the mask reaches: more than FEATHER, so the chin is fully inside
FEATHER = 0.12       # width of the soft edge
# Fraction of the way from the chin to the ears beyond which the jaw line is the background's.
CHIN_ZONE = 0.6
# Where the upper edge sits between the nose base (0) and the top of the upper lip (1).
UPPER_EDGE = 0.15


@cache
def jaw_follow_weights(n_points: int = len(JAW_LINE)) -> np.ndarray:
    """``float[n]``: how much each jaw-line point follows the background (1 at the ears, 0 at the chin).

    A smoothstep of the distance along the line from the chin (0 at the chin, 1 from
    :data:`CHIN_ZONE` of the way to the ears on), so the switch from the mouth image's jaw to the
    background's is gradual and has no kink. The sides of the jaw, which barely move in speech
    but differ between clips when the head is turned a little, are the background's; only the
    chin, which drops as the mouth opens, is the mouth image's.
    """
    s = np.abs(np.linspace(-1.0, 1.0, n_points))
    weights = smoothstep((s - 0.1) / (CHIN_ZONE - 0.1)).astype(np.float32)
    weights.setflags(write=False)  # cached: one array for every frame
    return weights


def jaw_width(landmarks: np.ndarray) -> float:
    """Distance between the two ends of the jaw line: the unit of the mask's proportions."""
    return float(np.linalg.norm(landmarks[JAW_LINE[0]] - landmarks[JAW_LINE[-1]]))


def jaw_region(landmarks: np.ndarray) -> np.ndarray:
    """Polygon ``float32[P, 2]`` of the lower face: the jaw line pushed out beyond the chin, closed.

    Each jaw point moves away from the mouth centre by :data:`CHIN_MARGIN` of the jaw width times
    ``1 - follow weight``: not at all at the ears, fully at the chin.
    """
    jaw = landmarks[_JAW_INDEX].astype(np.float32)
    centre = landmarks[_ANCHOR_INDEX].mean(axis=0)
    outward = jaw - centre
    outward /= np.maximum(np.linalg.norm(outward, axis=1, keepdims=True), 1e-6)
    margin = CHIN_MARGIN * jaw_width(landmarks) * (1.0 - jaw_follow_weights(len(JAW_LINE)))
    return jaw + outward * margin[:, None]


def upper_edge(landmarks: np.ndarray) -> float:
    """Row (mouth-image y) of the mask's upper edge: just below the nose."""
    nose, lip = landmarks[SUBNASALE, 1], landmarks[UPPER_LIP_TOP, 1]
    return float(nose + UPPER_EDGE * (lip - nose))


def smoothstep(x: np.ndarray) -> np.ndarray:
    """0 below 0, 1 above 1, and the C1-smooth cubic in between."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def feathered_mask(shape: tuple[int, int], polygons: list[np.ndarray], top: float, feather: float,
                   full_from: float) -> np.ndarray:
    """Soft mask ``float32[H, W]`` in [0, 1]: the union of ``polygons`` below row ``top``.

    The edge ramps from 0 on the boundary to 1 at ``feather`` pixels inside (a smoothstep of the
    distance to the boundary), so the seam has no visible edge. The mouth image's own border counts
    as boundary too: outside the image there is nothing to paste. The upper edge has its own,
    vertical ramp, from 0 at row ``top`` to 1 at row ``full_from`` (the upper lips): between the
    nose and the lips there is less room than the feather, and a feather reaching into the lips
    let the background's own upper lip show through beside the pasted one (a double upper lip).

    Parameters
    ----------
    shape : (H, W)
        Mouth-image size.
    polygons : list of float[P, 2]
        Regions in mouth-image pixels (x, y).
    top : float
        Upper edge row.
    feather : float
        Soft-edge width in pixels.
    """
    height, width = shape
    hard = np.zeros((height + 2, width + 2), np.uint8)  # one-pixel frame = boundary at the image border
    for polygon in polygons:
        cv2.fillPoly(hard[1:-1, 1:-1], [np.round(polygon).astype(np.int32)], 1)
    hard[:, 0] = hard[:, -1] = 0
    hard[-1] = 0
    hard[0] = 1  # the top is not a boundary of the distance ramp: it has its own (below)
    distance = cv2.distanceTransform(hard, cv2.DIST_L2, 3)[1:-1, 1:-1]
    vertical = smoothstep((np.arange(height, dtype=np.float32) - top) / max(full_from - top, 1.0))
    # distance >= 0: only the upper clip of the smoothstep is needed; computed in place
    ramp = np.minimum(distance / max(feather, 1.0), np.float32(1.0))
    out = ramp * ramp
    out *= 3.0 - 2.0 * ramp
    # the vertical ramp is 0 above the edge and 1 below the lips: only the rows between are scaled
    out[vertical == 0.0] = 0.0
    between = (vertical > 0.0) & (vertical < 1.0)
    out[between] *= vertical[between, None]
    return out


def mouth_mask(shape: tuple[int, int], mouth_landmarks: np.ndarray,
               background_landmarks: np.ndarray | None) -> np.ndarray:
    """The blend mask of one output frame, ``float32[H, W]`` in mouth-image pixels.

    Parameters
    ----------
    shape : (H, W)
        Mouth-image size.
    mouth_landmarks : float[468, 2]
        Landmarks of the (blended) mouth image, in mouth-image pixels.
    background_landmarks : float[468, 2] or None
        The background frame's landmarks carried into the same mouth-image pixels; its jaw region is
        added so a lower background chin is covered too.
    """
    polygons = [jaw_region(mouth_landmarks)]
    reference = mouth_landmarks
    lips_top = float(mouth_landmarks[_UPPER_LIP_INDEX, 1].min())
    if background_landmarks is not None:
        polygons.append(jaw_region(background_landmarks))
        reference = (mouth_landmarks + background_landmarks) / 2.0
        lips_top = min(lips_top, float(background_landmarks[_UPPER_LIP_INDEX, 1].min()))
    top = upper_edge(reference)
    return feathered_mask(shape, polygons, top, FEATHER * jaw_width(reference), max(lips_top - LIP_CLEARANCE, top + 1.0))
