"""Phone timelines and triphone clips as arrays: the pure functions under the subject database.

Both sides of Video Rewrite see speech as a *phone timeline*: contiguous phones with boundaries,
silence included. The footage's timeline is cut into triphone clips (one per phone, spanning it
and its two neighbours); the new audio's timeline is what the clips are stretched onto. Keeping
one definition for both makes "the same sentence" produce the same clips and the same targets.

Time inside a clip is addressed per phone: a phone spanning frames ``[a, b)`` (fractional frame
positions, ``time * fps``) maps a relative position ``u`` in [0, 1] to the source frame
``floor(a + u * (b - a))``, clamped into the phone. :func:`frame_at` is that rule; selection
(lip samples for D_s) and time alignment (the frames shown) both use it, so what D_s compares is
what will be shown.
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


def frame_at(start: np.ndarray, end: np.ndarray, u: np.ndarray, n_frames: np.ndarray | int) -> np.ndarray:
    """Source frame shown at relative position ``u`` of a phone spanning frames ``[start, end)``.

    ``start``/``end`` are fractional frame positions (``seconds * fps``); the frame whose interval
    contains the mapped position is returned, clamped into the phone and into ``[0, n_frames)``.
    All arguments broadcast.
    """
    start = np.asarray(start, dtype=np.float64)
    end = np.asarray(end, dtype=np.float64)
    position = start + np.asarray(u, dtype=np.float64) * (end - start)
    first = np.floor(start)
    last = np.maximum(first, np.ceil(end) - 1)
    frame = np.clip(np.floor(position), first, last)
    return np.clip(frame, 0, np.asarray(n_frames) - 1).astype(np.int64)


def sample_positions(samples: int = SAMPLES_PER_PHONE) -> np.ndarray:
    """Relative positions of the lip samples inside a phone: interval midpoints of ``samples`` parts."""
    return (np.arange(samples) + 0.5) / samples


def clip_sample_frames(frame_bounds: np.ndarray, n_frames: np.ndarray | int,
                       samples: int = SAMPLES_PER_PHONE) -> np.ndarray:
    """``int64[C, 3, samples]`` local frames sampled in each clip's left, centre and right phone.

    Parameters
    ----------
    frame_bounds
        ``float[C, 4]`` clip boundaries in fractional frames (:func:`clip_bounds` times fps).
    n_frames
        Frames of each clip's video (scalar or ``int[C]``).
    """
    u = sample_positions(samples)
    starts = frame_bounds[:, :3, None]
    ends = frame_bounds[:, 1:, None]
    return frame_at(starts, ends, u[None, None, :], np.asarray(n_frames)[..., None, None]
                    if np.ndim(n_frames) else n_frames)
