"""The CMU Sphinx front end in numpy: the features the Sphinx US English model was trained on.

What :mod:`rewrite.audio.sphinx_model` scores. The settings are those of the model's
``feat.params`` (25 mel filters 130-6800 Hz, orthonormal DCT-II, lifter 22, ``1s_c_d_dd``
features, batch CMN) on top of the Sphinx defaults (16 kHz, 100 frames a second, a 410-sample
Hamming window, pre-emphasis 0.97, a 512-point FFT, filters rounded to FFT bins with unit area,
``log(energy + 1e-4)`` of 16-bit sample values), with the model's spectral noise subtraction
(``-remove_noise yes``: ``fe_noise.c``'s running noise and signal-floor tracking, compiled with
numba, as it is a recursion over frames). Every step follows the reading of
``fe_sigproc.c``/``feat.c`` in the CMU Sphinx sources and is checked number for number
against Sphinx's own features of ``goforward.raw`` (Debian ``pocketsphinx-testdata``) in
``tests/test_audio_sphinx.py``.
"""

from __future__ import annotations

import functools

import numba
import numpy as np

SAMPLE_RATE = 16000
FRAME_SHIFT = 160                       # 100 frames a second
FRAME_SIZE = int(0.025625 * SAMPLE_RATE + 0.5)   # 410 samples: Sphinx's default window length
N_FFT = 512
N_FILTERS = 25
LOWER_HZ, UPPER_HZ = 130.0, 6800.0
N_CEP = 13
LIFTER = 22
PRE_EMPHASIS = 0.97
LOG_FLOOR = 1e-4
DELTA_WINDOW = 2                        # 1s_c_d_dd: d = c[t+2] - c[t-2]
INT16_SCALE = 32768.0                   # the energies are those of 16-bit samples
BLOCK_FRAMES = 6000                     # one minute of frames per FFT block (bounded memory)


def _mel(hz: np.ndarray | float) -> np.ndarray | float:
    return 2595.0 * np.log10(1.0 + np.asarray(hz) / 700.0)


def _mel_inverse(mel: np.ndarray | float) -> np.ndarray | float:
    return 700.0 * (10.0 ** (np.asarray(mel) / 2595.0) - 1.0)


@functools.lru_cache(maxsize=1)
def mel_filters() -> np.ndarray:
    """The triangular filters, shape (25, 257): edges on a mel grid, rounded to FFT bins, unit area.

    As ``fe_build_melfilters``: each filter spans the bins from its (rounded) left edge to its
    right edge inclusive, the Nyquist bin excluded.
    """
    step = SAMPLE_RATE / N_FFT
    lo, hi = _mel(LOWER_HZ), _mel(UPPER_HZ)
    width = (hi - lo) / (N_FILTERS + 1)
    edges = _mel_inverse(lo + width * np.arange(N_FILTERS + 2))
    edges = np.floor(edges / step + 0.5) * step
    hz = np.arange(N_FFT // 2 + 1) * step
    out = np.zeros((N_FILTERS, N_FFT // 2 + 1))
    for i in range(N_FILTERS):
        left, centre, right = edges[i:i + 3]
        inside = (hz >= left) & (hz <= right)
        inside[-1] = False
        rising = (hz - left) / (centre - left)
        falling = (right - hz) / (right - centre)
        out[i, inside] = np.minimum(rising, falling)[inside] * 2.0 / (right - left)
    return out


@functools.lru_cache(maxsize=1)
def _dct_lifter() -> np.ndarray:
    """Orthonormal DCT-II basis with the sine lifter folded in, shape (25, 13)."""
    j = np.arange(N_FILTERS) + 0.5
    basis = np.cos(np.pi / N_FILTERS * np.arange(N_CEP)[:, None] * j[None, :])
    basis *= np.sqrt(2.0 / N_FILTERS)
    basis[0] = np.sqrt(1.0 / N_FILTERS)
    lifter = 1.0 + LIFTER / 2.0 * np.sin(np.arange(N_CEP) * np.pi / LIFTER)
    return (basis * lifter[:, None]).T


def n_frames(n_samples: int) -> int:
    """Frames of ``n_samples``: every full window, plus one zero-padded last frame for leftovers."""
    if n_samples < FRAME_SIZE:
        return 1 if n_samples > 0 else 0
    full = 1 + (n_samples - FRAME_SIZE) // FRAME_SHIFT
    return full + (1 if (n_samples - FRAME_SIZE) % FRAME_SHIFT else 0)


def cepstra(wave: np.ndarray) -> np.ndarray:
    """Static cepstra (13 per 10 ms frame) of a 16 kHz float waveform in [-1, 1].

    Frame ``t`` covers samples ``160 t .. 160 t + 409``; its centre is at ``160 t + 205``.
    """
    x = np.asarray(wave, dtype=np.float64) * INT16_SCALE
    count = n_frames(x.size)
    emphasised = np.empty(FRAME_SHIFT * max(count - 1, 0) + FRAME_SIZE)
    emphasised[:] = 0.0
    if x.size:
        emphasised[0] = x[0]
        emphasised[1:x.size] = x[1:] - PRE_EMPHASIS * x[:-1]
        emphasised[x.size:] = 0.0
    window = np.hamming(FRAME_SIZE)
    filters, dct = mel_filters().T, _dct_lifter()
    energies = np.empty((count, N_FILTERS))
    windows = np.lib.stride_tricks.sliding_window_view(emphasised, FRAME_SIZE)[::FRAME_SHIFT]   # a view: frame t
    for f0 in range(0, count, BLOCK_FRAMES):
        f1 = min(count, f0 + BLOCK_FRAMES)
        frames = windows[f0:f1] * window
        spectrum = np.fft.rfft(frames, n=N_FFT, axis=1)
        power = spectrum.real ** 2 + spectrum.imag ** 2
        energies[f0:f1] = power @ filters
    if count:
        energies = remove_noise(energies)
    return (np.log(energies + LOG_FLOOR) @ dct).astype(np.float32)


NOISE_SMOOTHING = 0.7        # running power: p = 0.7 p + 0.3 x
ENVELOPE_RISE, ENVELOPE_FALL = 0.995, 0.5   # lower envelope: slow up, fast down
MASK_DECAY, MASK_LEVEL = 0.85, 0.2          # temporal masking of decaying peaks
MAX_GAIN = 20.0
GAIN_SMOOTHING = 4                          # gains averaged over +-4 filters


@numba.njit(cache=True)
def remove_noise(energies: np.ndarray) -> np.ndarray:  # pragma: no cover - compiled
    """Spectral noise subtraction of mel energies, frame by frame (Sphinx's ``fe_remove_noise``).

    A running power estimate per filter, its lower envelope as the noise, the difference as the
    signal (floored by its own lower envelope, decaying peaks masked), and per filter the gain
    signal / power (within 1/20..20), smoothed over neighbouring filters, applied to the energies.
    """
    n, nf = energies.shape
    out = energies.copy()
    power = energies[0].copy()
    noise = energies[0] / MAX_GAIN
    floor = energies[0] / MAX_GAIN
    peak = np.zeros(nf)
    signal = np.empty(nf)
    gain = np.empty(nf)
    for t in range(n):
        for i in range(nf):
            power[i] = NOISE_SMOOTHING * power[i] + (1.0 - NOISE_SMOOTHING) * energies[t, i]
            lam = ENVELOPE_RISE if power[i] >= noise[i] else ENVELOPE_FALL
            noise[i] = lam * noise[i] + (1.0 - lam) * power[i]
            signal[i] = max(power[i] - noise[i], 1.0)
            lam = ENVELOPE_RISE if signal[i] >= floor[i] else ENVELOPE_FALL
            floor[i] = lam * floor[i] + (1.0 - lam) * signal[i]
            current = signal[i]
            peak[i] *= MASK_DECAY
            if signal[i] < MASK_DECAY * peak[i]:
                signal[i] = peak[i] * MASK_LEVEL
            if current > peak[i]:
                peak[i] = current
            signal[i] = max(signal[i], floor[i])
            g = signal[i] / power[i] if signal[i] < MAX_GAIN * power[i] else MAX_GAIN
            gain[i] = max(g, 1.0 / MAX_GAIN)
        for i in range(nf):
            lo, hi = max(i - GAIN_SMOOTHING, 0), min(i + GAIN_SMOOTHING, nf - 1)
            total = 0.0
            for j in range(lo, hi + 1):
                total += gain[j]
            out[t, i] = energies[t, i] * total / (hi - lo + 1)
    return out


def deltas_1s_c_d_dd(cep: np.ndarray) -> np.ndarray:
    """Sphinx's ``1s_c_d_dd`` stream: cepstra, ``c[t+2] - c[t-2]``, and
    ``(c[t+3] - c[t-1]) - (c[t+1] - c[t-3])``; the ends repeat the first and last frame."""
    w = DELTA_WINDOW
    n = cep.shape[0]
    pad = np.pad(cep, ((w + 1, w + 1), (0, 0)), mode="edge")

    def at(k: int) -> np.ndarray:
        return pad[w + 1 + k:w + 1 + k + n]

    d1 = at(w) - at(-w)
    d2 = (at(w + 1) - at(-w + 1)) - (at(w - 1) - at(-w - 1))
    return np.hstack([cep, d1, d2]).astype(np.float32)


def features(wave: np.ndarray) -> np.ndarray:
    """The model's input, shape (n_frames, 39): batch-CMN cepstra with their deltas."""
    cep = cepstra(wave)
    if cep.shape[0]:
        cep = cep - cep.mean(axis=0, keepdims=True)
    return deltas_1s_c_d_dd(cep)
