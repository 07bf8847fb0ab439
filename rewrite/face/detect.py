"""BlazeFace short-range face detection (MediaPipe's ``face_detection_short_range.tflite``).

The network sees a 128x128 RGB image in [-1, 1] and predicts, for each of 896 fixed anchors, a box
(centre offset and size) with six keypoints and one score logit. Decoding follows MediaPipe's
``SsdAnchorsCalculator`` / ``TensorsToDetectionsCalculator`` settings for this model (4 layers,
strides 8, 16, 16, 16, two anchors per cell per layer, fixed anchor size, coordinates scaled by 128),
then overlapping boxes are merged by weighted non-maximum suppression, as MediaPipe does, which is
steadier than keeping only the best box.

The short-range model is trained for faces that fill a good part of its input (roughly 20 % to 80 %
of the image width). :meth:`FaceDetector.detect` therefore looks at the whole frame first and, when
nothing is found, at overlapping square tiles, so a small face in a large frame is still found.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from rewrite.resources import model_path

INPUT_SIZE = 128
"""Side of the detector's square input, in pixels."""

#: Keypoint order of a :class:`Detection` (the subject's right eye appears on the image's left).
KEYPOINTS = ("right_eye", "left_eye", "nose_tip", "mouth_centre", "right_ear", "left_ear")

_STRIDES = (8, 16, 16, 16)
_SCORE_CLIP = 100.0


@dataclass(frozen=True)
class Detection:
    """One detected face in image pixels.

    Attributes
    ----------
    box : ndarray, shape (4,)
        ``x0, y0, x1, y1``.
    keypoints : ndarray, shape (6, 2)
        ``(x, y)`` of the points named in :data:`KEYPOINTS`.
    score : float
        Detection confidence in [0, 1].
    """

    box: np.ndarray
    keypoints: np.ndarray
    score: float

    @property
    def centre(self) -> np.ndarray:
        return np.array([(self.box[0] + self.box[2]) / 2, (self.box[1] + self.box[3]) / 2])

    @property
    def area(self) -> float:
        return float(max(0.0, self.box[2] - self.box[0]) * max(0.0, self.box[3] - self.box[1]))


@lru_cache(maxsize=1)
def anchors() -> np.ndarray:
    """The 896 anchor centres ``(x, y)`` in [0, 1] of the short-range model, in output order.

    Layers with the same stride share one feature map, so stride 8 gives a 16x16 grid with 2
    anchors per cell and the three stride-16 layers an 8x8 grid with 6 anchors per cell.
    """
    centres = []
    layer = 0
    while layer < len(_STRIDES):
        stride = _STRIDES[layer]
        per_cell = 0
        while layer < len(_STRIDES) and _STRIDES[layer] == stride:
            per_cell += 2
            layer += 1
        cells = INPUT_SIZE // stride
        ys, xs = np.mgrid[0:cells, 0:cells]
        grid = np.stack([(xs + 0.5) / cells, (ys + 0.5) / cells], axis=-1).reshape(-1, 1, 2)
        centres.append(np.repeat(grid, per_cell, axis=1).reshape(-1, 2))
    return np.concatenate(centres).astype(np.float32)


def decode(regressors: np.ndarray, logits: np.ndarray, *,
           min_score: float = 0.5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Turn raw network outputs into boxes, keypoints and scores in input-normalised [0, 1] units.

    Parameters
    ----------
    regressors : ndarray, shape (896, 16)
        Per anchor: centre offset x, y, width, height, then six keypoint offsets (x, y), in
        input pixels relative to the anchor centre.
    logits : ndarray, shape (896,)
        Per-anchor score logits.
    min_score : float
        Keep anchors whose sigmoid score is at least this.

    Returns
    -------
    boxes : ndarray, shape (K, 4)
        ``x0, y0, x1, y1``.
    keypoints : ndarray, shape (K, 6, 2)
    scores : ndarray, shape (K,)
    """
    scores = 1.0 / (1.0 + np.exp(-np.clip(logits.astype(np.float64), -_SCORE_CLIP, _SCORE_CLIP)))
    keep = np.flatnonzero(scores >= min_score)
    raw = regressors[keep] / INPUT_SIZE
    centre = anchors()[keep]
    mid = raw[:, 0:2] + centre
    half = raw[:, 2:4] / 2
    boxes = np.concatenate([mid - half, mid + half], axis=1)
    keypoints = raw[:, 4:16].reshape(-1, 6, 2) + centre[:, None, :]
    return boxes, keypoints, scores[keep]


def box_iou(box: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Intersection over union of one ``x0, y0, x1, y1`` box with each row of ``boxes``."""
    lo = np.maximum(box[:2], boxes[:, :2])
    hi = np.minimum(box[2:], boxes[:, 2:])
    inter = np.prod(np.clip(hi - lo, 0, None), axis=1)
    area = np.prod(box[2:] - box[:2])
    areas = np.prod(boxes[:, 2:] - boxes[:, :2], axis=1)
    return inter / np.maximum(area + areas - inter, 1e-12)


def weighted_nms(boxes: np.ndarray, keypoints: np.ndarray, scores: np.ndarray, *,
                 iou_threshold: float = 0.3) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Merge overlapping detections, averaging each cluster's boxes and keypoints by score.

    The best-scoring remaining detection seeds a cluster of everything overlapping it by more than
    ``iou_threshold``; the cluster's score-weighted mean is one face. Averaging the many anchors
    that fire on one face reduces frame-to-frame jitter compared with plain NMS.
    """
    order = np.argsort(-scores)
    boxes, keypoints, scores = boxes[order], keypoints[order], scores[order]
    remaining = np.ones(len(scores), dtype=bool)
    faces = []
    for i in range(len(scores)):
        if not remaining[i]:
            continue
        cluster = remaining & (box_iou(boxes[i], boxes) > iou_threshold)
        cluster[i] = True
        remaining &= ~cluster
        w = scores[cluster][:, None]
        faces.append(((boxes[cluster] * w).sum(0) / w.sum(),
                      (keypoints[cluster] * w[:, :, None]).sum(0) / w.sum(),
                      float(scores[i])))
    return faces


def tiles(width: int, height: int) -> list[tuple[int, int, int]]:
    """Overlapping square tiles ``(x, y, side)`` covering a frame, for finding small faces.

    The side is the frame's shorter side divided by two (at least 128 pixels); neighbouring tiles
    overlap by a third of the side so a face cut by one tile border is whole in the next tile.
    """
    side = max(INPUT_SIZE, min(width, height) // 2)
    if side >= min(width, height):
        return []
    step = side * 2 // 3

    def starts(extent: int) -> list[int]:
        last = extent - side
        return sorted(set(list(range(0, last, step)) + [last]))

    return [(x, y, side) for y in starts(height) for x in starts(width)]


class FaceDetector:
    """BlazeFace short-range, run by OpenCV's dnn module.

    Parameters
    ----------
    min_score : float
        Minimum detection confidence.
    """

    def __init__(self, *, min_score: float = 0.5) -> None:
        self.net = cv2.dnn.readNetFromTFLite(str(model_path("mediapipe", "face_detection_short_range.tflite")))
        self.outputs = self.net.getUnconnectedOutLayersNames()
        self.min_score = min_score

    def _run(self, image_bgr: np.ndarray) -> list[Detection]:
        """Detect on a whole image (letterboxed to a square), results in that image's pixels."""
        h, w = image_bgr.shape[:2]
        side = max(h, w)
        scale = INPUT_SIZE / side
        size = (max(1, round(w * scale)), max(1, round(h * scale)))
        square = np.zeros((INPUT_SIZE, INPUT_SIZE, 3), np.uint8)
        ox, oy = (INPUT_SIZE - size[0]) // 2, (INPUT_SIZE - size[1]) // 2
        square[oy:oy + size[1], ox:ox + size[0]] = cv2.resize(image_bgr, size, interpolation=cv2.INTER_AREA)
        blob = cv2.dnn.blobFromImage(square, 1 / 127.5, mean=(127.5, 127.5, 127.5), swapRB=True)
        self.net.setInput(blob)
        raw = dict(zip(self.outputs, self.net.forward(self.outputs)))
        boxes, keypoints, scores = decode(raw["regressors"][0], raw["classificators"][0, :, 0],
                                          min_score=self.min_score)
        offset = np.array([ox, oy], np.float32)
        faces = []
        for box, points, score in weighted_nms(boxes, keypoints, scores):
            box_px = (box.reshape(2, 2) * INPUT_SIZE - offset) / scale
            faces.append(Detection(box_px.reshape(4), (points * INPUT_SIZE - offset) / scale, score))
        return faces

    def detect(self, frame_bgr: np.ndarray) -> list[Detection]:
        """All faces in a frame, in frame pixels, best first.

        The whole frame is tried first; if it holds no face, overlapping tiles are tried (faces
        found in several tiles are merged), which finds faces down to about a thirteenth of the
        frame's shorter side (54 pixels at 720p, measured).
        """
        faces = self._run(frame_bgr)
        if faces:
            return faces
        h, w = frame_bgr.shape[:2]
        found: list[Detection] = []
        for x, y, side in tiles(w, h):
            for face in self._run(frame_bgr[y:y + side, x:x + side]):
                shift = np.array([x, y], np.float32)
                found.append(Detection(face.box + np.tile(shift, 2), face.keypoints + shift, face.score))
        if not found:
            return []
        merged = weighted_nms(np.array([f.box for f in found]), np.array([f.keypoints for f in found]),
                              np.array([f.score for f in found]))
        return [Detection(box, points, score) for box, points, score in merged]
