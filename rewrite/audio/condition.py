"""Input conditioning before analysis: a standard level, and long non-speech at the ends left out.

Both are independent of the acoustic model. A recording 30 dB quieter than the training speech
puts its quiet phones under the front end's power floor, and seconds of silence, noise or music
before and after the speech dominate the per-utterance feature normalisation (CMVN); each moved
words by up to 1.5 s and 6 s on the bundled clips
(docs/decisions/2026-12-12-front-end-decoder-conditioning.md, "Robust inputs"). So a wave far
from :data:`TARGET_RMS` is scaled to it, and only the stretch from :data:`MARGIN_SECONDS` before
the first to that much after the last frame of speech (:func:`speech_span`: the louder state of
a 2-state HMM over frame energy) is analysed; the times are shifted back and the cut ends
reported as ``sil`` (:func:`restore_phones`).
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

MARGIN_SECONDS = 0.5
"""Kept around the first and last frames of speech (a soft onset, a closed mouth)."""

MIN_CUT_SECONDS = 1.0
"""An end is cut only when this much or more would go. Shorter ends cannot dominate CMVN, and
the GRID models were trained on whole clips with their ~1 s of room noise: cutting 0.2 s off the
ends of the 90 held-out clips moved last-word ends (MAE 17.5 -> 18.8 ms;
docs/decisions/2026-12-17-speech-span-hmm.md)."""

SPEECH_STAY = 0.995
"""Probability that a 10 ms frame keeps the state of the one before (a mean run of 2 s): pauses
between words stay speech, a click in a long silence stays silence."""

EM_ITERATIONS = 3
"""EM rounds of the per-recording fit: the spans of 15 rounds to 0.01 s, at a fifth of the cost."""

MIN_CONTRAST_DB = 3.0
"""The loudest frames (99th percentile) less than this above the quiet ones (10th): no speech and
silence to tell apart (digital silence, a tone, steady white noise: 1.7 dB), nothing is cut.
Speech padded to 16 s under white noise at 5 dB SNR: 13 dB."""


def frame_rms(wave: np.ndarray) -> np.ndarray:
    """RMS of each whole 10 ms frame."""
    frames = wave[: wave.size // HOP * HOP].reshape(-1, HOP).astype(np.float64)
    return np.sqrt(np.einsum("ij,ij->i", frames, frames) / HOP)


def speech_span(wave: np.ndarray, min_cut: float = MIN_CUT_SECONDS) -> tuple[int, int]:
    """``(first, end)`` sample of the stretch worth analysing (the whole wave when nothing is cut).

    A level threshold cannot find speech under a noise or music bed (every frame is loud), so a
    2-state Gaussian HMM (hmmlearn) is fitted to this recording's frame log energy by EM, its
    states started at the means of the quietest and loudest tenth of the frames, its sticky
    transitions fixed (:data:`SPEECH_STAY`), and Viterbi-decoded; frames of the louder state are
    speech. Ends shorter than ``min_cut`` seconds are kept.
    """
    level = 20 * np.log10(frame_rms(wave) + 1e-5)[:, None]
    lo, hi, top = np.percentile(level, [10, 90, 99]) if level.size else (0.0, 0.0, 0.0)
    if wave.size < min_cut * SAMPLE_RATE or top - lo < MIN_CONTRAST_DB:   # nothing to cut
        return 0, wave.size
    from hmmlearn.hmm import GaussianHMM   # imports scikit-learn (~1 s): only when there is something to cut

    model = GaussianHMM(2, covariance_type="diag", n_iter=EM_ITERATIONS, params="mc", init_params="")
    model.startprob_ = np.array([0.5, 0.5])
    model.transmat_ = np.array([[SPEECH_STAY, 1 - SPEECH_STAY], [1 - SPEECH_STAY, SPEECH_STAY]])
    model.means_ = np.array([[level[level <= lo].mean()], [level[level >= hi].mean()]])
    model.covars_ = np.full((2, 1), level.var())
    model.fit(level)
    speech = np.flatnonzero(model.predict(level) == int(np.argmax(model.means_[:, 0])))
    if speech.size == 0:
        return 0, wave.size
    margin, cut = int(MARGIN_SECONDS * SAMPLE_RATE), int(min_cut * SAMPLE_RATE)
    first = int(speech[0]) * HOP - margin
    end = (int(speech[-1]) + 1) * HOP + margin
    return (first if first >= cut else 0), (end if wave.size - end >= cut else wave.size)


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
