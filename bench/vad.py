"""Speech span before analysis: the product's 2-state HMM against the level threshold it replaced.

    python -m bench.vad [--clips N] [--grid-clips N] [--segment-clips N] [--json PATH]   # bench/results/vad.json

:func:`rewrite.audio.condition.speech_span` picks the stretch the aligner analyses: a speech /
non-speech :class:`hmmlearn.hmm.GaussianHMM` fitted per recording over frame log energy, ends
under :data:`~rewrite.audio.condition.MIN_CUT_SECONDS` kept (``hmm``). Against it: the same with
every end cut however short (``hmm_every_cut``), and the level threshold it replaced (0.5 s around
the first and last frames within 35 dB of the loud frames, ``threshold``, :func:`threshold_span`).

1. Span error: held-out GRID clips padded with 5 s of silence before and 8 s after, clean and
   under noise beds (white at 20/10/5 dB SNR over the speech, a music-like bed at 10 dB, mains hum),
   the bed over the whole padded recording. The truth is the first word's start minus the margin
   to the last word's end plus it (clamped to the wave), from the corpus alignment. Also the
   unpadded clean clips and the ``speech/`` recordings (span against their TextGrid words).
2. Word boundaries of :func:`rewrite.audio.segment` on unpadded clips (``--grid-clips``) and on
   padded ones (``--segment-clips``: clean, under white noise and music at 10 dB), each span
   method in turn (set as ``condition.speech_span`` for the run); a ``NoSpeechError`` counts the
   clip's boundaries as 1 s errors.
3. Cost: CPU milliseconds per minute of audio of each method (process time: the machine is shared).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import partial

import numpy as np

from bench.align_metrics import summary, word_boundary_errors
from bench.common import add_json_option, save
from bench.degrade import add_noise, pad_silence
from bench.grid_split import GRID_DIR, held_out_ids
from rewrite.audio import condition
from rewrite.audio.features import HOP, SAMPLE_RATE

LEAD, TAIL = 5.0, 8.0
Span = Callable[[np.ndarray], "tuple[int, int]"]


THRESHOLD_DB = 35.0


def threshold_span(wave: np.ndarray) -> tuple[int, int]:
    """The span before the HMM: 0.5 s around the first and last frames within
    :data:`THRESHOLD_DB` of the loud (95th percentile) frames."""
    rms = condition.frame_rms(wave)
    if rms.size == 0:
        return 0, wave.size
    loud = np.flatnonzero(rms >= np.percentile(rms, 95) * 10 ** (-THRESHOLD_DB / 20))
    margin = int(condition.MARGIN_SECONDS * SAMPLE_RATE)
    return max(0, int(loud[0]) * HOP - margin), min(wave.size, (int(loud[-1]) + 1) * HOP + margin)


METHODS: dict[str, Span] = {"threshold": threshold_span, "hmm": condition.speech_span,
                            "hmm_every_cut": partial(condition.speech_span, min_cut=0.0)}


def hum(n: int, sr: int = SAMPLE_RATE) -> np.ndarray:
    """50 Hz mains hum with its odd harmonics."""
    t = np.arange(n) / sr
    return sum(np.sin(2 * np.pi * 50 * k * t) / k for k in (1, 3, 5, 7))


def bed(wave: np.ndarray, kind: str, snr: float, speech_fraction: float, seed: int) -> np.ndarray:
    """``wave`` under a bed at ``snr`` dB over the speech part (``speech_fraction`` of the samples)."""
    whole = snr + 10 * np.log10(speech_fraction)   # add_noise measures speech power over the whole wave
    if kind == "hum":
        noise = hum(wave.size)
        power = np.mean(np.square(wave, dtype=np.float64))
        noise *= np.sqrt(power / np.mean(noise ** 2) / 10 ** (whole / 10))
        return (wave + noise).astype(np.float32)
    return add_noise(wave, whole, kind, seed=seed)


CONDITIONS = [("clean pad", None, 0.0), ("white 20 dB", "white", 20.0), ("white 10 dB", "white", 10.0),
              ("white 5 dB", "white", 5.0), ("music 10 dB", "music", 10.0), ("hum 10 dB", "hum", 10.0)]


def padded(wave: np.ndarray, kind: str | None, snr: float, seed: int) -> np.ndarray:
    out, _ = pad_silence(wave, LEAD, TAIL, seed=seed)
    return out if kind is None else bed(out, kind, snr, wave.size / out.size, seed)


def true_span(words, shift: float, n: int) -> tuple[float, float]:
    """Seconds: first word start - margin, last word end + margin, clamped to the wave."""
    m = condition.MARGIN_SECONDS
    return max(0.0, words[0].start + shift - m), min(n / SAMPLE_RATE, words[-1].end + shift + m)


def span_errors(method: Span, wave: np.ndarray, truth: tuple[float, float]) -> list[float]:
    first, end = method(wave)
    return [abs(first / SAMPLE_RATE - truth[0]), abs(end / SAMPLE_RATE - truth[1])]


def span_row(errors: list[float]) -> dict[str, float]:
    e = np.asarray(errors)
    return {"mean_s": float(e.mean()), "max_s": float(e.max()), "within_0.3s_pct": float(100 * np.mean(e <= 0.3)), "n": int(e.size)}


@contextmanager
def span_method(method: Span) -> Iterator[None]:
    """``condition.speech_span`` is ``method`` inside the block (what ``segment`` calls)."""
    saved = condition.speech_span
    condition.speech_span = method
    try:
        yield
    finally:
        condition.speech_span = saved


def main() -> None:
    from rewrite.audio import segment
    from rewrite.errors import NoSpeechError
    from rewrite.media import load_audio
    from tools.corpus import grid_clips, textgrid_speech

    parser = argparse.ArgumentParser(description="speech span: 2-state HMM vs the level threshold")
    parser.add_argument("--clips", type=int, default=30, help="held-out GRID clips for the span figures")
    parser.add_argument("--grid-clips", type=int, default=90, help="unpadded held-out GRID clips aligned")
    parser.add_argument("--segment-clips", type=int, default=10, help="padded clips aligned per condition")
    add_json_option(parser)
    args = parser.parse_args()

    grid = grid_clips(GRID_DIR, held_out_ids()[: max(args.clips, args.grid_clips)])
    waves = {u.id: load_audio(u.audio) for u in grid}
    clips = grid[: args.clips]
    speech = textgrid_speech(GRID_DIR.parent / "speech" / "mfa") + textgrid_speech(GRID_DIR.parent / "speech" / "praatio")
    figures: dict = {"span": {}, "segment": {}, "cost_ms_per_min": {}}

    def spans(name: str, items) -> None:
        row = {}
        for method_name, method in METHODS.items():
            errors = []
            for wave, truth in items:
                errors += span_errors(method, wave, truth)
            row[method_name] = span_row(errors)
        figures["span"][name] = row
        print(f"{name:22s} " + "  ".join(f"{m}: mean {r['mean_s']:.2f} s max {r['max_s']:.2f} s <=0.3 s {r['within_0.3s_pct']:.0f}%"
                                          for m, r in row.items()), flush=True)

    spans("GRID unpadded", [(waves[u.id], true_span(u.reference.words, 0.0, waves[u.id].size)) for u in clips])
    sp_waves = [(load_audio(u.audio), u) for u in speech]
    spans("speech/ recordings", [(w, true_span(u.reference.words, 0.0, w.size)) for w, u in sp_waves])
    for k, (name, kind, snr) in enumerate(CONDITIONS):
        items = []
        for i, u in enumerate(clips):
            w = padded(waves[u.id], kind, snr, seed=100 * k + i)
            items.append((w, true_span(u.reference.words, LEAD, w.size)))
        spans(f"GRID pad {name}", items)

    minute = padded(np.concatenate([waves[u.id] for u in clips[:20]]), "white", 10.0, seed=7)[: 60 * SAMPLE_RATE]
    cpu = {method_name: 0.0 for method_name in METHODS}
    for method in METHODS.values():   # the lazy import of hmmlearn is paid here, not timed
        method(minute)
    for _ in range(5):   # rounds alternate between the methods
        for method_name, method in METHODS.items():
            t0 = time.process_time()
            method(minute)
            cpu[method_name] += time.process_time() - t0
    figures["cost_ms_per_min"] = {m: 1000 * seconds / 5 / (minute.size / SAMPLE_RATE / 60) for m, seconds in cpu.items()}
    print("cost ms per minute:", {m: round(v, 1) for m, v in figures["cost_ms_per_min"].items()}, flush=True)

    seg_sets = {"GRID unpadded": [(waves[u.id], u, 0.0) for u in grid[: args.grid_clips]]}
    for k, (name, kind, snr) in enumerate(CONDITIONS):
        if name in ("clean pad", "white 10 dB", "music 10 dB"):
            seg_sets[f"GRID pad {name}"] = [(padded(waves[u.id], kind, snr, seed=100 * k + i), u, LEAD)
                                            for i, u in enumerate(clips[: args.segment_clips])]
    for set_name, items in seg_sets.items():
        row = {}
        for method_name, method in METHODS.items():
            errors, failed = [], 0
            with span_method(method):
                for wave, u, shift in items:
                    ref = [(w.label, w.start + shift, w.end + shift) for w in u.reference.words]
                    try:
                        hyp = [(w.label, w.start, w.end) for w in segment(wave, u.transcript).words]
                    except NoSpeechError:   # the span held so much bed that the audio reads as noise
                        hyp, failed = [], failed + 1
                    errors += word_boundary_errors(ref, hyp)
            s = summary(errors, (0.020, 0.050))
            s["over_0.5s"] = int(np.sum(np.asarray(errors) > 0.5))
            s["no_speech_errors"] = failed
            row[method_name] = s
        figures["segment"][set_name] = row
        print(f"segment {set_name:20s} " + "  ".join(f"{m}: {r['within_20ms']:.1f}% <=20ms {r['within_50ms']:.1f}% <=50ms "
                                                     f"MAE {r['mae_ms']:.0f} ms >0.5s {r['over_0.5s']} NoSpeechError {r['no_speech_errors']}" for m, r in row.items()), flush=True)
    save("vad", figures, args.json)


if __name__ == "__main__":
    main()
