"""Input conditioning before analysis: a standard level, and long silence at the ends left out.

Both are independent of the acoustic model. A recording 30 dB quieter than the training speech
puts its quiet phones under the front end's power floor, and seconds of near-silence before
and after the speech dominate the per-utterance feature normalisation (CMVN); each moved words
by up to 1.5 s and 6 s on the bundled clips
(docs/decisions/2026-12-12-front-end-decoder-conditioning.md, "Robust inputs"). So a wave far
from :data:`TARGET_RMS` is scaled to it, and only the stretch from :data:`MARGIN_SECONDS` before the first
to that much after the last frame within :data:`SPEECH_DB` of the loud frames is analysed; the
times are shifted back and the cut ends reported as ``sil`` (:func:`restore_phones`).
"""

from __future__ import annotations

import numpy as np

from rewrite.audio.features import HOP, SAMPLE_RATE
from rewrite.audio.phones import SIL
from rewrite.audio.segmentation import Interval

TARGET_RMS = 0.23
"""RMS of the loud (95th percentile) 10 ms frames after scaling: the median of six GRID clips."""

LEVEL_TOLERANCE_DB = 10.0
"""Recordings within this many dB of :data:`TARGET_RMS` are left as they are: the front end is
level-invariant but for its power floor, and rescaling the GRID clips by their 1-3 dB moved
boundaries of two of 30 clips (1.4 points within 20 ms fewer)."""

SPEECH_DB = 35.0
"""Frames within this many dB of the loud frames may be speech; quieter ones at the ends are cut."""

MARGIN_SECONDS = 0.5
"""Kept around the first and last frames that may be speech (a soft onset, a closed mouth)."""


def frame_rms(wave: np.ndarray) -> np.ndarray:
    """RMS of each whole 10 ms frame."""
    frames = wave[: wave.size // HOP * HOP].reshape(-1, HOP).astype(np.float64)
    return np.sqrt(np.einsum("ij,ij->i", frames, frames) / HOP)


def speech_span(wave: np.ndarray) -> tuple[int, int]:
    """``(first, end)`` sample of the stretch worth analysing (the whole wave when nothing is cut)."""
    rms = frame_rms(wave)
    if rms.size == 0:
        return 0, wave.size
    loud = np.flatnonzero(rms >= np.percentile(rms, 95) * 10 ** (-SPEECH_DB / 20))
    margin = int(MARGIN_SECONDS * SAMPLE_RATE)
    first = max(0, int(loud[0]) * HOP - margin)
    end = min(wave.size, (int(loud[-1]) + 1) * HOP + margin)
    return first, end


def normalise_level(wave: np.ndarray) -> np.ndarray:
    """``wave`` scaled so that its loud frames have RMS :data:`TARGET_RMS`, when it is more than
    :data:`LEVEL_TOLERANCE_DB` away from it (silent: unchanged)."""
    rms = frame_rms(wave)
    loud = float(np.percentile(rms, 95)) if rms.size else 0.0
    if loud <= 0.0 or abs(20 * np.log10(loud / TARGET_RMS)) <= LEVEL_TOLERANCE_DB:
        return wave
    return (wave * np.float32(TARGET_RMS / loud)).astype(np.float32)


def conditioned(wave: np.ndarray) -> tuple[np.ndarray, int]:
    """The stretch of ``wave`` that analysis sees (:func:`speech_span`) at the standard level
    (:func:`normalise_level`), and the sample it starts at: one definition for :func:`segment
    <rewrite.audio.segmenter.segment>` and for the speaker model made from footage, which must
    see the frames segment() saw."""
    first, end = speech_span(wave)
    return normalise_level(wave[first:end]), first


def shift(intervals: list[Interval], offset: float) -> list[Interval]:
    """Intervals moved ``offset`` seconds later."""
    if offset == 0.0:
        return intervals
    return [Interval(iv.label, round(iv.start + offset, 6), round(iv.end + offset, 6), iv.score) for iv in intervals]


def restore_phones(phones: list[Interval], offset: float, duration: float) -> list[Interval]:
    """Phones of the analysed stretch back on the recording's time line, tiling ``[0, duration]``:
    the cut ends join the first and last silence (or become one)."""
    out = shift(phones, offset)
    if out and out[0].start > 0.0:
        first = out[0]
        out[0:1] = [Interval(SIL, 0.0, first.end, first.score)] if first.label == SIL else [Interval(SIL, 0.0, first.start), first]
    if out and out[-1].end < duration:
        last = out[-1]
        out[-1:] = [Interval(SIL, last.start, duration, last.score)] if last.label == SIL else [last, Interval(SIL, last.end, duration)]
    return out
