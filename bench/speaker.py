"""Speaker models (:mod:`rewrite.audio.speaker`): the automatic choice with and without the
speaker model of a subject's footage, side by side in one run.

    OMP_NUM_THREADS=1 python -m bench.speaker [--grid-footage 10] [--grid-test 20] [--json PATH]
                                              # bench/results/speaker.json

``auto`` is ``segment(wave, text)``; ``auto+speaker`` is ``segment(wave, text, speaker=...)``
with a speaker model made as a subject build makes it: from footage the aligner itself
segmented (forced alignment with the transcripts), never from reference timings.

1. ``../shared/data/speech/mfa`` (one male speaker the shipped GMMs never heard, 3 recordings):
   leave-one-out, the speaker model of two recordings, phone boundaries of the third within 20 ms
   of the reference TextGrid (``bench.align``'s pairing), pooled; clean, and through a phone
   channel (``bench.degrade.phone_band``: 300-3400 Hz, 8 kHz, mu-law) on footage and line alike.
2. GRID s1 (the footage speaker of the shipped GMMs): the speaker model of ``--grid-footage``
   training clips, word boundaries of ``--grid-test`` held-out clips within 20 ms, clean and
   through the phone channel (the model made from the clean footage).
3. Another voice than the footage's (the choice must not keep a model that fails): the MFA
   lines with the GRID speaker's model, and GRID lines with the MFA speaker's.

Each row also counts the lines that kept a speaker copy (``speaker_kept``, from
``Segmentation.acoustic_fits``) and the alignment seconds of both systems.
"""

from __future__ import annotations

import argparse
import time

from bench.align_metrics import phone_boundary_errors, summary, word_boundary_errors
from bench.common import add_json_option, save
from bench.degrade import phone_band
from bench.grid_split import GRID_DIR, held_out_ids, train_ids
from rewrite.audio import segment, speaker
from rewrite.audio.segmentation import Segmentation
from rewrite.media import load_audio
from tools.corpus import grid_clips, textgrid_speech

SPEECH_DIR = GRID_DIR.parent / "speech"
SYSTEMS = ("auto", "auto+speaker")


def _speaker_kept(seg: Segmentation) -> bool:
    """Whether the alignment kept a speaker copy (the first of its fits)."""
    return bool(seg.acoustic_fits) and next(iter(seg.acoustic_fits)).endswith("+speaker")


def _measure(lines, model: speaker.SpeakerModel, errors_of) -> dict:
    """Both systems on ``lines`` (``(wave, transcript, reference)``): pooled errors, speaker picks, seconds."""
    out: dict = {"errors": {s: [] for s in SYSTEMS}, "seconds": dict.fromkeys(SYSTEMS, 0.0),
                 "speaker_kept": 0, "lines": len(lines)}
    for wave, text, ref in lines:
        for name, kwargs in zip(SYSTEMS, ({}, {"speaker": model})):
            t0 = time.perf_counter()
            seg = segment(wave, text, **kwargs)
            out["seconds"][name] += time.perf_counter() - t0
            out["errors"][name] += errors_of(ref, seg)
            out["speaker_kept"] += name == "auto+speaker" and _speaker_kept(seg)
    return out


def _pooled(parts: list[dict]) -> dict:
    """Measurements of several runs of :func:`_measure` as one."""
    return {"errors": {s: [e for p in parts for e in p["errors"][s]] for s in SYSTEMS},
            "seconds": {s: sum(p["seconds"][s] for p in parts) for s in SYSTEMS},
            "speaker_kept": sum(p["speaker_kept"] for p in parts), "lines": sum(p["lines"] for p in parts)}


def _phone_errors(ref: Segmentation, seg: Segmentation) -> list[float]:
    return phone_boundary_errors([(p.label, p.start, p.end) for p in ref.phones], [(p.label, p.start, p.end) for p in seg.phones])


def _word_errors(ref: Segmentation, seg: Segmentation) -> list[float]:
    return word_boundary_errors([(w.label, w.start, w.end) for w in ref.words], [(w.label, w.start, w.end) for w in seg.words])


def leave_one_out(utts, waves) -> tuple[dict, dict]:
    """Per held-out recording, the speaker model of the others' self-segmented footage: the
    pooled measurement, and each recording's boundaries within 20 ms under both systems."""
    footage = {u.id: segment(waves[u.id], u.transcript) for u in utts}   # what a subject build stores
    parts, by_recording = [], {}
    for u in utts:
        model = speaker.estimate([(waves[o.id], footage[o.id]) for o in utts if o.id != u.id])
        part = _measure([(waves[u.id], u.transcript, u.reference)], model, _phone_errors)
        by_recording[u.id] = {s: summary(part["errors"][s])["within_20ms"] for s in SYSTEMS}
        parts.append(part)
    return _pooled(parts), by_recording


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grid-footage", type=int, default=10, help="GRID training clips the GRID speaker model is made of")
    parser.add_argument("--grid-test", type=int, default=20, help="GRID held-out clips to align")
    add_json_option(parser)
    args = parser.parse_args()

    utts = textgrid_speech(SPEECH_DIR / "mfa")
    clean = {u.id: load_audio(u.audio) for u in utts}
    rows: list[dict] = []

    def add(name: str, measured: dict, by_recording: dict | None = None) -> None:
        a, b = (summary(measured["errors"][s]) for s in SYSTEMS)
        seconds = measured["seconds"]
        rows.append({"row": name, "auto": a, "auto+speaker": b, "speaker_kept": measured["speaker_kept"],
                     "lines": measured["lines"], "align_seconds": seconds,
                     **({"by_recording": by_recording} if by_recording else {})})
        print(f"{name:62s} {a['within_20ms']:5.1f}% -> {b['within_20ms']:5.1f}%  MAE {a['mae_ms']:4.0f} -> "
              f"{b['mae_ms']:4.0f} ms  speaker kept {measured['speaker_kept']}/{measured['lines']}  "
              f"time x{seconds['auto+speaker'] / seconds['auto']:.2f}")

    add("speech/mfa, leave-one-out (phones)", *leave_one_out(utts, clean))
    add("speech/mfa phone band 8 kHz, leave-one-out (phones)",
        *leave_one_out(utts, {k: phone_band(w) for k, w in clean.items()}))

    ids = train_ids()
    footage_clips = grid_clips(GRID_DIR, ids[::max(1, len(ids) // args.grid_footage)][:args.grid_footage])
    grid_model = speaker.estimate((w, segment(w, c.transcript)) for c in footage_clips for w in [load_audio(c.audio)])
    mfa_model = speaker.estimate([(clean[u.id], segment(clean[u.id], u.transcript)) for u in utts])
    tests = [(load_audio(c.audio), c.transcript, c.reference) for c in grid_clips(GRID_DIR, held_out_ids()[:args.grid_test])]
    add(f"GRID s1, {len(tests)} held-out clips (words)", _measure(tests, grid_model, _word_errors))
    add("GRID s1 held-out, phone band 8 kHz (words; model of clean footage)",
        _measure([(phone_band(w), t, r) for w, t, r in tests], grid_model, _word_errors))
    add("other voice: GRID clips, MFA speaker's model (words)", _measure(tests, mfa_model, _word_errors))
    add("other voice: MFA lines, GRID speaker's model (phones)",
        _measure([(clean[u.id], u.transcript, u.reference) for u in utts], grid_model, _phone_errors))
    save("speaker", {"grid_footage_seconds": grid_model.info["footage_seconds"], "rows": rows}, args.json)


if __name__ == "__main__":
    main()
