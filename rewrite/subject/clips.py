"""Phone timelines and triphone clips as arrays: the pure functions under the subject database.

Both sides of Video Rewrite see speech as a *phone timeline*: contiguous phones with boundaries,
silence included. The footage's timeline is cut into triphone clips (one per phone, spanning it
and its two neighbours); the new audio's timeline is what the clips are stretched onto. Keeping
one definition for both makes "the same sentence" produce the same clips and the same targets.

Time inside a clip is addressed per phone: a phone spanning frames ``[a, b)`` (fractional frame
positions, ``time * fps``) maps a relative position ``u`` in [0, 1] to the source position
``a + u * (b - a)``, which falls between the middles of two consecutive frames; the clip is
resampled there by linear interpolation of those two frames, staying inside the phone.
:func:`frames_around` is that rule; selection (lip samples for D_s) and time alignment (the frames
shown) both use it, so what D_s compares is what will be shown. Across a shot cut the rule is
refined by :class:`Shots`: each side of the cut is shown from its own shot, never a blend of both.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rewrite.audio.phones import SIL, SP
from rewrite.audio.segmentation import Segmentation
from rewrite.subject.visemes import phone_index

MIN_GAP = 0.02
"""Seconds: a gap between two phone intervals longer than this becomes a ``sil`` phone; a shorter
one is split between its neighbours (aligners leave such slivers between words)."""

CONTEXT = 5
"""Phones of context per position: the triphone plus one more on either side (the paper's D_p)."""

SAMPLES_PER_PHONE = 4
"""Lip-shape samples taken per phone of a clip for D_s (phones last 2-4 frames at 25 fps)."""


@dataclass(frozen=True)
class PhoneTimeline:
    """Contiguous phones: ``labels[i]`` spans ``[bounds[i], bounds[i + 1])`` seconds."""

    labels: tuple[str, ...]
    bounds: np.ndarray  # float64[n + 1], non-decreasing

    def __len__(self) -> int:
        return len(self.labels)

    @property
    def names(self) -> list[str]:
        """The triphone names (``"T-IY-P"``), context ``sil`` beyond the ends."""
        padded = (SIL,) + self.labels + (SIL,)
        return [f"{padded[i]}-{padded[i + 1]}-{padded[i + 2]}" for i in range(len(self.labels))]


def phone_timeline(segmentation: Segmentation) -> PhoneTimeline:
    """The contiguous phone timeline of a segmentation, covering ``[0, duration]``.

    ``sp`` becomes ``sil``; silence before the first phone, after the last and in gaps longer
    than :data:`MIN_GAP` becomes ``sil``; shorter gaps are split at their middle; neighbouring
    silences merge into one (a ``sil-sil-sil`` triphone is an artefact of labelling, not a mouth
    shape).
    """
    items: list[list] = []  # [label, start, end]

    def add(label: str, start: float, end: float) -> None:
        if end <= start:
            return
        if items and label == SIL and items[-1][0] == SIL:
            items[-1][2] = end
        else:
            items.append([label, start, end])

    t = 0.0
    for iv in segmentation.phones:
        label = SIL if iv.label == SP else iv.label
        start = max(iv.start, t)
        if start - t > MIN_GAP:
            add(SIL, t, start)
        elif items:
            middle = (t + start) / 2
            items[-1][2] = middle
            start = middle
        else:
            start = t
        add(label, start, iv.end)
        t = max(t, iv.end)
    duration = max(segmentation.duration, t)
    if duration - t > MIN_GAP or not items:
        add(SIL, t, duration)
    else:
        items[-1][2] = duration
    labels = tuple(item[0] for item in items)
    bounds = np.array([items[0][1]] + [item[2] for item in items], dtype=np.float64)
    return PhoneTimeline(labels, bounds)


def contexts(labels: tuple[str, ...] | list[str]) -> np.ndarray:
    """``int8[n, 5]`` phone indices (left2, left, centre, right, right2) of every position."""
    half = CONTEXT // 2
    padded = np.concatenate([np.full(half, phone_index([SIL])[0]), phone_index(list(labels)),
                             np.full(half, phone_index([SIL])[0])]).astype(np.int8)
    n = len(labels)
    return np.stack([padded[k:k + n] for k in range(CONTEXT)], axis=1)


def clip_bounds(bounds: np.ndarray) -> np.ndarray:
    """``float64[n, 4]``: for the clip centred on each phone, the start of its left phone, the
    start and end of its centre phone and the end of its right phone.

    At either end of a timeline the missing neighbour has zero length (its bounds coincide with
    the centre phone's), so such a clip shows its edge frame for that context phone.
    """
    starts, ends = bounds[:-1], bounds[1:]
    left = np.concatenate([starts[:1], starts[:-1]])
    right = np.concatenate([ends[1:], ends[-1:]])
    return np.stack([left, starts, ends, right], axis=1)


def frames_around(start: np.ndarray, end: np.ndarray, u: np.ndarray,
                  n_frames: np.ndarray | int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The two source frames shown at relative position ``u`` of a phone spanning ``[start, end)``.

    ``start``/``end`` are fractional frame positions (``seconds * fps``); frame ``k`` covers
    ``[k, k + 1)``, so its middle is ``k + 0.5``. The mapped position lies between the middles of
    frames ``first`` and ``second = first + 1``; ``weight`` is how far (0 shows ``first`` only). The
    position is clamped to the middles of the phone's own frames and the frames to
    ``[0, n_frames)``. All arguments broadcast.

    Returns
    -------
    first, second : int64 arrays
    weight : float64 array
        Interpolation weight of ``second``, in [0, 1).
    """
    start = np.asarray(start, dtype=np.float64)
    end = np.asarray(end, dtype=np.float64)
    lowest = np.floor(start)
    highest = np.maximum(lowest, np.ceil(end) - 1)
    position = np.clip(start + np.asarray(u, dtype=np.float64) * (end - start) - 0.5, lowest, highest)
    first = np.floor(position)
    weight = position - first
    second = np.minimum(first + 1, highest)
    last = np.asarray(n_frames) - 1
    return (np.clip(first, 0, last).astype(np.int64), np.clip(second, 0, last).astype(np.int64), weight)


@dataclass(frozen=True)
class Shots:
    """Which frame is shown in place of each frame, and the shot each frame belongs to.

    The tracker restarts at a shot cut and gives the cut's first frame no landmarks
    (``Status.SHOT_CUT``), so footage edited from takes has one frame without a face at every cut,
    and every clip spanning it would be unusable: a silence between two takes, and the phones on
    either side of it, would have no rendition of their own. Instead that frame is shown as the
    next one (the first frame of the new shot with a face), and two frames of different shots are
    never interpolated (the nearer one is shown): a clip spanning a cut shows each side from its
    own shot, real frames on both sides, and is usable.

    Attributes
    ----------
    substitute
        ``int64[N]`` the frame shown for each frame (itself, or the next frame for a cut frame
        without a face whose next frame, in the same video, has one).
    shot
        ``int64[N]`` shot number of each frame (a new one at every cut and every video's start).
    """

    substitute: np.ndarray
    shot: np.ndarray

    @classmethod
    def of(cls, present: np.ndarray, cut: np.ndarray, video: np.ndarray | None = None) -> Shots:
        """The shots of frames with face presence ``present`` and cut flags ``cut`` (``bool[N]``),
        numbered over ``video`` (``int[N]`` video of each frame; None: one video)."""
        present, cut = np.asarray(present, bool), np.asarray(cut, bool)
        n = len(present)
        index = np.arange(n, dtype=np.int64)
        starts = cut.copy()
        if video is not None and n:
            starts[1:] |= np.asarray(video)[1:] != np.asarray(video)[:-1]
        following = np.minimum(index + 1, max(n - 1, 0))
        same_shot = np.concatenate([~starts[1:], [False]]) if n else np.zeros(0, bool)
        replaced = cut & ~present & present[following] & same_shot
        return cls(np.where(replaced, following, index), np.cumsum(starts, dtype=np.int64))

    def has_face(self, present: np.ndarray) -> np.ndarray:
        """``bool[N]``: the frame shown for each frame has a face (``present`` per frame)."""
        return np.asarray(present, bool)[self.substitute]

    def shown(self, first: np.ndarray, second: np.ndarray,
              weight: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:func:`frames_around`'s frames (indices into these frames) as shown: substituted, and
        where the two lie in different shots, the nearer one alone (weight 0)."""
        first, second = self.substitute[first], self.substitute[second]
        across = self.shot[first] != self.shot[second]
        nearer = np.where(np.asarray(weight) < 0.5, first, second)
        return (np.where(across, nearer, first), np.where(across, nearer, second),
                np.where(across, 0.0, weight))


def sample_positions(samples: int = SAMPLES_PER_PHONE) -> np.ndarray:
    """Relative positions of the lip samples inside a phone: interval midpoints of ``samples`` parts."""
    return (np.arange(samples) + 0.5) / samples


def clip_sample_lips(frame_bounds: np.ndarray, lip: np.ndarray, shots: Shots,
                     samples: int = SAMPLES_PER_PHONE) -> np.ndarray:
    """``float32[C, 3, samples, 4]``: the lip vectors each clip shows in its left, centre and right
    phone at :func:`sample_positions` (interpolated as :func:`frames_around` says, across cuts as
    ``shots`` says).

    Parameters
    ----------
    frame_bounds
        ``float[C, 4]`` clip boundaries in fractional frames of one video (:func:`clip_bounds` times fps).
    lip
        ``float[N, 4]`` that video's per-frame lip vectors.
    shots
        That video's :class:`Shots`.
    """
    u = sample_positions(samples)[None, None, :]
    first, second, weight = shots.shown(*frames_around(frame_bounds[:, :3, None], frame_bounds[:, 1:, None], u,
                                                       len(lip)))
    return (lip[first] * (1 - weight[..., None]) + lip[second] * weight[..., None]).astype(np.float32)
