"""The fixed reference space every frame is normalised to, and the head-pose fit M.

Reference space is a frontal, upright face in a ``REFERENCE_SIZE`` pixel image, the same for every
subject and video, so mouth images and lip shapes from different footage are comparable. It is
MediaPipe's canonical face model (``canonical_face_model.obj`` of the face-geometry module, in cm,
Apache-2.0 like the mesh network) seen from the front, scaled so the distance between the eye
centres is ``REFERENCE_IOD`` pixels, with the model's origin (about the nose tip) at the image
centre. Only the points used here are tabulated below, with the model's values (y up).

Head pose
---------
M (``fit_to_reference``) maps image pixels to reference pixels. It is an **affine** map fitted
to the stable points (:data:`STABLE_POINTS`: eye corners, nose bridge, upper face outline; never
the mouth, jaw or eyebrows, which move when speaking) by iteratively reweighted least squares with
Cauchy weights, so a few badly placed points (hair over the forehead, a hand) do not pull it.

Why affine: a talking head is seen from far enough that perspective is negligible (weak
perspective), and over the upper face an affine map models small nods and turns as foreshortening,
which a similarity cannot; that keeps lip widths comparable when the head turns a little. A
projective map would fit the non-planar points' depth differences with spurious perspective
terms that are poorly determined and blow up when the compositor inverts M to warp mouths back.

Geometry (reference pixels, x right, y down)::

    REFERENCE_SIZE = (256, 256)      eye centres at (96.0, 101.4) and (160.0, 101.4), IOD 64
    MOUTH_BOX      = (40, 136, 216, 248)   x0, y0, x1, y1: nose tip to 2.4 cm below the chin,
                                           1.9 cm beyond the jaw at mouth height
    MOUTH_SIZE     = (176, 112)      mouth images are MOUTH_BOX at 1:1 (width, height)
"""

from __future__ import annotations

import cv2
import numpy as np

from rewrite.face.warp import warp_region

REFERENCE_SIZE = (256, 256)
"""Width and height of the reference image in pixels."""

REFERENCE_IOD = 64.0
"""Distance between the eye centres in reference pixels; lip measures are divided by it."""

MOUTH_BOX = (40, 136, 216, 248)
"""``x0, y0, x1, y1`` of the mouth, chin and jaw region in reference pixels (x1, y1 exclusive)."""

MOUTH_BOX_CORNERS = np.array([[MOUTH_BOX[0], MOUTH_BOX[1]], [MOUTH_BOX[2], MOUTH_BOX[1]],
                              [MOUTH_BOX[2], MOUTH_BOX[3]], [MOUTH_BOX[0], MOUTH_BOX[3]]], np.float64)
"""``float64[4, 2]`` the mouth box's corners (reference pixels): mapped into a frame they give the
region's footprint there (the mouth store's crops, a jump of the face between frames)."""
MOUTH_BOX_CORNERS.setflags(write=False)

MOUTH_SIZE = (MOUTH_BOX[2] - MOUTH_BOX[0], MOUTH_BOX[3] - MOUTH_BOX[1])
"""``(width, height)`` of a mouth image: the box at one reference pixel per image pixel."""

#: Canonical face model coordinates (cm, x to the subject's left = image right, y up) of the
#: points M is fitted to: outer and inner eye corners, nose bridge, forehead and upper outline.
_STABLE_CM = {
    33: (-4.445859, 2.663991), 133: (-1.856432, 2.585245),
    362: (1.856432, 2.585245), 263: (4.445859, 2.663991),
    168: (0.000000, 3.271027), 6: (0.000000, 2.473255), 197: (0.000000, 1.728369),
    195: (0.000000, 1.059413), 5: (0.000000, 0.365669),
    10: (0.000000, 8.261778), 151: (0.000000, 6.545390), 9: (0.000000, 4.885979), 8: (0.000000, 4.019042),
    109: (-1.891399, 8.236377), 67: (-3.523964, 8.005976), 103: (-5.133204, 7.485602),
    54: (-6.279331, 6.615427), 21: (-7.087960, 5.434801), 162: (-7.555811, 4.106811),
    127: (-7.743095, 2.364999), 234: (-7.664182, 0.673132),
    338: (1.891399, 8.236377), 297: (3.523964, 8.005976), 332: (5.133204, 7.485602),
    284: (6.279331, 6.615427), 251: (7.087960, 5.434801), 389: (7.555811, 4.106811),
    356: (7.743095, 2.364999), 454: (7.664182, 0.673132),
}

#: Canonical points MOUTH_BOX must contain: nose base, mouth corners, jaw outline, chin.
_MOUTH_REGION_CM = {
    2: (0.000000, -2.089024), 61: (-2.456206, -4.342621), 291: (2.456206, -4.342621),
    58: (-6.719682, -4.788645), 288: (6.719682, -4.788645), 172: (-5.940524, -6.223629),
    397: (5.940524, -6.223629), 136: (-5.085276, -7.178590), 365: (5.085276, -7.178590),
    152: (0.000000, -9.403378),
}

EYES = ((33, 133), (362, 263))
"""Corner landmarks of the right and left eye; an eye centre is the mean of its corners."""

STABLE_POINTS = np.array(sorted(_STABLE_CM), dtype=np.intp)
"""Landmark indices M is fitted to."""

_IOD_CM = float(np.linalg.norm(np.mean([_STABLE_CM[i] for i in EYES[1]], axis=0)
                               - np.mean([_STABLE_CM[i] for i in EYES[0]], axis=0)))


def canonical_to_reference(points_cm: np.ndarray) -> np.ndarray:
    """Canonical-model (x, y) in cm, y up, to reference pixels (y down)."""
    scale = REFERENCE_IOD / _IOD_CM
    centre = np.array(REFERENCE_SIZE, np.float64) / 2
    return np.asarray(points_cm, np.float64) * np.array([scale, -scale]) + centre


REFERENCE_POINTS = canonical_to_reference(np.array([_STABLE_CM[i] for i in STABLE_POINTS]))
"""Reference-pixel positions of :data:`STABLE_POINTS`, shape (len(STABLE_POINTS), 2)."""

MOUTH_REGION_POINTS = canonical_to_reference(np.array(list(_MOUTH_REGION_CM.values())))
"""Reference positions of the canonical nose base, mouth corners, jaw and chin (inside MOUTH_BOX)."""


def fit_affine(src: np.ndarray, dst: np.ndarray, *, scale: float = 2.0, iterations: int = 6) -> np.ndarray:
    """Robust least-squares affine map from ``src`` (N, 2) to ``dst`` (N, 2), as a 3x3 matrix.

    Iteratively reweighted least squares with Cauchy weights ``1 / (1 + (r / scale)^2)`` for a
    residual ``r`` (in ``dst`` units): points a few ``scale`` off count little, so a few misplaced
    points barely move the fit while well-placed points keep the least-squares precision.
    Deterministic, unlike RANSAC, so an unchanged face gives an unchanged M.
    """
    design = np.ones((len(src), 3))
    design[:, :2] = src
    dst = np.asarray(dst, np.float64)
    weights = np.ones((len(src), 1))
    for _ in range(iterations):
        weighted = design * weights
        _, params = cv2.solve(weighted.T @ design, weighted.T @ dst, flags=cv2.DECOMP_CHOLESKY)  # (3, 2)
        residual = design @ params - dst
        weights = 1.0 / (1.0 + (residual * residual).sum(axis=1, keepdims=True) / scale ** 2)
    matrix = np.eye(3)
    matrix[:2] = params.T
    return matrix


def fit_to_reference(landmarks: np.ndarray) -> np.ndarray:
    """M for one frame: the 3x3 affine map from image pixels to reference pixels.

    Parameters
    ----------
    landmarks : ndarray, shape (468, 2)
        Face mesh landmarks in image pixels.
    """
    return fit_affine(landmarks[STABLE_POINTS], REFERENCE_POINTS)


def apply(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 3x3 homogeneous transform (affine or projective) to points (..., 2)."""
    points = np.asarray(points, np.float64)
    mapped = points @ matrix[:2, :2].T + matrix[:2, 2]
    w = points @ matrix[2, :2] + matrix[2, 2]
    return mapped / w[..., None]


def to_mouth(matrix: np.ndarray) -> np.ndarray:
    """The 3x3 map from image pixels to mouth-image pixels (M followed by the box offset)."""
    shift = np.array([[1.0, 0, -MOUTH_BOX[0]], [0, 1.0, -MOUTH_BOX[1]], [0, 0, 1]])
    return shift @ matrix


def mouth_image(frame_bgr: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """The pose-normalised mouth image, ``MOUTH_SIZE``, of a frame whose M is ``matrix``.

    The compositor puts it back with the inverse: mouth pixel ``(u, v)`` is reference pixel
    ``(u + MOUTH_BOX[0], v + MOUTH_BOX[1])``, and image pixel ``inv(M) @ (x_ref, y_ref, 1)``.
    """
    return warp_region(frame_bgr, to_mouth(matrix)[:2], MOUTH_SIZE)
