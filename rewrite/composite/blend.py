"""One output frame: the mouth image stitched into one background frame.

:func:`composite_frame` is the whole per-frame recipe, over plain arrays, in this order:

1. ``inv(M) @ S`` carries mouth-image pixels into the frame; only the frame's region of interest
   (the mouth box's footprint) is read or written.
2. The background's region of interest is resampled into mouth-image pixels, so mask, colour and
   jaw are all worked out in the pose-normalised space where consecutive frames line up.
3. Jaw line: the mouth image is bent so its jaw follows the background's near the ears and its own
   near the chin (:func:`rewrite.composite.warp.jaw_warp`).
4. Mask: feathered, mouth + chin + jaw, covering both chins (:func:`rewrite.composite.mask.mouth_mask`).
5. Illumination: a smooth gain field measured on the mask's soft edge and smoothed over time
   (:mod:`rewrite.composite.color`).
6. The corrected mouth and the mask go back into the frame and are alpha-blended there.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from rewrite.composite import color, mask, warp
from rewrite.face.reference import MOUTH_SIZE, to_mouth


@dataclass(frozen=True)
class Composite:
    """What :func:`composite_frame` did: the region it touched and its mask there (for debug views)."""

    roi: tuple[int, int, int, int] | None
    alpha: np.ndarray | None  # float32 [roi h, roi w]


def mouth_to_image(to_reference: np.ndarray) -> np.ndarray:
    """``inv(M) @ S``: mouth-image pixels -> frame pixels for a frame with transform ``M``."""
    return np.linalg.inv(to_mouth(to_reference.astype(np.float64)))


def landmarks_in_mouth(to_reference: np.ndarray, landmarks: np.ndarray) -> np.ndarray:
    """Landmarks (image pixels) carried into mouth-image pixels: one frame, or a stack of frames.

    Parameters
    ----------
    to_reference : float[..., 3, 3]
        The frames' M (must be invertible: frames with a face).
    landmarks : float[..., P, 2]
    """
    matrix = to_mouth(np.eye(3)) @ np.asarray(to_reference, np.float64)
    points = np.asarray(landmarks, np.float64)
    mapped = np.einsum("...ij,...pj->...pi", matrix[..., :2, :2], points) + matrix[..., None, :2, 2]
    w = np.einsum("...j,...pj->...p", matrix[..., 2, :2], points) + matrix[..., None, 2, 2]
    return (mapped / w[..., None]).astype(np.float32)


def composite_frame(frame: np.ndarray, to_reference: np.ndarray, background_landmarks: np.ndarray,
                    mouth_image: np.ndarray, mouth_landmarks: np.ndarray,
                    smoother: color.GainSmoother | None = None, *, match_light: bool = True,
                    feathered: bool = True, coverage: np.ndarray | None = None) -> Composite:
    """Stitch ``mouth_image`` into ``frame`` in place.

    Parameters
    ----------
    frame : uint8[H, W, 3]
        Background frame (BGR), modified in place.
    to_reference : float[3, 3]
        The frame's (smoothed) transform ``M``, image -> reference.
    background_landmarks : float[468, 2]
        The frame's landmarks in mouth-image pixels (:func:`landmarks_in_mouth`).
    mouth_image : uint8 or float32 [h, w, 3]
        The planned mouth image (mouth-image pixels, BGR).
    mouth_landmarks : float[468, 2]
        Its landmarks in mouth-image pixels.
    smoother : GainSmoother, optional
        Temporal smoothing of the illumination gain (one per output sequence).
    match_light, feathered : bool
        Switch off illumination matching / the soft edge and jaw warp (the naive paste the
        benchmark compares against).
    coverage : float32[h, w], optional
        Where the mouth image and the background both hold picture
        (:func:`rewrite.composite.warp.frame_coverage`); it is bent by the jaw warp with the
        mouth image, and the mask is 0 outside it.

    Returns
    -------
    Composite
        The region of interest written (``None`` if the mouth box lies outside the frame).
    """
    to_image = mouth_to_image(to_reference)
    roi = warp.region_of_interest(to_image, MOUTH_SIZE, frame.shape[:2])
    if roi is None:
        return Composite(None, None)
    to_roi = warp.to_roi(to_image, roi)
    region = frame[roi[1]:roi[3], roi[0]:roi[2]]

    width = mask.jaw_width(mouth_landmarks)
    landmarks = mouth_landmarks
    image = mouth_image
    if feathered:
        jaw = list(mask.JAW_LINE)
        follow = mask.jaw_follow_weights(len(jaw))[:, None]
        target = mouth_landmarks[jaw] + follow * (background_landmarks[jaw] - mouth_landmarks[jaw])
        layers = mouth_image if coverage is None else np.dstack([mouth_image.astype(np.float32), coverage])
        layers = warp.jaw_warp(layers, mouth_landmarks, target, mask.JAW_LINE, mask.MOUTH_ANCHORS, width)
        image = layers if coverage is None else layers[..., :3]
        coverage = coverage if coverage is None else (layers[..., 3] > 0.99).astype(np.float32)
        landmarks = mouth_landmarks.copy()
        landmarks[jaw] = target
        alpha = mask.mouth_mask((MOUTH_SIZE[1], MOUTH_SIZE[0]), landmarks, background_landmarks)
    else:
        soft = mask.mouth_mask((MOUTH_SIZE[1], MOUTH_SIZE[0]), landmarks, background_landmarks)
        alpha = (soft > 0.5).astype(np.float32)
    if coverage is not None:
        alpha = alpha * coverage

    pasted = image
    if match_light:
        background = warp.warp_from(region, to_roi, MOUTH_SIZE)
        gain = color.gain_field(image, background, alpha)
        if smoother is not None:
            gain = smoother(gain)
        pasted = color.apply_gain(image, gain)

    # 8-bit from here: the mouth image is small, the region of interest may be large (HD footage)
    paste_roi = warp.warp_into(np.clip(pasted + 0.5, 0, 255).astype(np.uint8), to_roi, roi, sharp=True)
    alpha_roi = warp.warp_into(alpha, to_roi, roi)
    region[:] = cv2.blendLinear(paste_roi, region, alpha_roi, 1.0 - alpha_roi)
    return Composite(roi, alpha_roi)
