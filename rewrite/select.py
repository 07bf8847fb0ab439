"""Stage 4: choose one triphone clip of the subject for every phone of the new audio.

Video Rewrite's selection (Bregler, Covell & Slaney 1997, section 4.1) minimises, over the
sequence of target triphones, ``alpha * D_p + (1 - alpha) * D_s``:

* ``D_p`` (phoneme context, :func:`rewrite.subject.visemes.context_distance`) says how well a
  clip's phones fit the target's: 0 for the same five phones, larger the more visemes differ.
* ``D_s`` (lip shape, :func:`lip_shape_distance`) says how well two consecutive clips agree where
  they overlap: clips for ``T-IY-P`` and ``IY-P-AA`` both show ``IY`` and ``P``, and their lip
  vectors there should match, or the mouth will jump when one is blended into the next.

One addition to the paper, measured: the per-clip cost also counts how far the clip's centre
phone must be stretched, ``D_t = |log(source duration / target duration)|`` (a clip said at
another speaking rate moves its mouth differently), weighted by ``beta`` inside the phoneme term:
``alpha * (D_p + beta * D_t) + (1 - alpha) * D_s``. With ``beta = 0`` the cost is the paper's.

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

DEFAULT_ALPHA = 0.95
"""Weight of D_p against D_s: the best mean inner-lip correlation on the validation clips of
``bench/reconstruct.py`` with ``DEFAULT_BETA`` (the curve is in docs/selection.md)."""

DEFAULT_BETA = 0.2
"""Weight of the stretch term D_t next to D_p: on the GRID validation clips it raises the mean
inner-lip correlation from 0.86 to 0.88 at alpha 0.9 (0.1-0.4 all help; docs/selection.md)."""

STRETCH_FLOOR = 0.01
"""Seconds added to both durations in D_t, so that zero-length edge phones compare finitely."""

DEFAULT_CANDIDATES = 64
"""Clips kept per position by D_p before the DP (plus at most as many natural successors): on the
GRID subject 64 reconstructs better than 8 or 24 and as well as 128 or 256 (docs/selection.md)."""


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
    fallback
        ``bool[T]``: the chosen clip's triphone is not the target triphone.
    available
        ``bool[T]``: the subject has a usable clip of the target triphone at all (a fallback where
        this is False was forced; one where it is True was the lip-shape trade-off).
    alpha, beta
        The weights used.
    """

    timeline: PhoneTimeline
    contexts: np.ndarray
    clips: np.ndarray
    d_p: np.ndarray
    d_s: np.ndarray
    d_t: np.ndarray
    fallback: np.ndarray
    available: np.ndarray
    alpha: float
    beta: float

    def __len__(self) -> int:
        return len(self.clips)

    @property
    def cost(self) -> float:
        """The minimised total ``sum(alpha * (d_p + beta * d_t) + (1 - alpha) * d_s)``."""
        return float(np.sum(self.alpha * (self.d_p + self.beta * self.d_t) + (1 - self.alpha) * self.d_s))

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
                "d_t": round(float(self.d_t[t]), 4),
                "fallback": bool(self.fallback[t]),
                "available": bool(self.available[t]),
            })
        return out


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
    difference = previous[:, None, :] - following[None, :, :]
    return np.sqrt(np.einsum("ijv,ijv->ij", difference, difference)).astype(np.float32)


def _triphone_codes(phones: np.ndarray) -> np.ndarray:
    """An integer per (left, centre, right) triple of ``int[..., 5]`` contexts."""
    n = len(PHONES)
    p = phones.astype(np.int64)
    return (p[..., 1] * n + p[..., 2]) * n + p[..., 3]


class _CandidateFinder:
    """The ``k`` clips of lowest D_p for a target context.

    D_p depends only on a clip's five context phones, and many clips share them (the same words
    said again), so it is computed once per distinct context and per distinct target.
    """

    def __init__(self, phones: np.ndarray, pool: np.ndarray, k: int):
        self.k = min(k, len(pool))
        self.contexts, inverse = np.unique(phones[pool], axis=0, return_inverse=True)
        inverse = inverse.ravel()
        grouped = np.argsort(inverse, kind="stable")
        self.members = pool[grouped]  # clips grouped by context, in clip order within a group
        self.starts = np.concatenate([[0], np.cumsum(np.bincount(inverse, minlength=len(self.contexts)))])
        self.cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}

    def best(self, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = target.tobytes()
        hit = self.cache.get(key)
        if hit is None:
            d_p = context_distance(self.contexts, target)
            order = np.argsort(d_p, kind="stable")
            sizes = self.starts[order + 1] - self.starts[order]
            needed = int(np.searchsorted(np.cumsum(sizes), self.k)) + 1
            chosen = order[:needed]
            clips = np.concatenate([self.members[self.starts[c]:self.starts[c + 1]] for c in chosen])[: self.k]
            values = np.repeat(d_p[chosen], sizes[:needed])[: self.k]
            hit = self.cache[key] = (clips, values)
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


def stretch(subject: Subject, clips: np.ndarray, target_durations: np.ndarray) -> np.ndarray:
    """D_t: ``|log|`` of the ratio of each clip's centre-phone duration to the target's (broadcast)."""
    table = subject.clips
    fps = subject.video_fps[table.video[clips]]
    source = (table.bounds[clips, 2] - table.bounds[clips, 1]) / fps
    return np.abs(np.log((source + STRETCH_FLOOR) / (target_durations + STRETCH_FLOOR))).astype(np.float32)


def evaluate(subject: Subject, segmentation: Segmentation, clips: np.ndarray, *, alpha: float = DEFAULT_ALPHA,
             beta: float = DEFAULT_BETA) -> Selection:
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
    overlap = _overlap_weights(np.diff(timeline.bounds))
    previous = overlap_vectors(lips[clips[:-1]], "right", overlap)
    following = overlap_vectors(lips[clips[1:]], "left", overlap)
    d_s = np.zeros(len(clips), dtype=np.float32)
    d_s[1:] = np.sqrt(np.sum((previous - following) ** 2, axis=1))
    pool = np.flatnonzero(table.usable)
    target_codes = _triphone_codes(target)
    fallback = _triphone_codes(table.phones[clips]) != target_codes
    available = np.isin(target_codes, _triphone_codes(table.phones[pool]))
    d_t = stretch(subject, clips, np.diff(timeline.bounds))
    return Selection(timeline, target, clips, d_p, d_s, d_t, fallback, available, float(alpha), float(beta))


def select(subject: Subject, segmentation: Segmentation, *, alpha: float = DEFAULT_ALPHA,
           beta: float = DEFAULT_BETA, candidates: int = DEFAULT_CANDIDATES) -> Selection:
    """Choose the clip sequence minimising ``alpha * (D_p + beta * D_t) + (1 - alpha) * D_s``.

    Parameters
    ----------
    subject
        The subject database (only its usable clips are candidates).
    segmentation
        Phones of the new audio.
    alpha
        In [0, 1]: 1 ranks by phoneme context alone, 0 by lip-shape continuity alone.
    beta
        Weight of the stretch term D_t next to D_p (0: the paper's cost).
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
    durations = np.diff(timeline.bounds)
    overlap = _overlap_weights(durations)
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
            follow = follow[(follow >= 0) & ~(follow[:, None] == best[None, :]).any(axis=1)]
            if len(follow):
                follow_d_p = context_distance(table.phones[follow], target[t])
                keep = follow_d_p <= best_d_p[-1]
                best = np.concatenate([best, follow[keep]])
                best_d_p = np.concatenate([best_d_p, follow_d_p[keep]])
        local = best_d_p + beta * stretch(subject, best, durations[t])
        if t == 0:
            cost = alpha * local
            back.append(np.full(len(best), -1))
        else:
            d_s = lip_shape_distance(overlap_vectors(lips[sets[-1]], "right", overlap[t - 1]),
                                     overlap_vectors(lips[best], "left", overlap[t - 1]))  # (I, J)
            total = cost[:, None] + (1 - alpha) * d_s
            arg = np.argmin(total, axis=0)
            cost = total[arg, np.arange(len(best))] + alpha * local
            back.append(arg)
        sets.append(best)

    path = np.empty(len(target), dtype=np.int64)
    path[-1] = int(np.argmin(cost))
    for t in range(len(target) - 1, 0, -1):
        path[t - 1] = back[t][path[t]]
    chosen = np.array([sets[t][path[t]] for t in range(len(target))], dtype=np.int64)
    return evaluate(subject, segmentation, chosen, alpha=alpha, beta=beta)
