"""Choosing the background frames: which real frames of the footage the new mouth is stitched into.

The background must cover the whole new audio. Jumping between unrelated frames would make the
head teleport, so the background is one continuous stretch of one video, played forwards and, when
the audio is longer than the stretch, backwards and forwards again ("ping-pong"): the head keeps
moving smoothly and only reverses direction. The stretch avoids shot cuts and frames without a
usable face, and among the candidates prefers natural head motion (not frozen, not jerky), eye
blinks (a face that never blinks looks dead) and a quiet background mouth (the less the background
jaw moves, the less the pasted chin has to hide).

Everything here works on the per-frame arrays of a :class:`rewrite.face.FaceTrack`
(``present``, ``to_reference``, ``landmarks``, ``lip``), so it needs no decoding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# MediaPipe face-mesh indices of the eye lids and corners: (upper, lower, outer corner, inner corner).
_EYES = ((159, 145, 33, 133), (386, 374, 263, 362))
# A blink: eye openness below this fraction of the stretch's median openness.
_BLINK_FRACTION = 0.55
# Between consecutive frames, a face moving by more than this fraction of its own size, or
# changing scale by more than this factor, is taken as a shot cut (or a tracking jump).
_CUT_SHIFT = 0.25
_CUT_SCALE = 0.12
# Head speed (face sizes per second) that looks natural: slower reads as frozen, much faster as jerky.
_NATURAL_SPEED = 0.15
_JERKY_SPEED = 1.5


@dataclass(frozen=True)
class Stretch:
    """A continuous run of usable frames ``[start, stop)`` of video ``video`` and its score."""

    video: int
    start: int
    stop: int
    score: float

    @property
    def length(self) -> int:
        return self.stop - self.start


def pingpong(n_out: int, length: int, step: float = 1.0) -> np.ndarray:
    """Frame offsets ``int[n_out]`` into a stretch of ``length`` frames, played back and forth.

    Parameters
    ----------
    n_out : int
        Number of output frames.
    length : int
        Number of frames in the stretch (>= 1).
    step : float
        Background frames per output frame (background fps / output fps), so footage at another
        rate than the output keeps its real speed.

    Returns
    -------
    numpy.ndarray
        Offsets in ``[0, length)``: 0, 1, ..., length-1, length-2, ..., 0, 1, ... when step is 1.
    """
    if length < 1:
        raise ValueError("a stretch has at least one frame")
    position = np.arange(n_out, dtype=np.float64) * step
    if length == 1:
        return np.zeros(n_out, dtype=np.int64)
    period = 2 * (length - 1)
    folded = np.mod(position, period)
    folded = np.where(folded > length - 1, period - folded, folded)
    return np.clip(np.rint(folded), 0, length - 1).astype(np.int64)


def face_centre_and_size(to_reference: np.ndarray,
                         reference_centre: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Where the face is in the image and how big, from the per-frame transforms.

    ``to_reference`` maps image -> reference, so its inverse carries the reference face centre into
    the image; the face's size is the square root of the inverse's linear determinant (image pixels
    per reference pixel).

    Returns
    -------
    centre : float64[N, 2]
        Image position of the reference centre per frame (NaN where there is no face, M = 0).
    size : float64[N]
        Image pixels per reference pixel per frame (NaN where there is no face).
    """
    matrices = np.asarray(to_reference, dtype=np.float64)
    face = np.abs(np.linalg.det(matrices)) > 0  # frames without a face have M = 0, which has no inverse
    to_image = np.linalg.inv(matrices[face])
    centre = np.full((len(matrices), 2), np.nan)
    size = np.full(len(matrices), np.nan)
    mapped = to_image @ np.array([reference_centre[0], reference_centre[1], 1.0])
    centre[face] = mapped[:, :2] / mapped[:, 2:3]
    size[face] = np.sqrt(np.abs(np.linalg.det(to_image[:, :2, :2])))
    return centre, size


def detect_cuts(present: np.ndarray, centre: np.ndarray, size: np.ndarray, reference_size: float) -> np.ndarray:
    """``bool[N]``: True at frame i when a shot cut (or a tracking jump) lies between i-1 and i.

    A cut shows in the track as the face jumping by a large part of its own size, or changing size
    abruptly, from one frame to the next; a frame where the face appears or disappears also breaks a
    stretch. ``reference_size`` is the reference face's width in reference pixels.
    """
    cuts = np.zeros(len(present), dtype=bool)
    if len(present) < 2:
        return cuts
    both = present[1:] & present[:-1]
    face_px = np.maximum(size[1:], 1e-6) * reference_size
    shift = np.linalg.norm(np.diff(centre, axis=0), axis=1) / face_px
    scale = np.abs(np.log(np.maximum(size[1:], 1e-9) / np.maximum(size[:-1], 1e-9)))
    jump = (shift > _CUT_SHIFT) | (scale > np.log1p(_CUT_SCALE))
    cuts[1:] = (both & jump) | (present[1:] != present[:-1])
    return cuts


def usable_runs(present: np.ndarray, cuts: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs ``[start, stop)`` of frames with a face and no cut inside."""
    runs: list[tuple[int, int]] = []
    start = None
    for i, ok in enumerate(present):
        if ok and start is not None and cuts[i]:
            runs.append((start, i))
            start = i
        elif ok and start is None:
            start = i
        elif not ok and start is not None:
            runs.append((start, i))
            start = None
    if start is not None:
        runs.append((start, len(present)))
    return runs


def eye_openness(landmarks: np.ndarray) -> np.ndarray:
    """``float[N]``: lid distance over eye width, averaged over both eyes (drops in a blink)."""
    values = []
    for upper, lower, outer, inner in _EYES:
        lid = np.linalg.norm(landmarks[:, upper] - landmarks[:, lower], axis=1)
        width = np.linalg.norm(landmarks[:, outer] - landmarks[:, inner], axis=1)
        values.append(lid / np.maximum(width, 1e-6))
    return np.mean(values, axis=0)


def count_blinks(openness: np.ndarray) -> int:
    """Number of separate dips of eye openness below :data:`_BLINK_FRACTION` of its median."""
    if len(openness) < 3:
        return 0
    closed = openness < _BLINK_FRACTION * np.median(openness)
    return int(np.count_nonzero(closed[1:] & ~closed[:-1]) + int(closed[0]))


def score_stretch(speed: np.ndarray, openness: np.ndarray, lip_height: np.ndarray, fps: float, n_needed: int) -> float:
    """How good a run of frames is as background (higher is better).

    Parameters
    ----------
    speed : float[L-1]
        Head speed between consecutive frames in face sizes per second.
    openness : float[L]
        Eye openness per frame (:func:`eye_openness`).
    lip_height : float[L]
        Background mouth opening per frame (the track's ``lip[:, 1]``).
    fps : float
        Frame rate of the run.
    n_needed : int
        Background frames the audio needs; a run at least this long needs no ping-pong.

    Notes
    -----
    Terms, each about 0..1: coverage (a long run reverses less often), natural motion (median
    speed near :data:`_NATURAL_SPEED`, penalised above :data:`_JERKY_SPEED`), blinks per
    ten seconds (capped at 1), and the background mouth's motion (penalised).
    """
    length = len(openness)
    coverage = min(1.0, length / max(n_needed, 1))
    if len(speed):
        typical = float(np.median(speed))
        motion = min(typical, _NATURAL_SPEED) / _NATURAL_SPEED
        motion -= float(np.mean(speed > _JERKY_SPEED)) * 2.0
    else:
        motion = 0.0
    seconds = max(length / fps, 1e-6)
    blinks = min(1.0, count_blinks(openness) / seconds * 10.0 / 3.0)
    mouth_motion = float(np.std(lip_height)) if length > 1 else 0.0
    return 2.0 * coverage + 0.5 * motion + 0.5 * blinks - 2.0 * mouth_motion


def head_speed(centre: np.ndarray, size: np.ndarray, reference_size: float, fps: float) -> np.ndarray:
    """``float[N-1]``: face displacement between frames in face sizes per second."""
    face_px = np.maximum(size[1:], 1e-6) * reference_size
    return np.linalg.norm(np.diff(centre, axis=0), axis=1) / face_px * fps


def best_stretch(runs: list[tuple[int, int]], video: int, speed: np.ndarray, openness: np.ndarray,
                 lip_height: np.ndarray, fps: float, n_needed: int) -> Stretch | None:
    """The best window of one video: in every run, windows of ``n_needed`` frames (or the whole run).

    Windows slide in steps of a quarter window so a long video is searched without scoring every
    start frame.
    """
    best: Stretch | None = None
    for start, stop in runs:
        length = min(stop - start, n_needed)
        hop = max(1, length // 4)
        for s in range(start, stop - length + 1, hop):
            e = s + length
            score = score_stretch(speed[s:e - 1], openness[s:e], lip_height[s:e], fps, n_needed)
            if best is None or score > best.score:
                best = Stretch(video, s, e, score)
    return best
