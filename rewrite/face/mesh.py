"""The 468-point face mesh (MediaPipe's ``face_landmark.tflite``) on a rotation-aligned crop.

The network expects an upright face filling a 192x192 RGB crop (values in [0, 1]) and returns 468
``(x, y, z)`` landmarks in crop pixels plus a face-presence logit. The crop is a square region of
interest (:class:`Roi`) rotated so the eye line is horizontal, as in MediaPipe: from a detection
(its eye keypoints give the rotation) on the first frame, from the previous frame's landmarks
afterwards. Large faces are shrunk with area averaging (:func:`rewrite.face.warp.warp_region`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from rewrite.face.detect import Detection
from rewrite.face.warp import warp_region
from rewrite.resources import model_path

INPUT_SIZE = 192
"""Side of the mesh's square input, in pixels."""

N_LANDMARKS = 468

#: Outer corners of the right and left eye (image left and right on a frontal face).
EYE_OUTER = (33, 263)

ROI_SCALE = 1.5
"""The crop is this many times the face's extent (MediaPipe's setting for this model)."""


@dataclass(frozen=True)
class Roi:
    """A square region of interest: centre ``(x, y)`` in image pixels, side, rotation (radians).

    ``angle`` is the direction of the face's eye line in the image (0 = upright face, positive =
    turned clockwise on screen, since image y points down).
    """

    cx: float
    cy: float
    size: float
    angle: float

    def to_crop(self) -> np.ndarray:
        """The 2x3 affine map from image pixels to crop pixels."""
        s = INPUT_SIZE / self.size
        c, n = math.cos(self.angle), math.sin(self.angle)
        half = INPUT_SIZE / 2
        return np.array([[s * c, s * n, half - s * (c * self.cx + n * self.cy)],
                         [-s * n, s * c, half - s * (-n * self.cx + c * self.cy)]])


def roi_from_points(points: np.ndarray, angle: float, *, scale: float = ROI_SCALE) -> Roi:
    """The square crop around ``points`` (N, 2) in the frame rotated by ``angle``, enlarged by ``scale``."""
    c, n = math.cos(angle), math.sin(angle)
    u = points @ np.array([c, n])
    v = points @ np.array([-n, c])
    mid_u, mid_v = (u.min() + u.max()) / 2, (v.min() + v.max()) / 2
    side = max(u.max() - u.min(), v.max() - v.min()) * scale
    return Roi(mid_u * c - mid_v * n, mid_u * n + mid_v * c, float(side), angle)


def roi_from_detection(face: Detection) -> Roi:
    """Crop for the mesh from a BlazeFace detection (rotation from its two eye keypoints)."""
    right_eye, left_eye = face.keypoints[0], face.keypoints[1]
    angle = math.atan2(left_eye[1] - right_eye[1], left_eye[0] - right_eye[0])
    corners = face.box.reshape(2, 2)
    return roi_from_points(np.array([corners[0], corners[1], [corners[0, 0], corners[1, 1]],
                                     [corners[1, 0], corners[0, 1]]]), angle)


def roi_from_landmarks(landmarks: np.ndarray) -> Roi:
    """Crop for the next frame from this frame's mesh (rotation from the outer eye corners)."""
    a, b = landmarks[EYE_OUTER[0]], landmarks[EYE_OUTER[1]]
    return roi_from_points(landmarks, math.atan2(b[1] - a[1], b[0] - a[0]))


class FaceMesh:
    """The face-landmark network, run by OpenCV's dnn module on one thread."""

    def __init__(self) -> None:
        self.net = cv2.dnn.readNetFromTFLite(str(model_path("mediapipe", "face_landmark.tflite")))
        names = self.net.getUnconnectedOutLayersNames()
        shapes = {}
        self.net.setInput(np.zeros((1, 3, INPUT_SIZE, INPUT_SIZE), np.float32))
        for name, out in zip(names, self.net.forward(names)):
            shapes[name] = out.size
        self._landmarks = next(n for n in names if shapes[n] == N_LANDMARKS * 3)
        self._presence = next(n for n in names if shapes[n] == 1)

    def run(self, frame_bgr: np.ndarray, roi: Roi) -> tuple[np.ndarray, float]:
        """Landmarks of the face in ``roi``.

        Returns
        -------
        landmarks : ndarray, shape (468, 2), float32
            ``(x, y)`` in frame pixels.
        presence : float
            Probability in [0, 1] that the crop holds a face (MediaPipe re-detects below 0.5).
        """
        to_crop = roi.to_crop()
        patch = warp_region(frame_bgr, to_crop, (INPUT_SIZE, INPUT_SIZE))
        self.net.setInput(cv2.dnn.blobFromImage(patch, 1 / 255.0, swapRB=True))
        raw, logit = self.net.forward([self._landmarks, self._presence])
        points = raw.reshape(N_LANDMARKS, 3)[:, :2].astype(np.float64)
        back = cv2.invertAffineTransform(to_crop)
        landmarks = points @ back[:, :2].T + back[:, 2]
        presence = 1.0 / (1.0 + math.exp(-float(np.clip(logit.reshape(-1)[0], -50, 50))))
        return landmarks.astype(np.float32), presence
