"""One output frame: the planned mouths stitched into one background frame.

:func:`composite_frame` is the whole per-frame recipe, over plain arrays, in this order:

1. ``inv(M) @ S`` carries mouth-image pixels (the reference ``MOUTH_BOX``) into the frame; only
   the frame's region of interest (the mouth box's footprint) is read or written.
2. Mask, colour and jaw are worked out in mouth-image pixels, the pose-normalised space where
   consecutive frames line up; the background's region of interest is resampled there.
3. Jaw line: a displacement field bends the mouth so its jaw follows the background's near the
   ears and its own near the chin (:func:`rewrite.composite.warp.jaw_field`).
4. Mask: feathered, mouth + chin + jaw, covering both chins (:func:`rewrite.composite.mask.mouth_mask`).
5. Illumination: a smooth gain field measured on the mask's soft edge and smoothed over time
   (:mod:`rewrite.composite.color`).
6. Each planned mouth's pixels are sampled once, from the stored crop of its source frame, through
   the composed map output pixel -> mouth image -> jaw warp -> cross-fade morph -> source frame ->
   crop, at the output's resolution; cross-faded mouths are blended there, the gain applied, and
   the result alpha-blended into the frame. Pixels without picture (beyond the background frame,
   or read from outside a source crop) are masked out of the paste and of the gain.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from rewrite.composite import color, mask, warp
from rewrite.face.reference import MOUTH_SIZE, to_mouth

_MOUTH_SHAPE = (MOUTH_SIZE[1], MOUTH_SIZE[0])
_MOUTH_GRID = warp.grid_coordinates(np.eye(3), MOUTH_SIZE[0], MOUTH_SIZE[1])  # every mouth-image pixel
_MOUTH_GRID.setflags(write=False)


@dataclass(frozen=True)
class Composite:
    """What :func:`composite_frame` did: the region it touched and its mask there (for debug views)."""

    roi: tuple[int, int, int, int] | None
    alpha: np.ndarray | None  # float32 [roi h, roi w]


@dataclass(frozen=True)
class MouthPixels:
    """One planned mouth of an output frame: its source frame's stored pixels and its weight.

    Attributes
    ----------
    pixels : uint8[h, w, 3]
        The stored mouth crop of the source frame (BGR, the footage's own resolution).
    from_mouth : float[3, 3]
        Affine map from mouth-image pixels into ``pixels`` (``crop <- source frame <- reference``).
    weight : float
        Its share in a cross-fade (the weights of one frame sum to 1).
    morph : float32[h, w, 2] or None
        The cross-fade morph onto the blend's mean landmarks (mouth-image pixels,
        :func:`rewrite.composite.warp.morph_field`), composed into the sampling map; None: none.
    """

    pixels: np.ndarray
    from_mouth: np.ndarray
    weight: float
    morph: np.ndarray | None = None


@dataclass(frozen=True)
class PreparedMouth:
    """The part of one output frame's composite that needs no background pixels: the blend mask
    and the jaw warp in mouth-image pixels, and the mouths sampled there for the illumination match.

    The render makes it ahead of the frame, on its planned mouths' thread
    (:func:`prepare_mouth`), which spares the compositing thread, the render's longest stage,
    that work.

    Attributes
    ----------
    alpha : float32[h, w]
        The mask (:func:`rewrite.composite.mask.mouth_mask`; 0/1 when not feathered). Read only.
    field : float32[h, w, 2] or None
        The jaw warp's displacement (:func:`rewrite.composite.warp.jaw_field`); None: none.
    image : uint8 or float32[h, w, 3], or None
        The mouths at every mouth-image pixel through the jaw warp, bilinearly (what the gain is
        measured on); None without illumination matching.
    covered : float32[h, w] or None
        Where every mouth read picture there (0/1; None: everywhere).
    """

    alpha: np.ndarray
    field: np.ndarray | None
    image: np.ndarray | None
    covered: np.ndarray | None


def prepare_mouth(background_landmarks: np.ndarray, mouths: list[MouthPixels], mouth_landmarks: np.ndarray, *,
                  match_light: bool = True, feathered: bool = True) -> PreparedMouth:
    """The :class:`PreparedMouth` of a frame (arguments as :func:`composite_frame`'s): near the
    ears the jaw follows the background's, near the chin the mouth's own, and the mask covers
    both chins. ``feathered=False``: a hard mask, no jaw warp."""
    field = None
    if feathered:
        jaw = list(mask.JAW_LINE)
        follow = mask.jaw_follow_weights(len(jaw))[:, None]
        target = mouth_landmarks[jaw] + follow * (background_landmarks[jaw] - mouth_landmarks[jaw])
        field = warp.jaw_field(_MOUTH_SHAPE, mouth_landmarks, target, mask.JAW_LINE, mask.MOUTH_ANCHORS,
                               mask.jaw_width(mouth_landmarks))
        landmarks = mouth_landmarks.copy()
        landmarks[jaw] = target
        alpha = mask.mouth_mask(_MOUTH_SHAPE, landmarks, background_landmarks)
    else:
        alpha = (mask.mouth_mask(_MOUTH_SHAPE, mouth_landmarks, background_landmarks) > 0.5).astype(np.float32)
    image, covered = _blend(mouths, warp.displaced(_MOUTH_GRID, field), sharp=False) if match_light else (None, None)
    return PreparedMouth(alpha, field, image, covered)


def mouth_to_image(to_reference: np.ndarray) -> np.ndarray:
    """``inv(M) @ S``: mouth-image pixels -> frame pixels for a frame with transform ``M``."""
    return warp.inverse(to_mouth(to_reference.astype(np.float64)))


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
    # one matrix product per frame (``einsum`` over a render's frames cost ~10x as much: its
    # generic loop, the render's set-up before the first frame)
    mapped = points @ matrix[..., :, :2].swapaxes(-1, -2) + matrix[..., None, :, 2]  # (..., P, 3): x, y, w
    return (mapped[..., :2] / mapped[..., 2:]).astype(np.float32)


def composite_frame(frame: np.ndarray, to_reference: np.ndarray, background_landmarks: np.ndarray,
                    mouths: list[MouthPixels], mouth_landmarks: np.ndarray,
                    smoother: color.GainSmoother | None = None, *, match_light: bool = True,
                    feathered: bool = True, prepared: PreparedMouth | None = None) -> Composite:
    """Stitch the planned ``mouths`` into ``frame`` in place.

    Parameters
    ----------
    frame : uint8[H, W, 3]
        Background frame (BGR), modified in place.
    to_reference : float[3, 3]
        The frame's (smoothed) transform ``M``, image -> reference.
    background_landmarks : float[468, 2]
        The frame's landmarks in mouth-image pixels (:func:`landmarks_in_mouth`).
    mouths : list of MouthPixels
        The planned mouths (one, or several cross-faded).
    mouth_landmarks : float[468, 2]
        Their (blended) landmarks in mouth-image pixels.
    smoother : GainSmoother, optional
        Temporal smoothing of the illumination gain (one per output sequence).
    match_light, feathered : bool
        Switch off illumination matching / the soft edge and jaw warp (the naive paste the
        benchmark compares against).
    prepared : PreparedMouth, optional
        :func:`prepare_mouth` of the same arguments, when the caller made it beforehand (the
        render does, on another thread); by default it is made here.

    Returns
    -------
    Composite
        The region of interest written (``None`` if the mouth box lies outside the frame).

    Notes
    -----
    The mask is 0 wherever there is no picture: mouth-image pixels beyond the background frame
    (:func:`rewrite.composite.warp.frame_coverage`), and output pixels whose composed map (jaw warp
    and morph included) reads a source crop outside itself (:func:`rewrite.composite.warp.inside`),
    for the paste as for the illumination match.
    """
    to_image = mouth_to_image(to_reference)
    roi = warp.region_of_interest(to_image, MOUTH_SIZE, frame.shape[:2])
    if roi is None:
        return Composite(None, None)
    to_roi = warp.to_roi(to_image, roi)
    region = frame[roi[1]:roi[3], roi[0]:roi[2]]

    if prepared is None:
        prepared = prepare_mouth(background_landmarks, mouths, mouth_landmarks, match_light=match_light,
                                 feathered=feathered)
    field, alpha = prepared.field, prepared.alpha
    # mouth-image pixels beyond the background frame: nothing to paste onto, nothing to match light on
    in_frame = warp.frame_coverage(to_reference, (frame.shape[1], frame.shape[0]), MOUTH_SIZE)
    if in_frame is not None:
        alpha = alpha * in_frame

    background = warp.warp_from(region, to_roi, MOUTH_SIZE) if match_light else None
    alpha_roi = warp.warp_into(alpha, to_roi, roi)
    # only where the mask is non-zero is anything sampled: the mouth box's corners lie outside it
    x, y, w, h = cv2.boundingRect((alpha_roi > 0).astype(np.uint8))
    if w == 0:
        return Composite(None, None)
    roi = (roi[0] + x, roi[1] + y, roi[0] + x + w, roi[1] + y + h)
    to_roi = warp.to_roi(to_image, roi)
    alpha_roi = np.ascontiguousarray(alpha_roi[y:y + h, x:x + w])
    region = frame[roi[1]:roi[3], roi[0]:roi[2]]

    shift = None if field is None else warp.smooth_into(field, to_roi, roi)
    pasted, covered = _blend(mouths, warp.displaced(warp.mouth_coordinates(to_roi, roi), shift))
    if covered is not None:
        alpha_roi = alpha_roi * covered
    if background is not None:
        covered = prepared.covered
        gain = color.coarse_gain_field(prepared.image, background, alpha if covered is None else alpha * covered)
        if smoother is not None:
            gain = smoother(gain)
        gain = warp.smooth_into(color.full_size(gain, alpha.shape), to_roi, roi)
        pasted = cv2.multiply(pasted, gain, dtype=cv2.CV_8U)  # rounded and saturated to 8 bits
    elif pasted.dtype != np.uint8:
        pasted = np.clip(pasted + 0.5, 0, 255).astype(np.uint8)

    region[:] = cv2.blendLinear(pasted, region, alpha_roi, 1.0 - alpha_roi)
    return Composite(roi, alpha_roi)


def _blend(mouths: list[MouthPixels], points: np.ndarray, *,
           sharp: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """The planned mouths sampled at mouth-image points ``float32[h, w, 2]`` and cross-faded by their
    weights (uint8 for a single mouth, float32 for a blend), and where every one of them read
    picture (``float32`` 0/1, None: everywhere)."""
    out: np.ndarray | None = None
    covered = None
    for mouth in mouths:
        crop = warp.crop_points(mouth.from_mouth, points, mouth.morph)
        sampled = warp.sample(mouth.pixels, crop, sharp=sharp)
        if len(mouths) == 1:
            out = sampled
        elif out is None:
            out = cv2.addWeighted(sampled, mouth.weight, sampled, 0.0, 0.0, dtype=cv2.CV_32F)
        else:
            out = cv2.addWeighted(out, 1.0, sampled, mouth.weight, 0.0, dtype=cv2.CV_32F)
        ok = warp.inside(crop, mouth.pixels.shape)
        if ok is not None:
            covered = ok if covered is None else cv2.bitwise_and(covered, ok)
    return out, None if covered is None else covered.astype(np.float32) / 255
