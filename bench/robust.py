"""Robustness benchmark: degraded real speech, ours and PocketSphinx side by side, and memory.

    python -m bench.align --degraded [--grid-limit N] [--json PATH]   # bench/results/align-degraded.json
    python -m bench.robust --rss [--json PATH]    # peak RSS aligning 1 and 10 minutes: robust-rss.json

1. Every degradation of :func:`bench.degrade.degraded_set` applied to the held-out GRID clips
   (word boundaries against the corpus alignment) and to the three short ``speech/praatio``
   recordings of other speakers (phone boundaries against their TextGrids; the 30 s MFA ones
   are left out to keep the run within minutes), reference timings carried over. Per row: % of
   boundaries within 20 ms, mean error, words more than 0.5 s off, and for ours how many of the
   recordings with such a word carry a warning (a misplacement the user is told about).
2. ``--rss``: peak resident memory of a fresh process aligning 1 and 10 minutes of concatenated
   held-out clips (``resource.getrusage``), and the time it took.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from bench.align_metrics import SILENCES, phone_boundary_errors, summary, word_boundary_errors
from bench.common import add_json_option, save
from bench.degrade import degraded_set
from bench.grid_split import GRID_DIR, held_out_ids, train_ids

FAR = 0.5
"""A word boundary further than this from the reference is a misplacement (issue 12's bound)."""

def run_degraded(grid_limit: int | None, sphinx, lexicon, sphinx_words) -> list[dict]:
    """One row per (degradation, system): the figures described in the module docstring."""
    from rewrite.audio import segment
    from tools.corpus import grid_clips, textgrid_speech
    from rewrite.errors import NoSpeechError
    from rewrite.media import load_audio

    clips = grid_clips(GRID_DIR, held_out_ids()[:grid_limit])
    speech = textgrid_speech(GRID_DIR.parent / "speech" / "praatio")   # the three short ones: 13 degradations x 2 systems
    waves = {u.id: load_audio(u.audio) for u in clips + speech}
    for u in clips + speech:
        sphinx.add_words(lexicon.transcribe(u.transcript).entries)
    babble = [load_audio(GRID_DIR / "video" / f"{i}.mp4") for i in train_ids()[:12]]   # other sentences, never scored

    def ours(wave, transcript):
        try:
            seg = segment(wave, transcript)
        except NoSpeechError:   # heavy noise taken for a steady sound: a failed alignment
            return [], [], ["failed"]
        return [(w.label, w.start, w.end) for w in seg.words], [(p.label, p.start, p.end) for p in seg.phones], seg.warnings

    def theirs(wave, transcript):
        try:
            words, phones = sphinx.align(wave, sphinx_words(lexicon, transcript))
        except RuntimeError:
            return [], [], ["failed"]
        return words, phones, []

    rows = []
    for k, degradation in enumerate([None] + degraded_set(babble)):
        name = "clean" if degradation is None else degradation.name
        shift = 0.0 if degradation is None else degradation.shift
        for system, align in (("ours", ours), ("pocketsphinx", theirs)):
            grid_errors, speech_errors, far, far_warned, failed = [], [], 0, 0, 0
            for n, u in enumerate(clips + speech):
                wave = waves[u.id] if degradation is None else degradation.apply(waves[u.id], 1000 * k + n)
                words, phones, warnings = align(wave, u.transcript)
                failed += warnings == ["failed"]
                words = [(w, a - shift, b - shift) for w, a, b in words]
                ref_words = [(w.label, w.start, w.end) for w in u.reference.words if w.label.lower() not in SILENCES]
                errors = word_boundary_errors(ref_words, words)
                if u.source == "grid":
                    grid_errors += errors
                else:
                    phones = [(p, a - shift, b - shift) for p, a, b in phones]
                    speech_errors += (phone_boundary_errors([(p.label, p.start, p.end) for p in u.reference.phones], phones)
                                      if phones else [1.0] * (2 * sum(p.label not in SILENCES for p in u.reference.phones)))
                if errors and max(errors) > FAR:
                    far += 1
                    far_warned += bool(warnings)
            g, s = summary(grid_errors), summary(speech_errors)
            rows.append({"degradation": name, "system": system, "grid_within_20ms": g["within_20ms"],
                         "grid_mae_ms": g["mae_ms"], "speech_within_20ms": s["within_20ms"],
                         "recordings": len(clips) + len(speech), "far": far, "far_warned": far_warned, "failed": failed})
            print(_row(rows[-1]), flush=True)
    return rows

def _row(r: dict) -> str:
    warned = f"{r['far_warned']}/{r['far']}" if r["system"] == "ours" else "-"
    return (f"| {r['degradation']} | {r['system']} | {r['grid_within_20ms']:.1f} | {r['grid_mae_ms']:.0f} | "
            f"{r['speech_within_20ms']:.1f} | {r['far']} | {warned} | {r['failed']} |")

TABLE_HEAD = ("| degradation | system | GRID word boundaries <= 20 ms (%) | GRID MAE (ms) | speech/ phone boundaries "
              "<= 20 ms (%, praatIO) | recordings with a word > 0.5 s off | ... of them warned | alignments failed |\n"
              "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |")

def peak_rss(minutes: float) -> dict:
    """Peak RSS (MB) and time of a fresh process that aligns ``minutes`` of held-out clips."""
    code = f"""
import resource, time, numpy as np
from bench.grid_split import GRID_DIR, held_out_ids
from rewrite.audio import segment
from tools.corpus import grid_clips
from rewrite.media import load_audio
clips = grid_clips(GRID_DIR, held_out_ids()[:40])
waves = [load_audio(u.audio) for u in clips]
segment(waves[0], clips[0].transcript)   # numba compilation, model loading
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
order = [k % len(clips) for k in range(int({minutes} * 60 / 3))]
wave = np.concatenate([waves[k] for k in order])
t0 = time.perf_counter()
seg = segment(wave, " ".join(clips[k].transcript for k in order))
print(wave.size / 16000 / 60, len(seg.words), time.perf_counter() - t0, base,
      resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, wave.nbytes / 1e6)
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parents[1]).stdout.split()
    audio_min, words, seconds, base, peak, audio_mb = map(float, out)
    return {"minutes": audio_min, "words": int(words), "seconds": seconds, "rss_before_mb": base, "peak_rss_mb": peak,
            "audio_mb": audio_mb}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rss", action="store_true", help="peak RSS aligning 1 and 10 minutes (fresh processes)")
    add_json_option(parser)
    args = parser.parse_args()
    if not args.rss:
        parser.error("the degraded set runs from python -m bench.align --degraded (it needs its PocketSphinx); give --rss here")
    results = [peak_rss(m) for m in (1, 10)]
    for r in results:
        print(f"{r['minutes']:.1f} min, {r['words']} words: {r['seconds']:.1f} s, peak RSS {r['peak_rss_mb']:.0f} MB "
              f"(after loading: {r['rss_before_mb']:.0f} MB; the audio itself {r['audio_mb']:.0f} MB)")
    save("robust-rss", results, args.json)


if __name__ == "__main__":
    main()
