"""Phoneme segmentation of a recording: :func:`segment`, and :func:`segment_or_read` for callers
that may hold an alignment made elsewhere.

:func:`segment` checks that the audio holds speech, chooses the acoustic model
(:mod:`rewrite.audio.choice`), aligns the transcript (:mod:`rewrite.audio.align`) or recognises
phones freely (:mod:`rewrite.audio.recognize`), adapts the model to the speaker when that
measured better (:mod:`rewrite.audio.adapt`) and maps the times back onto the whole recording.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rewrite.audio.given import read_alignment
from rewrite.audio.segmentation import Interval, Segmentation
from rewrite.errors import NoSpeechError, UserError
from rewrite.progress import ProgressFn, report

if TYPE_CHECKING:
    from rewrite.audio.speaker import SpeakerModel

ACOUSTIC_DEFAULT = "auto"
"""The acoustic model :func:`segment` uses unless told (docs/audio.md says which measured best)."""

SILENT_RMS = 1e-3
"""Audio whose RMS level stays below this (-60 dBFS) in every 10 ms is treated as silent."""

MIN_SPEECH_SECONDS = 0.05
"""Audio with less than this much speech-like sound holds no speech to segment."""

STEADY_SECONDS = 0.5
MIN_DISTINCT_PHONES = 2
MIN_EVENTS_PER_SECOND = 1.5
"""With at least STEADY_SECONDS of sound, speech shows this many distinct phones and phone events
per second (phones winning 30 ms runs of frames under the chosen model: 2.4-10 a second and
2-16 distinct phones on GRID clips, clean or at 15 dB SNR and the ``speech`` recordings; 0-0.7
a second and at most 2 phones on white or pink noise, hum and a tone)."""


def segment(audio: str | os.PathLike | np.ndarray, transcript: str | None = None, *,
            progress: ProgressFn | None = None, adapt_speaker: bool | None = None,
            acoustic: str | None = None, speaker: SpeakerModel | None = None) -> Segmentation:
    """Phoneme segmentation of speech.

    Parameters
    ----------
    audio : path or ndarray
        A media file (audio, or a video's soundtrack; decoded by :func:`rewrite.media.load_audio`)
        or a mono float32 waveform at 16 kHz.
    transcript : str, optional
        What is said. Given: forced alignment (words and phones). None: free phone recognition
        (phones only, ``words`` empty).
    progress : callable, optional
        ``progress("segment", fraction)``.
    adapt_speaker : bool, optional
        Adapt the model's means to this recording after a first pass and decode again,
        :data:`rewrite.audio.adapt.ADAPT_PASSES` times (the Sphinx model:
        :data:`rewrite.audio.adapt.ADAPT_SPHINX_PASSES`; :mod:`rewrite.audio.adapt`); None uses
        :data:`rewrite.audio.adapt.ADAPT_BY_DEFAULT` for the GMMs and
        :data:`rewrite.audio.adapt.ADAPT_SPHINX_BY_DEFAULT` for the Sphinx model, the settings that
        measured better (docs/audio.md).
    acoustic : str, optional
        Which acoustic model: ``"grid"`` (the shipped GMMs of :mod:`rewrite.audio.adapt`),
        ``"sphinx"`` (the speaker-independent model of :mod:`rewrite.audio.sphinx_model`) or
        ``"auto"`` (both; the better-fitting alignment is kept, :mod:`rewrite.audio.choice`);
        None: :data:`ACOUSTIC_DEFAULT`.
    speaker : SpeakerModel, optional
        The speaker model of the subject the line is dubbed on (:mod:`rewrite.audio.speaker`):
        with a transcript, each model's copy for that speaker is aligned after it, and kept
        when it fits as well (:func:`rewrite.audio.choice.best`).

    Returns
    -------
    Segmentation
        Phones (and words) with a score in [0, 1] each: the mean frame posterior of the phone.
        ``guessed_words`` lists words pronounced by letter-to-sound rules; ``warnings`` says
        when the transcript fits the audio badly (low scores) or could not be read fully;
        ``acoustic_fits`` gives the fit of each model that aligned it.

    Raises
    ------
    NoSpeechError
        The audio is empty, silent, or holds no speech-like sound (e.g. a pure tone).
    UserError
        Bad input: not a mono waveform, unreadable media, a transcript without words.

    Examples
    --------
    Align a bundled GRID clip with its transcript:

    >>> from rewrite.audio import segment
    >>> from rewrite.resources import sample_dir
    >>> seg = segment(sample_dir() / "grid_s1" / "video" / "bgwb7a.mp4", "bin green with b seven again")
    >>> [word.label for word in seg.words]
    ['bin', 'green', 'with', 'b', 'seven', 'again']
    >>> seg.phones[1].label, round(seg.duration, 1)
    ('B', 3.0)
    """
    from rewrite.audio import adapt, align, choice, condition, recognize
    from rewrite.audio.features import SAMPLE_RATE

    report(progress, "segment", 0.0)
    wave = _waveform(audio)
    duration = wave.shape[0] / SAMPLE_RATE
    _check_not_silent(wave)
    kind = ACOUSTIC_DEFAULT if acoustic is None else acoustic
    if kind not in choice.KINDS:
        raise UserError(f"unknown acoustic model {kind!r}: use one of {', '.join(choice.KINDS)}")
    wave, first = condition.conditioned(wave)   # long silence at the ends left out, a standard level
    offset, span = first / SAMPLE_RATE, wave.shape[0] / SAMPLE_RATE
    grid, kinds = choice.candidates(wave, kind, transcript=transcript is not None)
    _check_speech(grid.model.phone_log_likelihoods(grid.loglik), grid.model.phone_index("sil"))
    report(progress, "segment", 0.1)

    def rounds(cand: choice.Candidate) -> int:
        """Adapt-and-realign rounds for the chosen model (none when adaptation is off)."""
        on = cand.model.adapts_by_default(aligning=transcript is not None) if adapt_speaker is None else adapt_speaker
        return cand.model.adapt_passes() if on else 0

    if transcript is None:
        cand = choice.candidate(kinds[0], wave, grid)   # without a transcript one model decodes
        bigram, scale, penalty = choice.recognition_settings(cand)

        def step(fraction: float) -> None:
            report(progress, "segment", 0.1 + 0.85 * fraction)

        phones, state_path = recognize.recognize_features(cand.model, bigram, cand.feats, loglik=cand.loglik, progress=step,
                                                          lm_scale=scale, insertion_penalty=penalty)
        for _ in range(rounds(cand)):
            adapted = adapt.adapt_to_alignment(cand.model, cand.feats, state_path)
            phones, state_path = recognize.recognize_features(adapted, bigram, cand.feats,
                                                              lm_scale=scale, insertion_penalty=penalty)
        seg = Segmentation([], condition.restore_phones(_clip(phones, span), offset, duration), duration)
    else:
        from rewrite.audio.lexicon import default_lexicon
        from rewrite.audio.text import is_noise_marker

        text = default_lexicon().transcribe(transcript)
        entries = [e for e in text.entries if e.pronunciations]
        if all(is_noise_marker(e.word) for e in entries):
            raise UserError("the transcript has no words to align (it is empty or has no spoken form); "
                            "give the text that is spoken, or no transcript for free phone recognition")
        words, prons = [e.word for e in entries], [e.pronunciations for e in entries]
        outcomes = []
        for k, name in enumerate(kinds):
            tried = choice.with_speaker(choice.candidate(name, wave, grid), speaker)
            for j, cand in enumerate(tried):
                def aligned(fraction: float, k: int = k, j: int = j, n: int = len(tried)) -> None:
                    report(progress, "segment", 0.1 + 0.6 * (k + (j + fraction) / n) / len(kinds))

                result = align.align_features(cand.model, cand.feats, words, prons, loglik=cand.loglik, progress=aligned,
                                              offset=offset)
                outcomes.append((choice.fit([w.score for w in result.words]), cand, result))
            if choice.settled(tried[0], outcomes[-len(tried)][0]):   # the other model would not win: not aligned
                break
        # the model is chosen on first-pass fits (adaptation raises a model's own fit), then adapted
        _, cand, result = choice.best(outcomes)
        for _ in range(rounds(cand)):  # align, adapt, realign (through the graph the first pass kept)
            adapted = adapt.adapt_to_alignment(cand.model, cand.feats, result.state_path)
            result = align.align_features(adapted, cand.feats, words, prons, offset=offset, recover=result.recovery)
        seg = Segmentation(condition.shift(_clip(result.words, span), offset),
                           condition.restore_phones(_clip(result.phones, span), offset, duration), duration,
                           guessed_words=text.guessed_words, warnings=text.warnings + result.warnings,
                           acoustic_fits=choice.fits(outcomes, cand))
    report(progress, "segment", 1.0)
    return seg


def segment_or_read(audio: str | os.PathLike | np.ndarray, transcript: str | None = None,
                    alignment: str | os.PathLike | None = None, *, progress: ProgressFn | None = None,
                    speaker: SpeakerModel | None = None) -> Segmentation:
    """The segmentation of ``audio``: ``alignment`` (a TextGrid/JSON file made elsewhere, checked
    against the audio by :func:`read_alignment`) when given, else :func:`segment` of ``transcript``
    (with the subject's ``speaker`` model, if any). Either way stage ``segment`` ends reported
    done to ``progress``."""
    if alignment is None:
        return segment(audio, transcript, progress=progress, speaker=speaker)
    segmentation = read_alignment(alignment, audio)
    report(progress, "segment", 1.0)
    return segmentation


def _waveform(audio: str | os.PathLike | np.ndarray) -> np.ndarray:
    if isinstance(audio, (str, os.PathLike)):
        from rewrite.media import load_audio

        return load_audio(Path(audio), sr=16000)
    wave = np.asarray(audio)
    if wave.ndim != 1 or not np.issubdtype(wave.dtype, np.floating):
        raise UserError(f"audio must be a mono float waveform (1-D, 16 kHz), got {wave.dtype} of shape {wave.shape}; "
                        "mix down to mono and convert to float32 first")
    if not np.all(np.isfinite(wave)):
        raise UserError("audio contains NaN or infinite samples; check how it was decoded")
    return wave.astype(np.float32, copy=False)


def _check_not_silent(wave: np.ndarray) -> None:
    from rewrite.audio.features import HOP

    if wave.size < HOP:
        raise NoSpeechError(f"the audio is {wave.size / 16000 * 1000:.0f} ms long, too short to hold speech; "
                            "give at least a few tenths of a second")
    frames = wave[: wave.size // HOP * HOP].reshape(-1, HOP)
    rms = np.sqrt(np.einsum("ij,ij->i", frames, frames) / HOP)
    if rms.max() < SILENT_RMS:
        raise NoSpeechError("the audio is silent (no sound above -60 dBFS); check the recording or the chosen audio track")


def _check_speech(phone_ll: np.ndarray, sil: int) -> None:
    """Raise NoSpeechError unless some frames look like speech sounds of several kinds.

    ``phone_ll``: per-frame phone scores (``sil``: the silence column). Frame by frame the
    best-scoring phone is taken; runs of at least 30 ms of one phone are
    speech-like events. Too little non-silence, or (once there is enough sound to judge) too few
    distinct phones or events per second, means a steady sound (hum, fan, noise, a tone).
    """
    from rewrite.audio.features import HOP_SECONDS

    best = phone_ll.argmax(axis=1)
    sound_seconds = float((best != sil).sum()) * HOP_SECONDS
    if sound_seconds < MIN_SPEECH_SECONDS:
        raise NoSpeechError(f"no speech found in the audio ({sound_seconds:.2f} s of speech-like sound); "
                            "check that the recording contains speech")
    change = np.flatnonzero(np.r_[True, best[1:] != best[:-1]])
    run_length = np.diff(np.r_[change, best.size])
    events = best[change][(run_length >= 3) & (best[change] != sil)]
    steady = np.unique(events).size < MIN_DISTINCT_PHONES or events.size < MIN_EVENTS_PER_SECOND * sound_seconds
    if sound_seconds >= STEADY_SECONDS and steady:
        raise NoSpeechError("the audio holds a steady sound (noise, hum or a tone), not speech; "
                            "check that the recording or the chosen audio track contains speech")


def _clip(intervals: list[Interval], duration: float) -> list[Interval]:
    """Frame-based times onto [0, duration] (the last 10 ms frame may overhang the end)."""
    out = []
    for iv in intervals:
        start, end = min(iv.start, duration), min(iv.end, duration)
        if end > start:
            out.append(Interval(iv.label, start, end, iv.score))
    return out
