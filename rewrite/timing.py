"""Stage 5: stretch the chosen clips onto the new phone timing, frame by frame.

Every chosen clip is resampled so that its phone boundaries land on the target's: an output frame
at relative position ``u`` of target phone ``j`` shows, from the clip chosen for ``j``, the same
relative position of that clip's centre phone, interpolated between the two frames around it
(:func:`rewrite.subject.clips.frames_around`). Consecutive clips overlap by two phones (``T-IY-P``
and ``IY-P-AA`` both hold ``IY`` and ``P``), so near a boundary two clips can show the same target
phone; they are cross-faded there: at the boundary itself half and half, fading linearly to the
centre clip alone at the middle of the phone (over ``crossfade`` of each phone's half). Each
output frame thus names at most four subject frames: two consecutive frames of each of two clips
(the compositor shows the nearer frame of each clip, morphed onto the in-between landmarks, and
blends the two clips: ``rewrite.composite.render.planned_mouths``). A clip spanning a shot cut
shows each side from its own shot (:class:`rewrite.subject.clips.Shots`): the cut's faceless first
frame as the next one, and never a blend of the two shots.

A blend of two mouths that are not registered to each other is a double mouth (two upper lips,
two chins), not an in-between one. The compositor registers the blended mouth images to each other
(it morphs each onto their mean landmarks: ``rewrite.composite.render.planned_mouths``), which
works for mouths of similar shape; two clips whose lips lie more than :data:`REGISTERED_PX` apart
somewhere (open against closed) are not cross-faded at all (:func:`registered_weights`): the
cross-fade becomes a cut at the weights' crossing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rewrite.audio.segmentation import Segmentation
from rewrite.face.lips import MOUTH_POINTS
from rewrite.select import Selection
from rewrite.subject.clips import Shots, frames_around, phone_timeline
from rewrite.subject.storage import Subject

LEFT, CENTRE, RIGHT = 0, 1, 2

REGISTERED_PX = 8.0
"""Largest distance (reference pixels; 64 between the eyes) between the same lip landmark of two
cross-faded clips' mouths: beyond it even the morphed blend shows two mouths (teeth over lips).
Smaller limits cut more often, and cuts cost lip-sync correlation on the reconstruction benchmark
(r -0.011 at 2 px, -0.007 at 4, -0.001 at 8; docs/selection.md, "Time alignment")."""


@dataclass(frozen=True)
class MouthPlan:
    """What the mouth does in every output frame.

    Attributes
    ----------
    fps
        Output frame rate; frame ``n`` covers ``[n / fps, (n + 1) / fps)``.
    sources
        ``int64[N, 4]`` global subject frames shown: the centre clip's two frames around the source
        time, then the neighbouring clip's two.
    weights
        ``float32[N, 4]`` blend weights; rows sum to 1 (the neighbour's are 0 away from boundaries).
    lip
        ``float32[N, 4]`` the resulting lip shape: the weighted mean of the sources' lip vectors.
    """

    fps: float
    sources: np.ndarray
    weights: np.ndarray
    lip: np.ndarray

    def __len__(self) -> int:
        return len(self.sources)


def blend_weights(u: np.ndarray, crossfade: float = 1.0) -> np.ndarray:
    """Weight of the neighbouring clip at relative position ``u`` of a phone.

    0.5 at either boundary, falling linearly to 0 at ``crossfade / 2`` from it (so with the default
    1.0, at the middle of the phone). The neighbour is the previous clip before the middle and the
    next one after it.
    """
    if not 0.0 < crossfade <= 1.0:
        raise ValueError(f"crossfade must lie in (0, 1], not {crossfade}")
    edge = np.minimum(u, 1.0 - u)
    return 0.5 * np.clip(1.0 - edge / (crossfade / 2), 0.0, 1.0)


def plan(subject: Subject, selection: Selection, segmentation: Segmentation, fps: float, *,
         crossfade: float = 1.0, registered: float | None = REGISTERED_PX) -> MouthPlan:
    """Time-align the selected clips to the new audio at ``fps``.

    Parameters
    ----------
    subject
        The subject the selection was made from.
    selection
        :func:`rewrite.select.select` of ``segmentation``.
    segmentation
        Phones of the new audio (their boundaries are the target timing).
    fps
        Output frame rate; the plan has ``round(duration * fps)`` frames (at least one).
    crossfade
        Fraction of each phone half over which neighbouring clips are blended (see
        :func:`blend_weights`).
    registered
        Largest lip-landmark distance (reference pixels) of a blended frame from the main one
        (:func:`registered_weights`); None blends whatever the weights say.

    Returns
    -------
    MouthPlan
        Per output frame the subject frames shown and their blend weights.

    Examples
    --------
    After :func:`rewrite.select.select` (``subject``, ``chosen``, ``segmentation`` as there):

    >>> from rewrite.timing import plan
    >>> mouths = plan(subject, chosen, segmentation, fps=25.0)  # doctest: +SKIP
    >>> len(mouths) == max(1, round(segmentation.duration * 25.0))  # doctest: +SKIP
    True
    """
    if not fps > 0:
        raise ValueError(f"fps must be positive, not {fps}")
    timeline = phone_timeline(segmentation)
    if len(timeline) != len(selection):
        raise ValueError(f"the selection has {len(selection)} positions but the segmentation {len(timeline)} phones; "
                         "select() and plan() must be given the same segmentation")
    bounds = timeline.bounds
    n_out = max(1, int(round(bounds[-1] * fps)))
    times = (np.arange(n_out) + 0.5) / fps
    phone = np.clip(np.searchsorted(bounds, times, side="right") - 1, 0, len(timeline) - 1)
    length = bounds[phone + 1] - bounds[phone]
    u = np.where(length > 0, (times - bounds[phone]) / np.where(length > 0, length, 1), 0.5)
    u = np.clip(u, 0.0, 1.0)

    before_middle = u < 0.5
    neighbour = np.where(before_middle, phone - 1, phone + 1)
    exists = (neighbour >= 0) & (neighbour < len(timeline))
    neighbour = np.clip(neighbour, 0, len(timeline) - 1)
    neighbour_weight = np.where(exists, blend_weights(u, crossfade), 0.0)

    shots = subject.frames.shots()
    centre_first, centre_second, centre_step = shown_frames(subject, shots, selection.clips[phone],
                                                            np.full(n_out, CENTRE), u)
    role = np.where(before_middle, RIGHT, LEFT)  # the previous clip shows this phone as its right one
    near_first, near_second, near_step = shown_frames(subject, shots, selection.clips[neighbour], role, u)

    sources = np.stack([centre_first, centre_second, near_first, near_second], axis=1)
    centre, near = 1.0 - neighbour_weight, neighbour_weight
    weights = np.stack([centre * (1 - centre_step), centre * centre_step, near * (1 - near_step), near * near_step], axis=1)
    if registered is not None:
        weights = registered_weights(subject, sources, weights, registered)
    sources = np.where(weights > 0, sources, sources[:, :1])  # unused slots repeat a shown frame
    lip = np.einsum("nk,nkd->nd", weights, subject.frames.lip[sources]).astype(np.float32)
    return MouthPlan(float(fps), sources, weights.astype(np.float32), lip)


def registered_weights(subject: Subject, sources: np.ndarray, weights: np.ndarray,
                       limit: float = REGISTERED_PX) -> np.ndarray:
    """``weights`` without the cross-fade where the two clips' mouths are too far apart to morph.

    Each clip's mouth in a row is its two frames' lip landmarks (reference space, where mouth
    images line up) interpolated by their weights; where the two clips' mouths lie more than
    ``limit`` apart at any point, the lighter clip gets weight 0 and the row is renormalised: a
    cut at the weights' crossing instead of a double mouth. The two consecutive frames of one clip
    are always blended (one mouth moving). Rows with a frame without a face keep their weights.
    """
    weights = np.asarray(weights, np.float64)
    frames, inverse = np.unique(sources, return_inverse=True)
    inverse = inverse.reshape(sources.shape)
    present = subject.frames.present[frames]
    points = np.zeros((len(frames), len(MOUTH_POINTS), 2))
    image = np.asarray(subject.landmarks[frames[present]][:, MOUTH_POINTS], np.float64)
    matrices = subject.frames.to_reference[frames[present]].astype(np.float64)  # affine: no division
    points[present] = np.einsum("nij,npj->npi", matrices[:, :2, :2], image) + matrices[:, None, :2, 2]

    def clip_mouth(k: slice) -> np.ndarray:
        w = weights[:, k] / np.maximum(weights[:, k].sum(axis=1, keepdims=True), 1e-12)
        return np.einsum("nk,nkpd->npd", w, points[inverse[:, k]])

    gap = np.linalg.norm(clip_mouth(slice(0, 2)) - clip_mouth(slice(2, 4)), axis=-1).max(axis=-1)
    cut = present[inverse].all(axis=1) & (weights[:, 2:].sum(axis=1) > 0) & (gap > limit)
    centre_heavier = weights[:, :2].sum(axis=1) >= weights[:, 2:].sum(axis=1)
    kept = weights.copy()
    kept[cut & centre_heavier, 2:] = 0.0
    kept[cut & ~centre_heavier, :2] = 0.0
    return kept / kept.sum(axis=1, keepdims=True)


def shown_frames(subject: Subject, shots: Shots, clips: np.ndarray, role: np.ndarray | int,
                 u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Global subject frames ``(first, second, weight of second)`` shown by ``clips`` at relative
    position ``u`` of their phone ``role`` (each side of a shot cut from its own shot: ``shots``;
    the arguments broadcast). The time alignment's rule, which the pose term of selection reads
    too (``rewrite.composite.render.selection_pose``), so it judges the frames that will be shown."""
    table = subject.clips
    video = table.video[clips]
    first, second, weight = frames_around(table.bounds[clips, role], table.bounds[clips, role + 1], u,
                                          subject.video_frames[video])
    offset = subject.video_offsets[video]
    return shots.shown(first + offset, second + offset, weight)
