"""Stage 4: choose one triphone clip of the subject for every phone of the new audio.

Video Rewrite's selection (Bregler, Covell & Slaney 1997, section 4.1) minimises, over the
sequence of target triphones, ``alpha * D_p + (1 - alpha) * D_s``:

* ``D_p`` (phoneme context, :func:`rewrite.subject.visemes.context_distance`) says how well a
  clip's phones fit the target's: 0 for the same five phones, larger the more visemes differ.
* ``D_s`` (lip shape, :func:`lip_shape_distance`) says how well two consecutive clips agree where
  they overlap: clips for ``T-IY-P`` and ``IY-P-AA`` both show ``IY`` and ``P``, and their lip
  vectors there should match, or the cross-fade from one into the next shows two mouths at once.

Two additions to the paper, both measured (docs/selection.md) and both in the per-clip cost:

* ``D_t`` (:func:`stretch`), how far the clip's centre phone must be stretched onto the target's,
  ``|log(source duration / target duration)|``: a phone said at another speaking rate moves the
  mouth differently.
* ``D_c`` (:func:`consensus_distance`), how far the clip's lip shapes over its centre phone lie
  from the *consensus* of the position: the mean lip track of those of the position's
  ``CONSENSUS_CLIPS`` best-fitting candidates whose D_p is within ``CONSENSUS_MARGIN`` of the best
  D_p (the best fit class: on a small subject the 32 best include clips of other contexts, whose
  mean is a generic, half-open mouth that shrinks articulation). Many clips fit a target's phones equally well,
  but they are renditions that differ (emphasis, a mis-segmented boundary, a half-closed jaw);
  the one closest to their mean is the typical one, the best guess of a rendition nobody has
  seen (under squared error the mean is the optimal guess). It is the largest gain measured.

The cost is ``alpha * (D_p + beta * D_t + gamma * D_c) + (1 - alpha) * D_s``; ``beta = gamma = 0``
is the paper's.

The search is a Viterbi pass over pruned candidate sets: at each position the ``candidates``
usable clips of least per-clip cost ``D_p + beta * D_t`` (so clips that tie on D_p are told apart
by their timing, not by their order in the table), plus the natural successors (the next clip of
the same footage) of the previous position's candidates when they fit as well as the worst kept
candidate: their D_s is exactly 0, so a stretch of real footage can run on as a whole. The work
per position is bounded, so the cost grows linearly with the length of the audio.

Why one module of ~570 lines: it is one algorithm, about 245 lines of code; the rest is the
definition of its cost terms, which the search alone uses and which read best beside it (the
distance functions, the candidate finder and the Viterbi pass share the scaled lip tracks and the
target table). Split apart, every part would need the others' conventions to be read.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rewrite.audio.segmentation import Segmentation
from rewrite.errors import NoSpeechError, SubjectError
from rewrite.subject.clips import PhoneTimeline, contexts, phone_timeline
from rewrite.subject.storage import Subject
from rewrite.subject.visemes import PHONES, context_distance

DEFAULT_ALPHA = 0.95
"""Weight of the per-clip cost against D_s, chosen on the validation clips of
``python -m bench.reconstruct`` (the curve and the rule are in docs/selection.md)."""

DEFAULT_BETA = 0.2
"""Weight of the stretch term D_t in the per-clip cost (docs/selection.md)."""

DEFAULT_GAMMA = 0.2
"""Weight of the consensus term D_c in the per-clip cost (docs/selection.md)."""

STRETCH_FLOOR = 0.01
"""Seconds added to both durations in D_t, so that zero-length edge phones compare finitely."""

DEFAULT_CANDIDATES = 64
"""Clips kept per position before the DP (plus at most as many natural successors)."""

CONSENSUS_CLIPS = 32
"""The best-fitting candidates (by ``D_p + beta * D_t``) whose mean lip track is the consensus
(16 and 32 reconstruct alike on the validation clips, 8 and 64 a little worse; the default stays
unless another count beats it by more than one standard error: docs/selection.md)."""

CONSENSUS_MARGIN = 0.05
"""Of the ``CONSENSUS_CLIPS`` best-fitting candidates only those with D_p at most this much above
the best D_p make the consensus, so that it is the mean of renditions of the target's context, not
of whatever else a small subject has (measured on subjects of 32, 100 and 770 clips:
docs/selection.md)."""

DEFAULT_DELTA = 0.5
"""Weight of the pose term D_v next to D_p when the background's head pose is known (``pose=``)."""

POSE_TOLERANCE = 4.0
"""Yaw difference (degrees) between a clip and the background that costs nothing in D_v."""

POSE_UNIT = 12.0
"""Yaw difference (degrees) beyond the tolerance that costs as much as a wrong viseme class
(D_v = 1): the compositor's limit (``rewrite.composite.plausible.MAX_YAW_GAP``)."""

POSE_SAMPLES = 8
"""Relative positions in a target phone (interval midpoints: ``rewrite.subject.clips.sample_positions``)
at which D_v compares the background's head turn with the clip's at the same relative position of
its centre phone, the frame the time alignment shows there: a long position (a silence) during
which the head turns is judged over its frames, not by one value."""

EXACT_CONTEXT = 1e-6
"""D_p up to which a clip has the target's own five phones (the distance is 0 then)."""

EXACT_RUN = 15
"""Consecutive target positions that the footage of a rendition of a position's exact context must
say clip by clip, that position among them (all of the target if it is shorter), for such
renditions alone to make the consensus: the footage of the very speech being dubbed (a video
dubbed with its own audio), not the same few phones said in another sentence, where the best fit
class is the better consensus (:func:`same_speech`; measured: docs/selection.md)."""


@dataclass(frozen=True)
class Selection:
    """The chosen clip of every target position and what it cost.

    Attributes
    ----------
    timeline
        The target phone timeline (:func:`rewrite.subject.clips.phone_timeline` of the audio).
    contexts
        ``int8[T, 5]`` target phone indices (left2, left, centre, right, right2).
    clips
        ``int64[T]`` chosen clip per position (rows of ``subject.clips``).
    d_p
        ``float32[T]`` phoneme-context distance of each chosen clip to its target.
    d_s
        ``float32[T]`` lip-shape distance of each chosen clip to the previous one (0 at ``t = 0``).
    d_t
        ``float32[T]`` stretch of each chosen clip's centre phone onto the target's (log ratio).
    d_c
        ``float32[T]`` lip-shape distance of each chosen clip to its position's consensus.
    fallback
        ``bool[T]``: the chosen clip's triphone is not the target triphone.
    available
        ``bool[T]``: the subject has a usable clip of the target triphone at all (a fallback where
        this is False was forced; one where it is True was the lip-shape trade-off).
    alpha, beta, gamma
        The weights used.
    d_v
        ``float32[T]`` pose distance of each chosen clip to the background (zeros without ``pose``).
    delta
        Its weight (0 without ``pose``).
    """

    timeline: PhoneTimeline
    contexts: np.ndarray
    clips: np.ndarray
    d_p: np.ndarray
    d_s: np.ndarray
    d_t: np.ndarray
    d_c: np.ndarray
    fallback: np.ndarray
    available: np.ndarray
    alpha: float
    beta: float
    gamma: float
    d_v: np.ndarray | None = None
    delta: float = 0.0

    def __len__(self) -> int:
        return len(self.clips)

    @property
    def cost(self) -> float:
        """The minimised total ``sum(alpha * (d_p + beta * d_t + gamma * d_c + delta * d_v) + (1 - alpha) * d_s)``."""
        per_clip = self.d_p + self.beta * self.d_t + self.gamma * self.d_c
        if self.d_v is not None:
            per_clip = per_clip + self.delta * self.d_v
        return float(np.sum(self.alpha * per_clip + (1 - self.alpha) * self.d_s))

    def rows(self, subject: Subject) -> list[dict]:
        """One JSON-ready record per target triphone (the ``dub --report`` table)."""
        names = self.timeline.names
        out = []
        for t, clip in enumerate(self.clips):
            video = subject.videos[int(subject.clips.video[clip])]
            out.append({
                "index": t,
                "triphone": names[t],
                "start": round(float(self.timeline.bounds[t]), 4),
                "end": round(float(self.timeline.bounds[t + 1]), 4),
                "clip": int(clip),
                "clip_triphone": subject.clips.name(int(clip)),
                "video": video.id,
                "frames": [int(f) - video.offset for f in subject.clips.frames[clip]],
                **{name: round(float(getattr(self, name)[t]), 4) for name in ("d_p", "d_s", "d_t", "d_c")},
                **({"d_v": round(float(self.d_v[t]), 4)} if self.d_v is not None else {}),
                "fallback": bool(self.fallback[t]),
                "available": bool(self.available[t]),
            })
        return out


# ------------------------------------------------------------------------------------ distances

def overlap_vectors(lips: np.ndarray, side: str, overlap_weights: np.ndarray) -> np.ndarray:
    """The part of clips' lip samples that overlaps a neighbour, weighted, as flat vectors.

    Parameters
    ----------
    lips
        ``float[..., 3, S, 4]`` lip samples (left, centre, right phone) in units of the subject's
        lip scale.
    side
        ``"right"``: the centre and right phones (what a clip shares with the *next* clip);
        ``"left"``: the left and centre phones (shared with the *previous* clip).
    overlap_weights
        ``float[..., 2]`` weights of the two shared phones; each sample is scaled by
        ``sqrt(weight / S)`` so that the squared Euclidean distance of two such vectors is the
        weighted mean squared lip-vector distance over the overlap.

    Returns
    -------
    float32[..., 2 * S * 4]
    """
    part = lips[..., 1:3, :, :] if side == "right" else lips[..., 0:2, :, :]
    samples = part.shape[-2]
    scale = np.sqrt(np.asarray(overlap_weights, dtype=np.float32) / samples)[..., :, None, None]
    return (part * scale).reshape(*part.shape[:-3], int(np.prod(part.shape[-3:]))).astype(np.float32)


def lip_shape_distance(previous: np.ndarray, following: np.ndarray) -> np.ndarray:
    """D_s of every pair of consecutive candidates: Euclidean distance of their overlaps.

    Parameters
    ----------
    previous, following
        ``float[I, V]`` and ``float[J, V]``: :func:`overlap_vectors` of the candidates for
        positions ``t - 1`` (``side="right"``) and ``t`` (``side="left"``), with the weights of the
        target phones ``t - 1`` and ``t`` (their durations, so a long phone counts for more of the
        visible mismatch).

    Returns
    -------
    float32[I, J]
        The root of the weighted mean squared distance between the two candidates' 4-element lip
        vectors over the two phones they share, sample by sample: the lip-shape mismatch that
        cross-fading one clip into the next would have to hide. 0 for a clip and its natural
        successor in the footage.
    """
    # in float64: the expanded square cancels, and in float32 a clip and its successor got up to 0.01
    previous, following = np.asarray(previous, dtype=np.float64), np.asarray(following, dtype=np.float64)
    squared = (np.einsum("iv,iv->i", previous, previous)[:, None] + np.einsum("jv,jv->j", following, following)[None, :]
               - 2.0 * previous @ following.T)
    return np.sqrt(np.maximum(squared, 0.0)).astype(np.float32)


def consensus_distance(lips: np.ndarray, consensus: np.ndarray) -> np.ndarray:
    """D_c: root mean squared lip-vector distance of clips' centre phone to the consensus.

    Parameters
    ----------
    lips
        ``float[..., S, 4]`` centre-phone lip samples of the clips (in lip-scale units).
    consensus
        ``float[S, 4]`` (or broadcasting to ``lips``): the mean of the same samples over the
        position's best-fitting candidates.

    Returns
    -------
    float32[...]
    """
    return np.sqrt(np.mean(np.sum((lips - consensus) ** 2, axis=-1), axis=-1)).astype(np.float32)


def stretch(source_seconds: np.ndarray, target_seconds: np.ndarray) -> np.ndarray:
    """D_t: ``|log|`` of the ratio of clips' centre-phone durations to the target's (broadcast).

    ``source_seconds`` are the clips' centre-phone durations (:func:`centre_seconds`).
    """
    return np.abs(np.log((source_seconds + STRETCH_FLOOR) / (target_seconds + STRETCH_FLOOR))).astype(np.float32)


def pose_distance(clip_yaw: np.ndarray, target_yaw: np.ndarray) -> np.ndarray:
    """D_v: how far clips' head turn lies from the background's over a position, beyond
    :data:`POSE_TOLERANCE`, in units of :data:`POSE_UNIT`: the worst of the position's
    :data:`POSE_SAMPLES` samples where the background shows a face (target NaN elsewhere; 0 if
    it shows none).

    ``clip_yaw`` is ``float[..., POSE_SAMPLES]`` and ``target_yaw`` broadcasts against it (one
    position's samples for many clips, or one row per position). A mouth seen from another angle
    than the face it is pasted into is warped flat onto it; the further the turn differs, the more
    it looks pasted, and beyond the compositor's limit the frame is passed through unchanged. The
    compositor judges every frame, so the term takes the worst sample: one median yaw (or the mean
    gap) of a long silence does not see the frames of it where the head has turned away.
    """
    clip_yaw, target_yaw = np.broadcast_arrays(np.asarray(clip_yaw, np.float64), np.asarray(target_yaw, np.float64))
    known = np.isfinite(target_yaw)
    gap = np.maximum(np.abs(clip_yaw - np.where(known, target_yaw, 0.0)) - POSE_TOLERANCE, 0.0) / POSE_UNIT
    return np.where(known, gap, 0.0).max(axis=-1, initial=0.0).astype(np.float32)


def centre_seconds(subject: Subject) -> np.ndarray:
    """``float64[C]``: the duration of every clip's centre phone in seconds."""
    table = subject.clips
    return (table.bounds[:, 2] - table.bounds[:, 1]) / subject.video_fps[table.video]


def _scaled_lips(subject: Subject) -> np.ndarray:
    """Clip lip samples in units of the subject's lip spread, so the four components weigh alike."""
    return subject.clips.lip / subject.lip_scale


def _overlap_weights(durations: np.ndarray) -> np.ndarray:
    """``float[T - 1, 2]``: weights of target phones ``t - 1`` and ``t`` in the overlap of the clips
    at positions ``t - 1`` and ``t``, for every ``t >= 1`` (proportional to duration)."""
    shared = np.stack([durations[:-1], durations[1:]], axis=1)
    total = shared.sum(axis=1, keepdims=True)
    return np.where(total > 0, shared / np.where(total > 0, total, 1), 0.5)


def _triphone_codes(phones: np.ndarray) -> np.ndarray:
    """An integer per (left, centre, right) triple of ``int[..., 5]`` contexts."""
    n = len(PHONES)
    p = phones.astype(np.int64)
    return (p[..., 1] * n + p[..., 2]) * n + p[..., 3]


@dataclass(frozen=True)
class Pose:
    """Head turn (yaw, degrees) of the background over every target position and of every clip.

    ``target_yaw`` is ``float[T, POSE_SAMPLES]``: the background frame shown at each of
    :data:`POSE_SAMPLES` relative positions of the target phone (NaN where it shows no face);
    ``clip_yaw`` is ``float[C, POSE_SAMPLES]``: the clip's frame at the same relative positions of
    its centre phone. The compositor measures both from the face tracks
    (``rewrite.composite.render.selection_pose``).
    """

    target_yaw: np.ndarray
    clip_yaw: np.ndarray


# ------------------------------------------------------------------------------------ targets

@dataclass(frozen=True)
class _Targets:
    """The target positions of an audio with what every clip sequence is scored against."""

    timeline: PhoneTimeline
    contexts: np.ndarray          # int8[T, 5]
    durations: np.ndarray         # float64[T] seconds
    candidates: list[np.ndarray]  # per position: int64[<= K] clips, by per-clip cost
    candidate_d_p: list[np.ndarray]  # per position: float[<= K] D_p of those clips
    consensus: np.ndarray         # float32[T, S, 4]


def same_speech(phones: np.ndarray, video: np.ndarray, clips: np.ndarray, exact: np.ndarray,
                target: np.ndarray, t: int, run: int) -> np.ndarray:
    """``bool[K]``: which ``clips`` (candidates for target position ``t``, ``exact`` those with its
    exact context) lie in footage that says at least ``min(T, run)`` consecutive contexts of
    ``target`` (``int8[T, 5]``) clip by clip, ``t``'s among them: the recording of the very speech
    being dubbed, or the same words said again, never only the same few phones.

    ``phones`` and ``video`` are the clip table's (clips of one video are consecutive there).
    """
    need = min(len(target), run)
    length = np.asarray(exact, dtype=np.int64)  # consecutive positions said, t's own included
    for side in (-1, 1):
        going = length > 0
        for step in range(1, need):
            u = t + side * step
            if not 0 <= u < len(target) or not going.any():
                break
            other = clips + side * step
            inside = (other >= 0) & (other < len(phones))
            other = np.where(inside, other, clips)
            going &= inside & (video[other] == video[clips]) & np.all(phones[other] == target[u], axis=1)
            length += going
    return length >= need


def consensus_members(best: np.ndarray, d_p: np.ndarray, count: int, margin: float,
                      same: np.ndarray | None = None) -> np.ndarray:
    """The clips whose mean is a position's consensus.

    Parameters
    ----------
    best
        ``int[K]`` the position's candidates, best per-clip cost first.
    d_p
        ``float[K]`` their D_p.
    count
        How many of the first candidates are considered (``CONSENSUS_CLIPS``).
    margin
        Of those, only the ones whose D_p is at most ``margin`` above their best D_p are kept: the
        best fit class, whatever its size (a clip of another context is a rendition of another
        mouth movement, and averaging it in regresses the consensus towards a generic mouth).
    same
        ``bool[K]`` the candidates of the very speech being dubbed (:func:`same_speech`); those
        among the first ``count`` alone make the consensus when there are any. None: the fit
        class always.

    Returns
    -------
    int[<= count]
        Never empty: the clip of least D_p among them is always kept.

    Notes
    -----
    Footage of the very speech (a clip dubbed with its own audio) must be its own consensus:
    averaged with clips that differ two phones away (other coarticulations), the one rendition
    looked atypical, and dubbing footage with its own audio replaced its own mouth by another
    context's (``python -m bench.composite --parts identity``). For any other speech the fit
    class is the better consensus, even where the subject has the exact five phones: a mean of
    few renditions is a noisy one (measured: docs/selection.md).
    """
    first, first_d_p = best[:count], d_p[:count]
    if same is not None and same[:count].any():
        return first[same[:count]]
    return first[first_d_p <= first_d_p.min() + margin]


class _CandidateFinder:
    """The usable clips of least ``D_p + beta * D_t`` for a target position.

    D_p depends only on a clip's five context phones, and many clips share them (the same words
    said again), so it is computed once per distinct context and per distinct target context.
    Since ``D_t >= 0``, a clip whose D_p alone exceeds the ``k``-th best per-clip cost cannot be
    among the ``k`` best, which bounds the clips whose D_t is needed.
    """

    def __init__(self, subject: Subject, k: int, beta: float):
        table = subject.clips
        pool = np.flatnonzero(table.usable)
        if len(pool) == 0:
            raise SubjectError(f"{subject.root}: no clip of this subject has a usable face in all its frames; "
                               "rebuild it from footage where the face is visible")
        self.k, self.beta = min(k, len(pool)), beta
        self.seconds = centre_seconds(subject)
        self.contexts, inverse = np.unique(table.phones[pool], axis=0, return_inverse=True)
        inverse = inverse.ravel()
        self.members = pool[np.argsort(inverse, kind="stable")]  # clips grouped by context, in clip order
        self.starts = np.concatenate([[0], np.cumsum(np.bincount(inverse, minlength=len(self.contexts)))])
        self._by_context: dict[bytes, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def _ranked_contexts(self, target: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Contexts in order of D_p, their D_p and the cumulative clip count."""
        key = target.tobytes()
        if key not in self._by_context:
            d_p = context_distance(self.contexts, target)
            order = np.argsort(d_p, kind="stable")
            self._by_context[key] = (order, d_p[order], np.cumsum(self.starts[order + 1] - self.starts[order]))
        return self._by_context[key]

    def best(self, target: np.ndarray, duration: float) -> np.ndarray:
        """``int64[k]`` clips of least per-clip cost, best first (ties: table order, so the result
        does not depend on how the contexts happen to be ranked)."""
        order, d_p, counts = self._ranked_contexts(target)
        enough = int(np.searchsorted(counts, self.k)) + 1  # contexts holding at least k clips
        bound = self._costs(order[:enough], d_p[:enough], duration)[1]
        bound = np.partition(bound, self.k - 1)[self.k - 1]
        reach = max(enough, int(np.searchsorted(d_p, bound, side="right")))
        clips, cost = self._costs(order[:reach], d_p[:reach], duration)
        return clips[np.lexsort((clips, cost))[: self.k]]

    def _costs(self, contexts: np.ndarray, d_p: np.ndarray, duration: float) -> tuple[np.ndarray, np.ndarray]:
        """The clips of ``contexts`` and their per-clip cost (``d_p`` is the contexts')."""
        sizes = self.starts[contexts + 1] - self.starts[contexts]
        ends = np.cumsum(sizes)
        rows = np.arange(ends[-1]) + np.repeat(self.starts[contexts] - (ends - sizes), sizes)
        clips = self.members[rows]
        return clips, np.repeat(d_p, sizes) + self.beta * stretch(self.seconds[clips], duration)


def _targets(subject: Subject, segmentation: Segmentation, beta: float, candidates: int, consensus: int,
             margin: float, exact_run: int | None) -> _Targets:
    if not segmentation.phones and segmentation.duration <= 0:
        raise NoSpeechError("the audio is empty (no phones, zero length); give audio with speech in it")
    timeline = phone_timeline(segmentation)
    target = contexts(timeline.labels)
    durations = np.diff(timeline.bounds)
    finder = _CandidateFinder(subject, candidates, beta)
    best = [finder.best(target[t], durations[t]) for t in range(len(target))]
    centre = _scaled_lips(subject)[:, 1]
    phones = subject.clips.phones
    d_p = [context_distance(phones[clips], target[t]) for t, clips in enumerate(best)]
    same = [None if exact_run is None else
            same_speech(phones, subject.clips.video, clips, d <= EXACT_CONTEXT, target, t, exact_run)
            for t, (clips, d) in enumerate(zip(best, d_p))]
    means = np.stack([centre[consensus_members(clips, d, consensus, margin, s)].mean(axis=0)
                      for clips, d, s in zip(best, d_p, same)]).astype(np.float32)
    return _Targets(timeline, target, durations, best, d_p, means)


# ------------------------------------------------------------------------------------ selection

def evaluate(subject: Subject, segmentation: Segmentation, clips: np.ndarray, *, alpha: float = DEFAULT_ALPHA,
             beta: float = DEFAULT_BETA, gamma: float = DEFAULT_GAMMA, candidates: int = DEFAULT_CANDIDATES,
             consensus: int = CONSENSUS_CLIPS, margin: float = CONSENSUS_MARGIN,
             exact_run: int | None = EXACT_RUN) -> Selection:
    """The :class:`Selection` of a given clip sequence: its distances and fallbacks.

    For any sequence, e.g. a baseline (random clips) or a hand-made one; :func:`select` returns
    the sequence of least cost (the keywords are :func:`select`'s).
    """
    _check_settings(alpha, beta, gamma, candidates, consensus, margin)
    targets = _targets(subject, segmentation, beta, candidates, consensus, margin, exact_run)
    return _scored(subject, targets, clips, alpha, beta, gamma)


def _check_settings(alpha: float, beta: float, gamma: float, candidates: int, consensus: int, margin: float) -> None:
    """Refuse, before any work, settings the search is not defined for (the candidate finder's
    bound needs ``beta >= 0``; negative weights would reward distance)."""
    if not 0.0 <= alpha <= 1.0:
        raise ValueError(f"alpha must lie in [0, 1], not {alpha}")
    for name, value in (("beta", beta), ("gamma", gamma), ("margin", margin)):
        if not value >= 0.0:
            raise ValueError(f"{name} must be at least 0, not {value}")
    for name, value in (("candidates", candidates), ("consensus", consensus)):
        if value < 1:
            raise ValueError(f"{name} must count at least one clip, not {value}")


def _scored(subject: Subject, targets: _Targets, clips: np.ndarray, alpha: float, beta: float,
            gamma: float, pose: Pose | None = None, delta: float = 0.0) -> Selection:
    clips = np.asarray(clips, dtype=np.int64)
    if len(clips) != len(targets.contexts):
        raise ValueError(f"{len(clips)} clips for {len(targets.contexts)} target positions")
    table = subject.clips
    lips = _scaled_lips(subject)
    overlap = _overlap_weights(targets.durations)
    d_s = np.zeros(len(clips), dtype=np.float32)
    d_s[1:] = np.linalg.norm(overlap_vectors(lips[clips[:-1]], "right", overlap)
                             - overlap_vectors(lips[clips[1:]], "left", overlap), axis=1)
    target_codes = _triphone_codes(targets.contexts)
    return Selection(
        timeline=targets.timeline, contexts=targets.contexts, clips=clips,
        d_p=context_distance(table.phones[clips], targets.contexts), d_s=d_s,
        d_t=stretch(centre_seconds(subject)[clips], targets.durations), d_c=consensus_distance(lips[clips, 1], targets.consensus),
        fallback=_triphone_codes(table.phones[clips]) != target_codes,
        available=np.isin(target_codes, _triphone_codes(table.phones[table.usable])),
        alpha=float(alpha), beta=float(beta), gamma=float(gamma),
        d_v=None if pose is None else pose_distance(pose.clip_yaw[clips], pose.target_yaw),
        delta=float(delta) if pose is not None else 0.0)


def select(subject: Subject, segmentation: Segmentation, *, alpha: float = DEFAULT_ALPHA,
           beta: float = DEFAULT_BETA, gamma: float = DEFAULT_GAMMA, candidates: int = DEFAULT_CANDIDATES,
           consensus: int = CONSENSUS_CLIPS, margin: float = CONSENSUS_MARGIN, exact_run: int | None = EXACT_RUN,
           pose: Pose | None = None, delta: float = DEFAULT_DELTA) -> Selection:
    """Choose the clip sequence minimising ``alpha * (D_p + beta * D_t + gamma * D_c) + (1 - alpha) * D_s``.

    Parameters
    ----------
    subject
        The subject database (only its usable clips are candidates).
    segmentation
        Phones of the new audio.
    alpha
        In [0, 1]: the weight of the per-clip cost against the lip-shape continuity D_s
        (1: each position on its own).
    beta, gamma
        Weights of the stretch term D_t and the consensus term D_c next to D_p (0 and 0: the
        paper's cost).
    candidates
        Clips kept per position (the pruning that keeps the search linear).
    consensus, margin, exact_run
        The best-fitting candidates considered for a position's consensus (at most ``candidates``
        count), how far above the best of them in D_p a clip may lie to count, and how many
        consecutive target positions the footage of a rendition of the exact context must say for
        such renditions alone to count (:func:`consensus_members`, :func:`same_speech`;
        ``margin=1`` counts them all, as D_p lies in [0, 1]; ``exact_run=1``: any rendition of the
        exact five phones, None: the fit class always).
    pose, delta
        The background's head turn per position and the clips' (:class:`Pose`), and the weight
        of their distance D_v (:func:`pose_distance`) in the per-clip cost; None: no pose term.

    Returns
    -------
    Selection
        One chosen clip per target triphone, with its distances and fallback flags.

    Raises
    ------
    NoSpeechError
        When the segmentation has no phones at all (empty audio).
    SubjectError
        When the subject has no usable clip.
    ValueError
        A weight or count outside its range (``alpha`` not in [0, 1], ``candidates < 1``, ...).

    Examples
    --------
    A subject built by :func:`rewrite.pipeline.build_subject` and new speech (footage needed):

    >>> from rewrite.audio import segment
    >>> from rewrite.select import select
    >>> from rewrite.subject import Subject
    >>> subject = Subject.load("subject/")  # doctest: +SKIP
    >>> chosen = select(subject, segment("new.wav", "bin blue at f two now"))  # doctest: +SKIP
    >>> len(chosen) > 0, chosen.clips.dtype  # doctest: +SKIP
    (True, dtype('int64'))
    """
    _check_settings(alpha, beta, gamma, candidates, consensus, margin)
    targets = _targets(subject, segmentation, beta, candidates, consensus, margin, exact_run)
    table = subject.clips
    lips = _scaled_lips(subject)
    overlap = _overlap_weights(targets.durations)
    successor = table.successors()
    seconds = centre_seconds(subject)
    candidate = np.zeros(len(table), dtype=bool)  # scratch: the current position's candidates

    sets: list[np.ndarray] = []
    back: list[np.ndarray] = []
    cost = np.zeros(0)
    for t, (best, d_p) in enumerate(zip(targets.candidates, targets.candidate_d_p)):
        if t > 0:  # natural successors of the previous candidates that fit as well as the worst kept
            follow = successor[sets[-1]]  # distinct, since successor is one-to-one
            follow = follow[follow >= 0]
            candidate[best] = True
            follow = np.sort(follow[table.usable[follow] & ~candidate[follow]])
            candidate[best] = False
            follow_d_p = context_distance(table.phones[follow], targets.contexts[t])
            keep = follow_d_p <= d_p.max()
            best, d_p = np.concatenate([best, follow[keep]]), np.concatenate([d_p, follow_d_p[keep]])
        per_clip = (d_p + beta * stretch(seconds[best], targets.durations[t])
                    + gamma * consensus_distance(lips[best, 1], targets.consensus[t]))
        if pose is not None:
            per_clip = per_clip + delta * pose_distance(pose.clip_yaw[best], pose.target_yaw[t])
        if t == 0:
            cost = alpha * per_clip
            back.append(np.full(len(best), -1))
        else:
            d_s = lip_shape_distance(overlap_vectors(lips[sets[-1]], "right", overlap[t - 1]),
                                     overlap_vectors(lips[best], "left", overlap[t - 1]))  # (I, J)
            total = cost[:, None] + (1 - alpha) * d_s
            arg = np.argmin(total, axis=0)
            cost = total[arg, np.arange(len(best))] + alpha * per_clip
            back.append(arg)
        sets.append(best)

    path = np.empty(len(sets), dtype=np.int64)
    path[-1] = int(np.argmin(cost))
    for t in range(len(sets) - 1, 0, -1):
        path[t - 1] = back[t][path[t]]
    chosen = np.array([sets[t][path[t]] for t in range(len(sets))], dtype=np.int64)
    return _scored(subject, targets, chosen, alpha, beta, gamma, pose, delta)
