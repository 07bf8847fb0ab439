"""Bring your own timing: an alignment file made elsewhere, checked against its audio.

Professional users often have the phone timing of a line already (the Montreal Forced Aligner,
Praat, their own aligner). :func:`read_alignment` reads it (TextGrid or JSON, any phone alphabet
:mod:`rewrite.audio.phones` knows: see :func:`rewrite.audio.segmentation.read`) and makes it a
:class:`Segmentation` of the audio as the aligner would have: phones tiling ``[0, duration]``
(gaps and the ends filled with ``sil``), after checking that it is the timing of that audio.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from rewrite.audio.phones import SIL, SP
from rewrite.audio.segmentation import TIME_TOLERANCE, Interval, Segmentation, SegmentationError, read

DURATION_TOLERANCE = 0.25
"""Seconds by which an alignment may end after the audio (decoders pad or trim a few frames:
AAC priming, a video's last frame) before it is refused as the timing of another recording."""


def read_alignment(path: str | os.PathLike, audio: str | os.PathLike | np.ndarray | float) -> Segmentation:
    """The alignment in ``path`` as the segmentation of ``audio``.

    Parameters
    ----------
    path
        A ``.TextGrid`` (tiers ``words`` and ``phones``) or ``.json`` (:meth:`Segmentation.write`).
    audio
        The audio it times: a media file, a 16 kHz waveform, or its duration in seconds.

    Raises
    ------
    SegmentationError
        The file is unreadable, has no phones, or does not fit the audio (its phones run past
        the audio's end, or it leaves most of the audio untimed).
    """
    path = Path(path)
    given = read(path)
    duration = _duration(audio)
    if not given.phones:
        raise SegmentationError(f"{path}: has no phone intervals; the dub needs phone timing: export the phone tier "
                                "too (a tier named 'phones'), or give a transcript instead of an alignment")
    end = given.phones[-1].end
    if end > duration + DURATION_TOLERANCE:
        raise SegmentationError(f"{path}: its phones run to {end:.2f} s but the audio lasts {duration:.2f} s; "
                                "is it the alignment of this audio? align the same file (not a longer take or another edit)")
    speech = [p for p in given.phones if p.label not in (SIL, SP)]
    if speech and speech[-1].end < 0.5 * duration - DURATION_TOLERANCE:
        raise SegmentationError(f"{path}: its speech ends at {speech[-1].end:.2f} s, before the middle of the audio "
                                f"({duration:.2f} s); is it the alignment of this audio? align the whole recording")
    return Segmentation(_fit(given.words, duration), _tile(_fit(given.phones, duration), duration), duration,
                        guessed_words=given.guessed_words, warnings=given.warnings)


def _duration(audio: str | os.PathLike | np.ndarray | float) -> float:
    if isinstance(audio, (int, float)):
        return float(audio)
    if isinstance(audio, np.ndarray):
        return audio.shape[0] / 16000
    from rewrite.media import load_audio

    return load_audio(Path(audio), sr=16000).shape[0] / 16000


def _fit(intervals: list[Interval], duration: float) -> list[Interval]:
    """Intervals clipped to ``[0, duration]`` (those wholly beyond it dropped)."""
    out = []
    for iv in intervals:
        end = min(iv.end, duration)
        if end > iv.start + TIME_TOLERANCE:
            out.append(Interval(iv.label, iv.start, end, iv.score))
    return out


def _tile(phones: list[Interval], duration: float) -> list[Interval]:
    """``phones`` with every gap, and the time before the first and after the last, as ``sil``."""
    out: list[Interval] = []
    t = 0.0
    for p in phones + [Interval(SIL, duration, duration)]:
        if p.start > t + TIME_TOLERANCE:
            out.append(Interval(SIL, t, p.start))
        if p.end > max(t, p.start):
            out.append(Interval(p.label, max(t, p.start), p.end, p.score))
        t = max(t, p.end)
    return out
