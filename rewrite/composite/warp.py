"""Geometry of the paste: mouth-image pixels <-> background-frame pixels, over time and along the jaw.

A background frame's face track gives ``M`` (image -> reference). Mouth-image pixels are the
reference ``MOUTH_BOX`` at one reference pixel each, so ``S`` (mouth-image pixels -> reference) is
fixed (:func:`rewrite.face.reference.to_mouth`), and ``inv(M) @ S`` carries mouth-image pixels into
the frame. Masks, jaw warp and illumination are worked out in mouth-image pixels; the mouth's own
pixels are sampled once, from the stored crop of the source frame, through the composed map
output pixel -> mouth-image pixel -> jaw warp -> cross-fade morph -> source crop
(:func:`crop_points`, :func:`sample`). Only the frame's
region of interest around the mouth is ever touched, which keeps the per-frame cost nearly
independent of the frame size.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.ndimage import gaussian_filter1d

from rewrite.face import FaceTrack
from rewrite.face.reference import MOUTH_BOX_CORNERS, REFERENCE_IOD, apply, to_mouth

# The jaw warp's radial basis width, in jaw widths: wide enough to bend the whole cheek smoothly,
# narrow enough to leave the lips alone.
_JAW_WARP_SIGMA = 0.18
# The displacement field is computed on a grid this many times coarser than the image (it is smooth).
_FIELD_STEP = 4

TRANSFORM_SMOOTHING_S = 0.04
"""Width (seconds) of the Gaussian that smooths the background's transforms and landmarks over time."""

JUMP_IOD = 0.08
"""Smallest move (inter-ocular distances) of the mouth region between two consecutive background
frames that can be a jump: a cut the shot detector does not see (two takes of one framing joined,
measured 0.10-0.46 on ``bench/wild.py``'s joins; smooth head motion and turns move 0.01-0.2)."""

JUMP_RATIO = 3.0
"""A jump also moves this many times more than the median move of the frames around it (a turn
or a fast nod moves fast over several frames; a cut in one)."""


def smooth_transforms(to_reference: np.ndarray, present: np.ndarray, sigma: float) -> np.ndarray:
    """Temporally smoothed transforms, so the pasted region does not jitter with tracking noise.

    The matrices are normalised (``M[2, 2] = 1``) and filtered element-wise with a zero-phase
    Gaussian of ``sigma`` frames, separately over each run of frames with a face (a face appearing
    or a cut must not be blurred across). Frames without a face keep their matrix.

    Parameters
    ----------
    to_reference : float[N, 3, 3]
    present : bool[N]
    sigma : float
        Gaussian width in frames; 0 returns the input.
    """
    out = to_reference.astype(np.float64).copy()
    out[present] /= out[present, 2:3, 2:3]
    return smooth_runs(out, present, sigma)


def smooth_runs(values: np.ndarray, present: np.ndarray, sigma: float) -> np.ndarray:
    """Zero-phase Gaussian smoothing of ``values[N, ...]`` over time, within each run of ``present``.

    Used for the transforms and for landmark tracks; frames outside the runs are returned as given.
    """
    out = values.astype(np.float64).copy()
    if sigma <= 0:
        return out
    edges = np.flatnonzero(np.diff(np.concatenate([[0], present.astype(np.int8), [0]])))
    for start, stop in zip(edges[::2], edges[1::2]):
        if stop - start > 1:
            out[start:stop] = gaussian_filter1d(out[start:stop], sigma, axis=0, mode="nearest")
    return out


def inverse(matrix: np.ndarray) -> np.ndarray:
    """The inverse of a 3x3 transform (float64), by ``cv2.invert``'s LU: a tenth of
    ``np.linalg.inv``'s per-call cost, of which the render pays several a frame."""
    ok, out = cv2.invert(np.asarray(matrix, np.float64))
    if not ok:
        raise np.linalg.LinAlgError("singular transform")
    return out


def region_of_interest(to_image: np.ndarray, size: tuple[int, int],
                       frame_shape: tuple[int, int]) -> tuple[int, int, int, int] | None:
    """Bounding box ``(x0, y0, x1, y1)`` in the frame of the mouth image carried by ``to_image``.

    ``None`` when the box falls outside the frame (nothing to paste).
    """
    width, height = size
    corners = np.array([[-0.5, -0.5], [width - 0.5, -0.5], [width - 0.5, height - 0.5], [-0.5, height - 0.5]])
    mapped = apply(to_image, corners)
    if not np.all(np.isfinite(mapped)):
        return None
    x0, y0 = np.floor(mapped.min(axis=0)).astype(int) - 1
    x1, y1 = np.ceil(mapped.max(axis=0)).astype(int) + 2
    x0, y0 = max(x0, 0), max(y0, 0)
    x1, y1 = min(x1, frame_shape[1]), min(y1, frame_shape[0])
    if x1 <= x0 or y1 <= y0:
        return None
    return int(x0), int(y0), int(x1), int(y1)


def to_roi(to_image: np.ndarray, roi: tuple[int, int, int, int]) -> np.ndarray:
    """``to_image`` followed by the shift that makes the region of interest's corner the origin."""
    shift = np.array([[1.0, 0.0, -roi[0]], [0.0, 1.0, -roi[1]], [0.0, 0.0, 1.0]])
    return shift @ to_image


def warp_into(image: np.ndarray, to_roi_matrix: np.ndarray, roi: tuple[int, int, int, int]) -> np.ndarray:
    """Resample a mouth-image-space array (the mask) into the region of interest (zero outside), bilinearly."""
    width, height = roi[2] - roi[0], roi[3] - roi[1]
    return cv2.warpPerspective(image, to_roi_matrix, (width, height), flags=cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def mouth_coordinates(to_roi_matrix: np.ndarray, roi: tuple[int, int, int, int]) -> np.ndarray:
    """Mouth-image coordinates ``float32[h, w, 2]`` (x, y) of every pixel of the region of interest."""
    width, height = roi[2] - roi[0], roi[3] - roi[1]
    return grid_coordinates(inverse(to_roi_matrix), width, height)


def grid_coordinates(matrix: np.ndarray, width: int, height: int) -> np.ndarray:
    """Where ``matrix`` (affine) carries each pixel of a ``width`` x ``height`` grid: a ``float32[h, w, 2]``
    map (x, y), the two-channel form ``cv2.remap`` and ``cv2.transform`` take in one array."""
    xs = np.arange(width, dtype=np.float32)
    ys = np.arange(height, dtype=np.float32)[:, None]
    a = matrix.astype(np.float32)
    points = np.empty((height, width, 2), np.float32)
    points[..., 0] = a[0, 0] * xs + (a[0, 1] * ys + a[0, 2])
    points[..., 1] = a[1, 0] * xs + (a[1, 1] * ys + a[1, 2])
    return points


def displaced(points: np.ndarray, shift: np.ndarray | None) -> np.ndarray:
    """The jaw warp's backward map: mouth-image points ``float32[..., 2]`` minus the displacement
    ``shift[..., 2]`` there (:func:`smooth_into` of the field; None: no warp)."""
    return points if shift is None else cv2.subtract(points, shift)


def smooth_into(field: np.ndarray, to_roi_matrix: np.ndarray, roi: tuple[int, int, int, int]) -> np.ndarray:
    """A smooth mouth-image-space array (jaw displacement, illumination gain) at every pixel of the
    region of interest: sampled on a grid :data:`_FIELD_STEP` times coarser and interpolated, which
    is exact enough for fields that vary over many pixels and costs a fraction of a full remap."""
    width, height = roi[2] - roi[0], roi[3] - roi[1]
    columns, rows = -(-width // _FIELD_STEP), -(-height // _FIELD_STEP)
    # coarse sample i sits where cv2.resize puts it: at full-resolution pixel STEP * i + (STEP - 1) / 2
    coarse_to_roi = np.array([[_FIELD_STEP, 0, (_FIELD_STEP - 1) / 2], [0, _FIELD_STEP, (_FIELD_STEP - 1) / 2], [0, 0, 1]])
    points = grid_coordinates(inverse(to_roi_matrix) @ coarse_to_roi, columns, rows)
    coarse = cv2.remap(field, points, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    full = cv2.resize(coarse, (columns * _FIELD_STEP, rows * _FIELD_STEP), interpolation=cv2.INTER_LINEAR)
    return full[:height, :width]


def crop_points(from_mouth: np.ndarray, points: np.ndarray, morph: np.ndarray | None = None) -> np.ndarray:
    """Where mouth-image points ``float32[..., 2]`` (jaw warp already applied: :func:`displaced`)
    sample a stored crop: through the cross-fade morph (:func:`morph_field`, None: none), then the
    affine ``from_mouth`` (mouth-image pixels -> crop pixels). Coordinates only: nothing is
    resampled. OpenCV calls throughout: they run without Python's lock, so the render's threads overlap."""
    if morph is not None:
        points = cv2.subtract(points, cv2.remap(morph, points, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE))
    return cv2.transform(points, from_mouth[:2].astype(np.float32))


def sample(pixels: np.ndarray, points: np.ndarray, *, sharp: bool = True) -> np.ndarray:
    """``pixels`` (a stored mouth crop) at crop points ``float32[h, w, 2]`` (:func:`crop_points`):
    bicubic for the output (the one resampling between the source footage and the output),
    bilinear with ``sharp=False`` (for estimates such as the illumination gain)."""
    return cv2.remap(pixels, points, None, cv2.INTER_CUBIC if sharp else cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)


def inside(points: np.ndarray, shape: tuple[int, ...], margin: float = 1.5) -> np.ndarray | None:
    """``uint8`` mask (255: yes) of the crop points ``float32[h, w, 2]`` at least ``margin`` pixels
    inside a crop of ``shape`` (whose pixels all come from the source frame: a crop never reaches
    beyond it), so the interpolation kernel reads picture only; None when every point is."""
    low = (margin - 0.5, margin - 0.5)
    high = (shape[1] - 0.5 - margin, shape[0] - 0.5 - margin)
    ok = cv2.inRange(points, low, high)
    return None if cv2.countNonZero(ok) == ok.size else ok


def warp_from(frame_roi: np.ndarray, to_roi_matrix: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Resample the frame's region of interest into mouth-image pixels (the inverse of :func:`warp_into`)."""
    return cv2.warpPerspective(frame_roi, to_roi_matrix, size, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                               borderMode=cv2.BORDER_REPLICATE)


def frame_coverage(to_reference: np.ndarray, frame_size: tuple[int, int], size: tuple[int, int],
                   margin: float = 1.5) -> np.ndarray | None:
    """``float32[h, w]``: 1 where a mouth-image pixel lies inside its frame (``margin`` px in), else 0;
    None when every pixel does (the usual case, checked on the four corners: the map is affine).

    A face near the edge of its frame has a mouth box that reaches beyond it; those mouth-image
    pixels hold no picture (the extraction fills them with black), so they must neither be pasted
    nor be compared in the illumination match (black against skin reads as a strong gain: a
    bright chin and light lips).
    """
    width, height = size
    to_image = inverse(to_mouth(np.asarray(to_reference, np.float64)))  # affine, as M is
    u, v = np.arange(width, dtype=np.float32)[None, :], np.arange(height, dtype=np.float32)[:, None]
    ok = None
    for axis, limit in ((0, frame_size[0]), (1, frame_size[1])):
        a, b, c = to_image[axis]
        ends = np.array([c, a * (width - 1) + c, b * (height - 1) + c, a * (width - 1) + b * (height - 1) + c])
        if ends.min() >= margin - 0.5 and ends.max() <= limit - 0.5 - margin:
            continue  # every pixel inside along this axis (checked on the corners: the map is affine)
        coordinate = np.float32(a) * u + np.float32(b) * v + np.float32(c)
        inside = (coordinate >= margin - 0.5) & (coordinate <= limit - 0.5 - margin)
        ok = inside if ok is None else ok & inside
    return None if ok is None else ok.astype(np.float32)


def displacement_field(shape: tuple[int, int], points: np.ndarray, shifts: np.ndarray, sigma: float) -> np.ndarray:
    """Smooth field ``float32[H, W, 2]`` that takes the value ``shifts[i]`` at ``points[i]``.

    Gaussian radial-basis interpolation (solved exactly at the points, lightly regularised), which
    dies away to zero far from every point, so the image is left alone away from the jaw. Computed
    on a coarse grid and upsampled: the field is smooth by construction.
    """
    height, width = shape
    kernel = np.exp(-np.sum((points[:, None] - points[None]) ** 2, axis=-1) / (2 * sigma * sigma))
    # cv2.solve: the same LU solve as np.linalg.solve without its per-call overhead (errstate)
    _, coefficients = cv2.solve(kernel + 1e-3 * np.eye(len(points)), shifts.astype(np.float64), flags=cv2.DECOMP_LU)
    # The Gaussian basis is separable: basis[i, j, k] = ey[i, k] * ex[j, k], so the coarse field
    # is two small matrix products instead of a (rows, columns, points) array.
    # coarse sample i sits where cv2.resize puts it: at full-resolution pixel STEP * i + (STEP - 1) / 2
    gx = np.arange(-(-width // _FIELD_STEP)) * _FIELD_STEP + (_FIELD_STEP - 1) / 2
    gy = np.arange(-(-height // _FIELD_STEP)) * _FIELD_STEP + (_FIELD_STEP - 1) / 2
    ex = np.exp(-((gx[:, None] - points[None, :, 0]) ** 2) / (2 * sigma * sigma))
    ey = np.exp(-((gy[:, None] - points[None, :, 1]) ** 2) / (2 * sigma * sigma))
    coarse = np.stack([ey @ (ex * coefficients[:, d]).T for d in range(2)], axis=-1).astype(np.float32)
    full_size = (coarse.shape[1] * _FIELD_STEP, coarse.shape[0] * _FIELD_STEP)
    full = cv2.resize(coarse, full_size, interpolation=cv2.INTER_LINEAR)
    return full[:height, :width]


def jaw_field(shape: tuple[int, int], landmarks: np.ndarray, target_jaw: np.ndarray, jaw: tuple[int, ...],
              anchors: tuple[int, ...], jaw_width: float) -> np.ndarray | None:
    """The displacement ``float32[H, W, 2]`` (mouth-image pixels) that bends a mouth so its jaw line
    lands on ``target_jaw`` while the lips stay where they are; None when it would move nothing.

    Parameters
    ----------
    shape : (H, W)
        Mouth-image size.
    landmarks : float[468, 2]
        The mouth's landmarks in mouth-image pixels.
    target_jaw : float[len(jaw), 2]
        Where its jaw-line points should end up.
    jaw, anchors : tuple of int
        Landmark indices of the jaw line and of the points to hold still.
    jaw_width : float
        Unit of the basis width.

    Notes
    -----
    Backward mapping (:func:`displaced`): the output at ``p`` samples the mouth at ``p - d(p)``,
    with ``d`` interpolated from the target positions; exact for the small displacements a jaw
    correction needs. It is composed with the other maps, so the jaw warp adds no resampling.
    """
    points = np.concatenate([target_jaw, landmarks[list(anchors)]]).astype(np.float32)
    shifts = np.concatenate([target_jaw - landmarks[list(jaw)], np.zeros((len(anchors), 2))]).astype(np.float32)
    if float(np.abs(shifts).max(initial=0.0)) < 0.05:
        return None
    return displacement_field(shape, points, shifts, _JAW_WARP_SIGMA * jaw_width)


_MORPH_SIGMA = 0.08
"""Radial basis width of the cross-fade morph, in jaw widths: about a lip's height, so each lip
follows its own landmarks."""


def morph_field(shape: tuple[int, int], landmarks: np.ndarray, target: np.ndarray, points: tuple[int, ...],
                jaw_width: float) -> np.ndarray | None:
    """The displacement ``float32[H, W, 2]`` (mouth-image pixels) that carries a mouth's landmarks
    ``points`` onto ``target`` (same indices), smoothly; None when it would move nothing.

    Used before a cross-fade: every blended mouth is first warped onto the blend's mean landmarks,
    so the lips of both line up and the blend is one mouth in between, not two. Backward mapping
    as :func:`jaw_field`; it is composed into the mouth's sampling map (:func:`crop_points`), so
    the morph adds no resampling either.
    """
    index = list(points)
    shifts = (target[index] - landmarks[index]).astype(np.float32)
    if float(np.abs(shifts).max(initial=0.0)) < 0.25:
        return None
    return displacement_field(shape, target[index].astype(np.float32), shifts, _MORPH_SIGMA * jaw_width)


def smoothed_pose(track: FaceTrack, lo: int, hi: int, *,
                  landmarks: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """The transforms and (``landmarks``: else None) landmarks of ``track``'s frames ``lo:hi``,
    smoothed over time (:data:`TRANSFORM_SMOOTHING_S`) within each stretch between
    :func:`face_jumps`.

    One function for the background's pose and the mouths' source frames, so a mouth shown on its
    own frame maps onto it exactly, jumps included; across a jump the smoothing would put the mouth
    a fraction of the jump off on both sides. The mouths need no smoothed landmarks: a whole
    subject's would cost a filter over every landmark of its footage per render."""
    sigma = TRANSFORM_SMOOTHING_S * track.fps
    edges = [0, *np.flatnonzero(face_jumps(track.to_reference[lo:hi], track.present[lo:hi])), hi - lo]
    parts = [slice(lo + a, lo + b) for a, b in zip(edges[:-1], edges[1:])]
    transforms = np.concatenate([smooth_transforms(track.to_reference[k], track.present[k], sigma) for k in parts])
    if not landmarks:
        return transforms, None
    return transforms, np.concatenate([smooth_runs(track.landmarks[k], track.present[k], sigma) for k in parts])


def face_jumps(to_reference: np.ndarray, present: np.ndarray) -> np.ndarray:
    """``bool[N]``: frames whose mouth region jumps from the previous frame's place (by more than
    :data:`JUMP_IOD` and :data:`JUMP_RATIO` times the median move of the three frames either side)
    for good (the frame after it is as far from the one before, and the jumped-to frame from the
    one two before: a one-frame tracking glitch that springs back is no cut, and smoothing is what
    hides it).

    Such a jump is a cut the tracker's shot detector missed, so the transforms must not be smoothed
    across it: the identity test put the real mouth 0.3 of the jump off there (22.7 dB against
    41 dB unsmoothed; docs/decisions/2026-12-17-identity-across-cuts.md).
    """
    present = np.asarray(present, bool)
    jumps = np.zeros(len(present), bool)
    both = present[1:] & present[:-1]
    if not both.any():
        return jumps
    corners = np.column_stack([MOUTH_BOX_CORNERS, np.ones(4)])
    matrices = np.where(present[:, None, None], np.asarray(to_reference, np.float64), np.eye(3))
    to_image = np.linalg.inv(matrices)
    points = np.einsum("nij,pj->npi", to_image, corners)
    points = points[..., :2] / points[..., 2:]
    iod = REFERENCE_IOD * np.sqrt(np.abs(np.linalg.det(to_image[:, :2, :2])))  # image pixels
    move = np.where(both, np.linalg.norm(points[1:] - points[:-1], axis=-1).max(axis=1) / iod[1:], 0.0)
    around = np.pad(move, 3)
    neighbours = np.stack([around[k:k + len(move)] for k in (0, 1, 2, 4, 5, 6)], axis=1)
    index = np.arange(1, len(present))  # the frame each move ends on

    def apart(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.linalg.norm(points[a] - points[b], axis=-1).max(axis=1) / iod[a] > JUMP_IOD

    stays = apart(np.minimum(index + 1, len(present) - 1), index - 1) & apart(index, np.maximum(index - 2, 0))
    jumps[1:] = both & stays & (move > JUMP_IOD) & (move > JUMP_RATIO * np.median(neighbours, axis=1))
    return jumps
