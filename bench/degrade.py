"""Degraded copies of real recordings, their reference timings carried over.

    python -m bench.degrade IN.wav OUT_DIR [--snr 10 ...]   # write every degradation of one file

Every transform keeps time zero where it was (zero-phase filters, a resampler that compensates
its delay, a room impulse response whose direct path is its first sample), so the reference
phone and word times of the clean recording hold for the copy unchanged, except for the one
transform that moves them on purpose (:func:`pad_silence`, which returns the shift).

* :func:`phone_band`: a telephone channel: 300-3400 Hz band, 8 kHz sampling, G.711 mu-law.
* :func:`add_noise`: white noise, babble (other recordings mixed) or a music-like bed
  (chords of harmonic tones with note changes and a beat) at a given SNR.
* :func:`reverberate`: a synthetic room impulse response (exponentially decaying noise of a
  given RT60 after a direct path).
* :func:`change_level`: a gain (clipped at full scale, as a hot recording clips), or a slow
  level ramp over the recording.
* :func:`pad_silence`: long leading and trailing silence (with a faint room-noise floor).

:func:`degraded_set` names the set bench/align.py ``--degraded`` measures on.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import soxr
from scipy import signal

SR = 16000


def phone_band(wave: np.ndarray, sr: int = SR, *, low: float = 300.0, high: float = 3400.0,
               mu_law: bool = True, keep_rate: bool = True) -> np.ndarray:
    """A telephone channel: band-pass ``low``-``high`` Hz, down to 8 kHz, 8-bit mu-law.

    ``keep_rate`` resamples back to ``sr`` (what an aligner that reads 16 kHz sees after its own
    resampling); False returns the 8 kHz signal itself (to write as an 8 kHz file).
    """
    sos = signal.butter(6, [low, high], btype="bandpass", fs=sr, output="sos")
    narrow = soxr.resample(signal.sosfiltfilt(sos, wave).astype(np.float32), sr, 8000, quality="HQ")
    if mu_law:
        mu = 255.0
        peak = max(float(np.abs(narrow).max()), 1e-9)
        x = np.clip(narrow / peak, -1.0, 1.0)
        code = np.round(np.sign(x) * np.log1p(mu * np.abs(x)) / np.log1p(mu) * 127.0) / 127.0
        narrow = (np.sign(code) * np.expm1(np.abs(code) * np.log1p(mu)) / mu * peak).astype(np.float32)
    if not keep_rate:
        return narrow.astype(np.float32)
    return _same_length(soxr.resample(narrow, 8000, sr, quality="HQ"), wave.size)


def add_noise(wave: np.ndarray, snr_db: float, kind: str = "white", *, seed: int = 0,
              babble_from: Sequence[np.ndarray] = (), sr: int = SR) -> np.ndarray:
    """``wave`` plus a noise bed at ``snr_db`` (speech power over noise power, whole recording).

    ``kind``: ``"white"``, ``"babble"`` (six of ``babble_from``, other recordings, looped and
    shifted, summed) or ``"music"`` (:func:`music_bed`).
    """
    rng = np.random.default_rng(seed)
    if kind == "white":
        noise = rng.standard_normal(wave.size)
    elif kind == "babble":
        if not babble_from:
            raise ValueError("babble noise needs other recordings (babble_from)")
        noise = np.zeros(wave.size)
        for k in rng.choice(len(babble_from), size=min(6, len(babble_from)), replace=False):
            other = np.asarray(babble_from[k], dtype=np.float64)
            looped = np.resize(other, wave.size + other.size)
            shift = int(rng.integers(0, other.size))
            noise += looped[shift:shift + wave.size] / max(float(np.std(other)), 1e-9)
    elif kind == "music":
        noise = music_bed(wave.size, seed=seed, sr=sr)
    else:
        raise ValueError(f"unknown noise kind {kind!r}; use white, babble or music")
    speech_power = float(np.mean(np.square(wave, dtype=np.float64)))
    noise *= np.sqrt(speech_power / max(float(np.mean(noise ** 2)), 1e-20) / 10 ** (snr_db / 10))
    return (wave + noise).astype(np.float32)


def music_bed(n: int, *, seed: int = 0, sr: int = SR, beat_seconds: float = 0.5) -> np.ndarray:
    """A music-like bed: a chord of three harmonic tones per two beats, a percussive click per beat."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / sr
    out = np.zeros(n)
    chord_len = int(2 * beat_seconds * sr)
    for start in range(0, n, chord_len):
        root = 110.0 * 2 ** (rng.integers(0, 12) / 12)
        seg = slice(start, min(n, start + chord_len))
        for ratio in (1.0, 1.25, 1.5):
            for harmonic in range(1, 6):
                out[seg] += np.sin(2 * np.pi * root * ratio * harmonic * t[seg]) / harmonic
    beat = int(beat_seconds * sr)
    click = rng.standard_normal(int(0.03 * sr)) * np.exp(-np.arange(int(0.03 * sr)) / (0.005 * sr))
    for start in range(0, n - click.size, beat):
        out[start:start + click.size] += 3.0 * click
    return out


def room_impulse_response(rt60: float, *, seed: int = 0, sr: int = SR) -> np.ndarray:
    """Direct path at sample 0, then exponentially decaying noise (60 dB down after ``rt60`` s)."""
    rng = np.random.default_rng(seed)
    n = int(rt60 * sr)
    tail = rng.standard_normal(n) * np.exp(-6.9078 * np.arange(n) / n)   # ln(1000): -60 dB
    tail[: int(0.005 * sr)] = 0.0    # first reflections after 5 ms
    rir = 0.5 * tail / np.sqrt(np.sum(tail ** 2))
    rir[0] = 1.0
    return rir


def reverberate(wave: np.ndarray, rt60: float, *, seed: int = 0, sr: int = SR) -> np.ndarray:
    """``wave`` in a synthetic room (:func:`room_impulse_response`), same length and level."""
    wet = signal.fftconvolve(wave, room_impulse_response(rt60, seed=seed, sr=sr))[: wave.size]
    return (wet * np.std(wave) / max(float(np.std(wet)), 1e-12)).astype(np.float32)


def change_level(wave: np.ndarray, gain_db: float = 0.0, *, ramp_db: float = 0.0) -> np.ndarray:
    """``wave`` times ``gain_db`` (then clipped to [-1, 1]), with a linear ramp of ``ramp_db`` over it."""
    ramp = np.linspace(-ramp_db / 2, ramp_db / 2, wave.size) if ramp_db else 0.0
    return np.clip(wave * 10 ** ((gain_db + ramp) / 20), -1.0, 1.0).astype(np.float32)


def pad_silence(wave: np.ndarray, lead: float, tail: float, *, seed: int = 0, sr: int = SR) -> tuple[np.ndarray, float]:
    """``lead`` s of near-silence (room noise 50 dB under the speech) before, ``tail`` s after;
    returns the padded wave and the shift to add to the reference times (``lead``)."""
    rng = np.random.default_rng(seed)
    floor = np.sqrt(np.mean(np.square(wave, dtype=np.float64))) * 10 ** (-50 / 20)
    noise = lambda k: (rng.standard_normal(int(k * sr)) * floor).astype(np.float32)  # noqa: E731
    return np.concatenate([noise(lead), wave, noise(tail)]), lead


@dataclass(frozen=True)
class Degradation:
    """A named transform of a 16 kHz wave; ``shift`` seconds are added to the reference times."""

    name: str
    apply: Callable[[np.ndarray, int], np.ndarray]
    shift: float = 0.0


def degraded_set(babble_from: Sequence[np.ndarray]) -> list[Degradation]:
    """The degradations bench/align.py ``--degraded`` measures, mildest of each kind first."""
    return [
        Degradation("phone band 8 kHz (300-3400 Hz, mu-law)", lambda w, s: phone_band(w)),
        Degradation("white noise 20 dB SNR", lambda w, s: add_noise(w, 20, "white", seed=s)),
        Degradation("white noise 10 dB SNR", lambda w, s: add_noise(w, 10, "white", seed=s)),
        Degradation("babble 15 dB SNR", lambda w, s: add_noise(w, 15, "babble", seed=s, babble_from=babble_from)),
        Degradation("music bed 10 dB SNR", lambda w, s: add_noise(w, 10, "music", seed=s)),
        Degradation("reverberation RT60 0.3 s", lambda w, s: reverberate(w, 0.3, seed=s)),
        Degradation("reverberation RT60 0.7 s", lambda w, s: reverberate(w, 0.7, seed=s)),
        Degradation("level -30 dB", lambda w, s: change_level(w, -30)),
        Degradation("level +20 dB (clipped)", lambda w, s: change_level(w, 20)),
        Degradation("level ramp 30 dB", lambda w, s: change_level(w, ramp_db=30)),
        Degradation("phone band + babble 15 dB", lambda w, s: phone_band(add_noise(w, 15, "babble", seed=s, babble_from=babble_from))),
        Degradation("5 s silence before and after", lambda w, s: pad_silence(w, 5.0, 5.0, seed=s)[0], shift=5.0),
    ]


def _same_length(wave: np.ndarray, n: int) -> np.ndarray:
    return np.pad(wave, (0, max(0, n - wave.size)))[:n].astype(np.float32)


def main() -> None:
    import soundfile

    from rewrite.media import load_audio

    parser = argparse.ArgumentParser(description="write degraded copies of one recording (16 kHz WAV; the phone band also at 8 kHz)")
    parser.add_argument("input", type=Path)
    parser.add_argument("out_dir", type=Path)
    args = parser.parse_args()
    wave = load_audio(args.input, sr=SR)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    for k, d in enumerate(degraded_set([np.roll(wave, wave.size // 3)])):
        name = "".join(c if c.isalnum() else "_" for c in d.name).strip("_")
        soundfile.write(args.out_dir / f"{args.input.stem}.{name}.wav", d.apply(wave, k), SR)
    soundfile.write(args.out_dir / f"{args.input.stem}.phone_8k.wav", phone_band(wave, keep_rate=False), 8000)


if __name__ == "__main__":
    main()
