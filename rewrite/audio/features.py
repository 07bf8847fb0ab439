"""Acoustic features: 13 MFCCs with deltas and delta-deltas at a 10 ms hop, per-utterance CMVN.

These are the classic HTK-style front-end features that the phone HMMs of :mod:`rewrite.audio.acoustic`
model. Per-utterance cepstral mean and variance normalisation removes the channel (microphone,
room) and level differences between the footage, the new audio and the training corpora; the
speaker differences remain (see docs/audio.md for what that costs on other speakers).
"""

from __future__ import annotations

import functools

import numpy as np

SAMPLE_RATE = 16000
HOP_SECONDS = 0.010
HOP = int(SAMPLE_RATE * HOP_SECONDS)   # 160 samples
WINDOW = 400                           # 25 ms analysis window
N_MFCC = 13
N_MELS = 40
N_FFT = 512
POWER_FLOOR = 1e-8
BLOCK_FRAMES = 6000   # one minute of frames per STFT block
FMIN = 20.0
"""Lowest mel band edge (Hz). 100 Hz (with a -90 dBFS dither), to keep sub-100 Hz rumble and
microphone bumps out of the spectrum, measured worse on the tuning sets
(docs/decisions/2026-12-12-alignment-speaker-independence.md)."""
FRONT_END = f"mfcc{N_MFCC}-fmin{FMIN:.0f}"
"""Names this front end's settings (feature caches and model files record it)."""


def mfcc(audio: np.ndarray, sr: int = SAMPLE_RATE) -> np.ndarray:
    """Static MFCCs of mono audio, one row per 10 ms frame.

    Parameters
    ----------
    audio : ndarray, shape (n_samples,)
        Mono waveform at ``sr`` Hz (16 kHz expected; other rates are resampled).
    sr : int
        Sample rate of ``audio``.

    Returns
    -------
    ndarray, shape (n_frames, 13), float32
        Frame ``i`` is centred at ``i * 10 ms``; ``n_frames = 1 + n_samples // 160``.
    """
    import librosa

    y = np.asarray(audio, dtype=np.float32)
    if y.ndim != 1:
        raise ValueError(f"audio must be mono 1-D, got shape {y.shape}")
    if sr != SAMPLE_RATE:
        y = librosa.resample(y, orig_sr=sr, target_sr=SAMPLE_RATE)
    # Frame i is centred on sample i * HOP (zeros beyond both ends, as librosa's center=True);
    # the spectrum is taken BLOCK_FRAMES at a time so long audio never holds its whole STFT.
    n_frames = 1 + y.size // HOP
    half = N_FFT // 2
    padded = np.zeros(half + y.size + half + HOP, dtype=np.float32)
    # Pre-emphasis flattens the spectral tilt of voiced speech, as in HTK/Sphinx front ends.
    padded[half] = y[0] if y.size else 0.0
    np.multiply(y[:-1], -0.97, out=padded[half + 1:half + y.size])
    padded[half + 1:half + y.size] += y[1:]
    out = np.empty((n_frames, N_MFCC), dtype=np.float32)
    for f0 in range(0, n_frames, BLOCK_FRAMES):
        f1 = min(n_frames, f0 + BLOCK_FRAMES)
        out[f0:f1] = _static_block(padded[f0 * HOP:(f1 - 1) * HOP + N_FFT])
    return out


def _static_block(samples: np.ndarray) -> np.ndarray:
    """MFCCs of consecutive uncentred frames of ``samples`` (already padded)."""
    import librosa
    import scipy.fft

    spec = librosa.stft(samples, n_fft=N_FFT, hop_length=HOP, win_length=WINDOW, center=False)
    power = spec.real ** 2 + spec.imag ** 2
    # The floor (-80 dB re full scale) keeps digital silence finite and equal everywhere.
    log_mel = np.log(_mel_basis() @ power + POWER_FLOOR)
    return scipy.fft.dct(log_mel, type=2, n=N_MFCC, axis=0, norm="ortho").T


@functools.lru_cache(maxsize=1)
def _mel_basis() -> np.ndarray:
    """Slaney-normalised triangular mel filters (librosa's ``filters.mel``) over the FFT bins."""
    import librosa

    edges = librosa.mel_frequencies(N_MELS + 2, fmin=FMIN, fmax=7600.0)
    bins = np.fft.rfftfreq(N_FFT, 1.0 / SAMPLE_RATE)
    width = np.diff(edges)
    ramps = edges[:, None] - bins[None, :]
    rising = -ramps[:-2] / width[:-1, None]
    falling = ramps[2:] / width[1:, None]
    weights = np.maximum(0.0, np.minimum(rising, falling))
    return (weights * (2.0 / (edges[2:] - edges[:-2]))[:, None]).astype(np.float32)


def deltas(feats: np.ndarray, width: int = 2) -> np.ndarray:
    """Time derivative by linear regression over +-``width`` frames (HTK's formula).

    ``d_t = sum_k k (c_{t+k} - c_{t-k}) / (2 sum_k k^2)``, with the first and last frames
    repeated at the edges, so any number of frames (even one) has a derivative.
    """
    padded = np.pad(feats, ((width, width), (0, 0)), mode="edge")
    n = feats.shape[0]
    out = np.zeros_like(feats)
    for k in range(1, width + 1):
        out += k * (padded[width + k:width + k + n] - padded[width - k:width - k + n])
    return out / (2.0 * sum(k * k for k in range(1, width + 1)))


def add_deltas(static: np.ndarray) -> np.ndarray:
    """Append first and second derivatives to static features: (n, 13) -> (n, 39)."""
    d1 = deltas(static)
    return np.hstack([static, d1, deltas(d1)]).astype(np.float32)


def cmvn(features: np.ndarray) -> np.ndarray:
    """Per-utterance cepstral mean and variance normalisation (zero mean, unit variance per column)."""
    mean = features.mean(axis=0, keepdims=True)
    std = features.std(axis=0, keepdims=True)
    return ((features - mean) / np.maximum(std, 1e-3)).astype(np.float32)


def features(audio: np.ndarray, sr: int = SAMPLE_RATE) -> np.ndarray:
    """The model's input: CMVN-normalised 13 MFCC + deltas + delta-deltas, shape (n_frames, 39)."""
    return cmvn(add_deltas(mfcc(audio, sr)))


def frame_time(index: int) -> float:
    """Time in seconds of frame ``index`` (its centre), rounded to the microsecond."""
    return round(index * HOP_SECONDS, 6)
