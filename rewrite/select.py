"""Stage 4: choose one triphone clip of the subject for every phone of the new audio.

Video Rewrite's selection (Bregler, Covell & Slaney 1997, section 4.1) minimises, over the
sequence of target triphones, ``alpha * D_p + (1 - alpha) * D_s``:

* ``D_p`` (phoneme context, :func:`rewrite.subject.visemes.context_distance`) says how well a
  clip's phones fit the target's: 0 for the same five phones, larger the more visemes differ.
* ``D_s`` (lip shape, :func:`lip_shape_distance`) says how well two consecutive clips agree where
  they overlap: clips for ``T-IY-P`` and ``IY-P-AA`` both show ``IY`` and ``P``, and their lip
  vectors there should match, or the mouth will jump when one is blended into the next.

The search is a Viterbi pass over pruned candidate sets: at each position the ``candidates`` clips
of lowest D_p, plus the natural successors (the next clip of the same footage) of the previous
position's candidates when they fit as well as the worst kept candidate. The successors make
stretches of real footage available as a whole (their D_s is exactly 0), which is what lets the
search reproduce a sentence the subject actually said. The work per position is bounded, so the
cost grows linearly with the length of the audio.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rewrite.audio.segmentation import Segmentation
from rewrite.errors import NoSpeechError, SubjectError
from rewrite.subject.clips import PhoneTimeline, contexts, phone_timeline
from rewrite.subject.database import Subject
from rewrite.subject.visemes import PHONES, context_distance

DEFAULT_ALPHA = 0.5
"""Weight of D_p against D_s; chosen by ``bench/reconstruct.py --alpha-sweep`` (docs/selection.md)."""

DEFAULT_CANDIDATES = 24
"""Clips kept per position by D_p before the DP (plus at most as many natural successors)."""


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
    fallback
        ``bool[T]``: the chosen clip's triphone is not the target triphone.
    available
        ``bool[T]``: the subject has a usable clip of the target triphone at all (a fallback where
        this is False was forced; one where it is True was the lip-shape trade-off).
    alpha
        The weight used.
    """

    timeline: PhoneTimeline
    contexts: np.ndarray
    clips: np.ndarray
    d_p: np.ndarray
    d_s: np.ndarray
    fallback: np.ndarray
    available: np.ndarray
    alpha: float

    def __len__(self) -> int:
        return len(self.clips)

    @property
    def cost(self) -> float:
        """The minimised total ``sum(alpha * d_p + (1 - alpha) * d_s)``."""
        return float(np.sum(self.alpha * self.d_p + (1 - self.alpha) * self.d_s))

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
                "d_p": round(float(self.d_p[t]), 4),
                "d_s": round(float(self.d_s[t]), 4),
                "fallback": bool(self.fallback[t]),
                "available": bool(self.available[t]),
            })
        return out


def lip_shape_distance(previous: np.ndarray, following: np.ndarray, overlap_weights: np.ndarray) -> np.ndarray:
    """D_s of consecutive candidates, over the two phones they share.

    Parameters
    ----------
    previous
        ``float[..., 3, S, 4]`` lip samples (left, centre, right phone) of candidates for position
        ``t - 1``, in units of the subject's lip scale.
    following
        ``float[..., 3, S, 4]`` the same for position ``t``; broadcast against ``previous``
        (``previous[:, None]`` and ``following[None]`` give all pairs).
    overlap_weights
        ``float[..., 2]`` weights of the two shared phones (target phones ``t - 1`` and ``t``): the
        target durations, so that a long phone counts for more of the visible mismatch.

    Returns
    -------
    float32[...]
        Weighted mean over the shared samples of the Euclidean distance between the two
        candidates' 4-element lip vectors: the previous clip's centre and right phones against the
        following clip's left and centre phones, sample by sample.
    """
    per_sample = np.sqrt(np.sum((previous[..., 1:3, :, :] - following[..., 0:2, :, :]) ** 2, axis=-1))  # (..., 2, S)
    return np.sum(per_sample.mean(axis=-1) * overlap_weights, axis=-1).astype(np.float32)


def _triphone_codes(phones: np.ndarray) -> np.ndarray:
    """An integer per (left, centre, right) triple of ``int[..., 5]`` contexts."""
    n = len(PHONES)
    p = phones.astype(np.int64)
    return (p[..., 1] * n + p[..., 2]) * n + p[..., 3]


class _CandidateFinder:
    """The best clips by D_p for a target context, cached per distinct context."""

    def __init__(self, phones: np.ndarray, pool: np.ndarray, k: int):
        self.phones, self.pool, self.k = phones, pool, min(k, len(pool))
        self.pool_phones = phones[pool]
        self.cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def best(self, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = target.tobytes()
        hit = self.cache.get(key)
        if hit is None:
            d_p = context_distance(self.pool_phones, target)
            top = np.argpartition(d_p, self.k - 1)[: self.k] if self.k < len(d_p) else np.arange(len(d_p))
            order = np.lexsort((top, d_p[top]))
            hit = self.cache[key] = (self.pool[top[order]], d_p[top[order]])
        return hit


def _target(segmentation: Segmentation) -> tuple[PhoneTimeline, np.ndarray]:
    if not segmentation.phones and segmentation.duration <= 0:
        raise NoSpeechError("the audio is empty (no phones, zero length); give audio with speech in it")
    timeline = phone_timeline(segmentation)
    return timeline, contexts(timeline.labels)


def _overlap_weights(durations: np.ndarray) -> np.ndarray:
    """``float[T - 1, 2]``: weights of target phones ``t - 1`` and ``t`` in the overlap of the clips
    at positions ``t - 1`` and ``t``, for every ``t >= 1`` (proportional to duration)."""
    shared = np.stack([durations[:-1], durations[1:]], axis=1)
    total = shared.sum(axis=1, keepdims=True)
    return np.where(total > 0, shared / np.where(total > 0, total, 1), 0.5)


def _scaled_lips(subject: Subject) -> np.ndarray:
    """Clip lip samples in units of the subject's lip spread, so the four components weigh alike."""
    return subject.clips.lip / subject.lip_scale


def evaluate(subject: Subject, segmentation: Segmentation, clips: np.ndarray, *, alpha: float = DEFAULT_ALPHA) -> Selection:
    """The :class:`Selection` of a given clip sequence: its D_p, D_s and fallbacks.

    For any sequence, e.g. a baseline (random clips) or a hand-made one; :func:`select` returns
    the sequence of least cost.
    """
    timeline, target = _target(segmentation)
    clips = np.asarray(clips, dtype=np.int64)
    if len(clips) != len(target):
        raise ValueError(f"{len(clips)} clips for {len(target)} target positions")
    table = subject.clips
    d_p = context_distance(table.phones[clips], target)
    lips = _scaled_lips(subject)
    d_s = np.zeros(len(clips), dtype=np.float32)
    d_s[1:] = lip_shape_distance(lips[clips[:-1]], lips[clips[1:]], _overlap_weights(np.diff(timeline.bounds)))
    pool = np.flatnonzero(table.usable)
    target_codes = _triphone_codes(target)
    fallback = _triphone_codes(table.phones[clips]) != target_codes
    available = np.isin(target_codes, _triphone_codes(table.phones[pool]))
    return Selection(timeline, target, clips, d_p, d_s, fallback, available, float(alpha))


def select(subject: Subject, segmentation: Segmentation, *, alpha: float = DEFAULT_ALPHA,
           candidates: int = DEFAULT_CANDIDATES) -> Selection:
    """Choose the clip sequence minimising ``alpha * D_p + (1 - alpha) * D_s``.

    Parameters
    ----------
    subject
        The subject database (only its usable clips are candidates).
    segmentation
        Phones of the new audio.
    alpha
        In [0, 1]: 1 ranks by phoneme context alone, 0 by lip-shape continuity alone.
    candidates
        Clips kept per position by D_p (the pruning that keeps the search linear).

    Raises
    ------
    NoSpeechError
        When the segmentation has no phones at all (empty audio).
    SubjectError
        When the subject has no usable clip.
    """
    if not 0.0 <= alpha <= 1.0:
        raise ValueError(f"alpha must lie in [0, 1], not {alpha}")
    timeline, target = _target(segmentation)
    table = subject.clips
    pool = np.flatnonzero(table.usable)
    if len(pool) == 0:
        raise SubjectError(f"{subject.root}: no clip of this subject has a usable face in all its frames; "
                           "rebuild it from footage where the face is visible")
    overlap = _overlap_weights(np.diff(timeline.bounds))
    lips = _scaled_lips(subject)
    finder = _CandidateFinder(table.phones, pool, candidates)
    successor = table.successors()

    sets: list[np.ndarray] = []
    back: list[np.ndarray] = []
    cost = np.zeros(0)
    for t in range(len(target)):
        best, best_d_p = finder.best(target[t])
        if t > 0:
            follow = successor[sets[-1]]
            follow = np.setdiff1d(follow[follow >= 0], best)
            if len(follow):
                follow_d_p = context_distance(table.phones[follow], target[t])
                keep = follow_d_p <= best_d_p[-1]
                best = np.concatenate([best, follow[keep]])
                best_d_p = np.concatenate([best_d_p, follow_d_p[keep]])
        if t == 0:
            cost = alpha * best_d_p
            back.append(np.full(len(best), -1))
        else:
            d_s = lip_shape_distance(lips[sets[-1]][:, None], lips[best][None], overlap[t - 1])  # (I, J)
            total = cost[:, None] + (1 - alpha) * d_s
            arg = np.argmin(total, axis=0)
            cost = total[arg, np.arange(len(best))] + alpha * best_d_p
            back.append(arg)
        sets.append(best)

    path = np.empty(len(target), dtype=np.int64)
    path[-1] = int(np.argmin(cost))
    for t in range(len(target) - 1, 0, -1):
        path[t - 1] = back[t][path[t]]
    chosen = np.array([sets[t][path[t]] for t in range(len(target))], dtype=np.int64)
    return evaluate(subject, segmentation, chosen, alpha=alpha)
