"""Audio analysis benchmark: our aligner/recogniser (each acoustic model, and the automatic
choice) side by side with PocketSphinx.

    python -m bench.align [--grid-limit N] [--json PATH]        # bench/results/align.json
    python -m bench.align --tuning [--adapt]                    # ours on the tuning sets of docs/audio.md
    python -m bench.align --degraded [--grid-limit N]           # degraded copies (bench/robust.py): align-degraded.json

1. GRID held-out clips (``bench/grid_split.py``): word-boundary error against the corpus' word
   alignments (% of word starts/ends within 20 ms, mean absolute error).
2. ``../shared/data/speech`` (MFA and praatIO recordings): phone-boundary error against the
   reference TextGrids, both systems mapped to the same 39-phoneme set (% within 20 and 25 ms,
   MAE) over the phones the two phone strings agree on (edit-distance pairing). A recording a
   system fails to align counts the start and end of every non-silence reference phone as 1 s
   errors, as a failed GRID clip does; the "every system aligned" rows leave such recordings out
   for all systems.
3. Free phone recognition on the GRID held-out clips (phone error rate against the lexicon
   pronunciations of the transcript, closest variant per word) and on ``speech/`` (against the
   reference phone tier), silences excluded.
4. Speed: real-time factor of forced alignment (audio seconds per second of compute, one
   thread), both systems on the same audio in the same run; and ours on 3 and 12 minutes of
   concatenated held-out clips (time and peak traced memory: linear time, bounded decoder memory).
5. Agreement with PocketSphinx's word boundaries on Debian ``pocketsphinx-testdata``'s real
   recordings of other speakers (when installed: ``apt-get install pocketsphinx-testdata``).

Every system gets the same words (our normaliser and lexicon); words PocketSphinx's dictionary
lacks are added to it with our pronunciation. PocketSphinx (PyPI ``pocketsphinx`` 5.x, en-us
model shipped in the wheel) is a bench-only dependency.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from bench.align_metrics import (
    SILENCES, matched_word_errors, phone_boundary_errors, phone_boundary_pairs, summary, word_boundary_errors)
from bench.common import add_json_option, save
from bench.grid_split import GRID_DIR, held_out_ids
from rewrite.audio import segment
from rewrite.audio.lexicon import default_lexicon
from rewrite.audio.recognize import phone_errors
from rewrite.audio.text import is_noise_marker
from rewrite.media import load_audio
from tools.corpus import grid_clips, textgrid_speech

SPEECH_DIR = GRID_DIR.parent / "speech"
SILENCE_WORDS = frozenset({"<s>", "</s>", "<sil>", "[noise]", "sil"})


class Sphinx:
    """PocketSphinx 5 forced alignment (two passes) and all-phone recognition."""

    def __init__(self) -> None:
        import pocketsphinx

        self._ps = pocketsphinx
        self._added: dict[str, str] = {}
        self.aligner = pocketsphinx.Decoder(loglevel="FATAL")
        self.phone_loop = pocketsphinx.Decoder(
            allphone=pocketsphinx.get_model_path("en-us/en-us-phone.lm.bin"), lm=None,
            beam=1e-20, pbeam=1e-20, lw=2.0, loglevel="FATAL")

    def add_words(self, entries) -> None:
        for entry in entries:
            if entry.pronunciations and not is_noise_marker(entry.word):
                self._added[entry.word] = " ".join(entry.pronunciations[0])
        self._add_words_to(self.aligner)

    def _add_words_to(self, decoder) -> None:
        for word, phones in self._added.items():
            if decoder.lookup_word(word) is None:
                decoder.add_word(word, phones, True)

    @staticmethod
    def _pcm(wave: np.ndarray) -> bytes:
        return (np.clip(wave, -1.0, 1.0) * 32767).astype(np.int16).tobytes()

    def align(self, wave: np.ndarray, words: list[str]):
        """Word and phone intervals ``(label, start, end)`` in seconds.

        A decoder that fails once is replaced by a fresh one and the clip retried (a decoder
        reused after a failure was seen to fail on clips it aligns when new); only a second
        failure counts.
        """
        try:
            return self._align(wave, words)
        except RuntimeError:
            self.aligner = self._ps.Decoder(loglevel="FATAL")
            self._add_words_to(self.aligner)
            return self._align(wave, words)

    def _align(self, wave: np.ndarray, words: list[str]):
        pcm = self._pcm(wave)
        d = self.aligner
        d.set_align_text(" ".join(words))
        d.start_utt(); d.process_raw(pcm, full_utt=True); d.end_utt()
        d.set_alignment()
        d.start_utt(); d.process_raw(pcm, full_utt=True); d.end_utt()
        word_items, phone_items = [], []
        for word in d.get_alignment():
            if word.name.lower() not in SILENCE_WORDS:
                word_items.append((word.name.lower(), word.start / 100, (word.start + word.duration) / 100))
            for ph in word:
                label = "sil" if ph.name.upper() == "SIL" else ph.name.upper()
                phone_items.append((label, ph.start / 100, (ph.start + ph.duration) / 100))
        return word_items, phone_items

    def recognize(self, wave: np.ndarray) -> list[str]:
        d = self.phone_loop
        d.start_utt(); d.process_raw(self._pcm(wave), full_utt=True); d.end_utt()
        return [s.word.upper() for s in d.seg() if s.word.upper() not in ("SIL", "(NULL)", "<S>", "</S>", "+NSN+", "+SPN+")]


def _sphinx_words(lexicon, transcript: str) -> list[str]:
    """The transcript's words for PocketSphinx: noise markers (``<vocnoise>``) left out, its
    decoder inserts its own fillers."""
    return [w for w in lexicon.transcribe(transcript).words if not is_noise_marker(w)]


def _spoken(words: list[tuple[str, float, float]], spoken: bool) -> list[tuple[str, float, float]]:
    """The words (``spoken``) or the noise markers of a word list: the largest word error is over
    words said; a marker's reference (MFA's ``<VOCNOISE>`` inside a 1.5 s silence of its own phone
    tier) is no word boundary, and PocketSphinx reports none."""
    return [w for w in words if is_noise_marker(w[0]) != spoken]


def _ours(adapt_speaker: bool | None, acoustic: str | None = None):
    def align(wave, transcript):
        seg = segment(wave, transcript, adapt_speaker=adapt_speaker, acoustic=acoustic)
        return ([(w.label, w.start, w.end) for w in seg.words], [(p.label, p.start, p.end) for p in seg.phones])

    def recognize(wave):
        return [p.label for p in segment(wave, adapt_speaker=adapt_speaker, acoustic=acoustic).phones
                if p.label not in ("sil", "sp")]

    return align, recognize


# Systems compared: ``ours`` is the default (both models, each with its default adaptation, the
# better-fitting alignment kept: ``rewrite.audio.choice``); ``ours-grid``/``ours-sphinx``: one
# acoustic model only, no adaptation; ``+adapt``: MLLR to the recording.


def _voice_of(wave) -> str:
    from rewrite.audio.adapt import choose_model, shipped_models
    from rewrite.audio.features import features

    return choose_model(shipped_models(), features(wave))[0].name


def _long_audio(clips, waves) -> list[dict]:
    """Time and peak traced memory of aligning 3 and 12 minutes of concatenated held-out clips."""
    import tracemalloc

    out = []
    for minutes in (3, 12):
        order = [clips[k % len(clips)] for k in range(int(minutes * 60 / 3))]
        wave = np.concatenate([waves[u.id] for u in order])
        text = " ".join(u.transcript for u in order)
        tracemalloc.start()
        t0 = time.perf_counter()
        seg = segment(wave, text)
        elapsed = time.perf_counter() - t0
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        out.append({"minutes": wave.size / 16000 / 60, "words": len(seg.words), "seconds": elapsed,
                    "rtf": wave.size / 16000 / elapsed, "peak_mb": peak / 1e6, "audio_mb": wave.nbytes / 1e6})
    return out


TESTDATA_DIR = Path("/usr/share/pocketsphinx/test/data")
"""Debian ``pocketsphinx-testdata``: real recordings of other speakers with transcripts (5 LibriVox
sentences, 5 "cards" commands, ``goforward``), no reference timings."""


def testdata_items() -> list[tuple[str, Path, str]]:
    """``(id, audio, transcript)`` of the testdata recordings (empty when the package is absent)."""
    import re

    items = []
    for folder, listing in (("librivox", "transcription"), ("cards", "cards.transcription")):
        path = TESTDATA_DIR / folder / listing
        for line in path.read_text().splitlines() if path.exists() else []:
            match = re.match(r"<s> (.*?)\s*</s> \((.*)\)", line.strip())
            if match:
                items.append((match.group(2), TESTDATA_DIR / folder / f"{match.group(2)}.wav", match.group(1)))
    return items


def testdata_agreement(systems: dict, sphinx: "Sphinx") -> dict:
    """Per system, its word boundaries against PocketSphinx's on the testdata recordings (no
    reference timings exist: agreement, not accuracy): % within 20 ms and the largest difference."""
    lexicon = default_lexicon()
    out: dict[str, list[float]] = {name: [] for name in systems if name != "pocketsphinx"}
    for _, audio, transcript in testdata_items():
        wave = load_audio(audio)
        sphinx.add_words(lexicon.transcribe(transcript).entries)
        theirs = sphinx.align(wave, _sphinx_words(lexicon, transcript))[0]
        for name in out:
            out[name] += matched_word_errors(theirs, systems[name][0](wave, transcript)[0])
    return {name: {**summary(errs, (0.020,)), "max_s": max(errs, default=0.0)} for name, errs in out.items()}


def run(grid_limit: int | None) -> dict:
    lexicon = default_lexicon()
    sphinx = Sphinx()
    clips = grid_clips(GRID_DIR, held_out_ids()[:grid_limit])
    speech = textgrid_speech(SPEECH_DIR / "mfa") + textgrid_speech(SPEECH_DIR / "praatio")
    waves = {u.id: load_audio(u.audio) for u in clips + speech}
    texts = {u.id: lexicon.transcribe(u.transcript) for u in clips + speech}
    for text in texts.values():
        sphinx.add_words(text.entries)
    systems = {"ours": _ours(None), "ours-grid": _ours(False, "grid"), "ours-sphinx": _ours(False, "sphinx"),
               "ours-sphinx+adapt": _ours(True, "sphinx"), "pocketsphinx": (
        lambda wave, transcript: sphinx.align(wave, _sphinx_words(lexicon, transcript)), sphinx.recognize)}
    for align_fn, recognize_fn in systems.values():  # warm-up: numba compilation, model loading
        align_fn(waves[clips[0].id], clips[0].transcript)
        recognize_fn(waves[clips[0].id])

    word_err: dict[str, dict[str, list[float]]] = {s: {} for s in systems}   # system -> clip -> errors
    phone_err: dict[str, dict[str, list[float]]] = {s: {} for s in systems}
    speech_word_err: dict[str, dict[str, list[float]]] = {s: {} for s in systems}
    marker_err: dict[str, dict[str, list[float]]] = {s: {} for s in systems}   # noise markers (<VOCNOISE>)
    failed: set[str] = set()   # utterances some system could not align
    by_recording: dict[str, dict[str, dict]] = {}
    align_time = {s: 0.0 for s in systems}
    failures = {s: 0 for s in systems}
    per_edits = {s: 0 for s in systems}
    per_ref = 0
    speech_per_edits = {s: 0 for s in systems}
    speech_per_ref = 0
    audio_seconds = 0.0
    voices: dict[str, int] = {}
    speech_voice: dict[str, str] = {}

    def timed_align(name, wave, transcript):
        t0 = time.perf_counter()
        try:
            out = systems[name][0](wave, transcript)
        except RuntimeError:  # PocketSphinx finds no alignment: every boundary counts as missed
            failures[name] += 1
            failed.add(current[0])
            out = ([], [])
        align_time[name] += time.perf_counter() - t0
        return out

    current = [""]
    for u in clips + speech:
        current[0] = u.id
        wave = waves[u.id]
        audio_seconds += wave.size / 16000
        voice = _voice_of(wave)
        voices[voice] = voices.get(voice, 0) + 1
        if u.source != "grid":
            speech_voice[u.id] = voice
        for name in systems:
            hyp_words, hyp_phones = timed_align(name, wave, u.transcript)
            if u.source == "grid":
                word_err[name][u.id] = word_boundary_errors([(w.label, w.start, w.end) for w in u.reference.words], hyp_words)
            else:
                reference = [(p.label, p.start, p.end) for p in u.reference.phones]
                if not hyp_phones:  # the system failed: as on GRID, every reference boundary counts as a 1 s error
                    errors = [1.0] * (2 * sum(label not in SILENCES for label, _, _ in reference))
                else:
                    errors = phone_boundary_errors(reference, hyp_phones)
                phone_err[name][u.id] = errors
                ref_words = [(w.label, w.start, w.end) for w in u.reference.words]
                speech_word_err[name][u.id] = matched_word_errors(_spoken(ref_words, True), _spoken(hyp_words, True))
                if _spoken(hyp_words, False):
                    marker_err[name][u.id] = matched_word_errors(_spoken(ref_words, False), _spoken(hyp_words, False))
                by_recording.setdefault(u.id, {})[name] = summary(errors, (0.020, 0.025))
        if u.source == "grid":
            prons = [e.pronunciations for e in texts[u.id].entries]
            per_ref += sum(len(p[0]) for p in prons)
            for name in systems:
                per_edits[name] += phone_errors(prons, systems[name][1](wave))
        else:   # the reference phone tier itself is the reference string
            reference = [[[p.label]] for p in u.reference.phones if p.label not in SILENCES]
            speech_per_ref += len(reference)
            for name in systems:
                speech_per_edits[name] += phone_errors(reference, systems[name][1](wave))
    long_audio = _long_audio(clips, waves)
    results = {"long_audio": long_audio, "testdata_agreement": testdata_agreement(systems, sphinx),
               "testdata_recordings": len(testdata_items()), "grid_clips": len(clips), "speech_recordings": len(speech), "audio_seconds": audio_seconds,
               "voice_chosen": voices, "systems": {}, "speech_by_recording": by_recording}
    def pooled(errors: dict[str, list[float]], only_common: bool) -> list[float]:
        return [e for uid, errs in errors.items() if not (only_common and uid in failed) for e in errs]

    results["failed_utterances"] = sorted(failed)
    results["speech_voice"] = speech_voice
    for name in systems:
        results["systems"][name] = {
            "grid_word_boundaries": summary(pooled(word_err[name], False), (0.020,)),
            "grid_word_boundaries_common": summary(pooled(word_err[name], True), (0.020,)),
            "speech_phone_boundaries": summary(pooled(phone_err[name], False), (0.020, 0.025)),
            "speech_phone_boundaries_common": summary(pooled(phone_err[name], True), (0.020, 0.025)),
            "grid_phone_error_rate_pct": 100.0 * per_edits[name] / max(1, per_ref),
            "speech_phone_error_rate_pct": 100.0 * speech_per_edits[name] / max(1, speech_per_ref),
            "align_rtf": audio_seconds / max(align_time[name], 1e-9),
            "alignment_failures": failures[name],
            "max_word_error_s": max([e for errs in word_err[name].values() for e in errs]
                                    + [e for errs in speech_word_err[name].values() for e in errs], default=0.0),
            "max_noise_marker_error_s": max([e for errs in marker_err[name].values() for e in errs], default=0.0),
        }
    return results


def print_table(r: dict) -> None:
    names = list(r["systems"])
    rows = [
        (f"GRID word boundaries within 20 ms (%, {r['grid_clips']} held-out clips)", ("grid_word_boundaries", "within_20ms"), "{:.1f}"),
        ("GRID word boundary MAE (ms)", ("grid_word_boundaries", "mae_ms"), "{:.1f}"),
        ("... on the clips every system aligned: within 20 ms (%)", ("grid_word_boundaries_common", "within_20ms"), "{:.1f}"),
        ("... on the clips every system aligned: MAE (ms)", ("grid_word_boundaries_common", "mae_ms"), "{:.1f}"),
        (f"speech/ phone boundaries within 20 ms (%, {r['speech_recordings']} recordings)", ("speech_phone_boundaries", "within_20ms"), "{:.1f}"),
        ("speech/ phone boundaries within 25 ms (%)", ("speech_phone_boundaries", "within_25ms"), "{:.1f}"),
        ("speech/ phone boundary MAE (ms)", ("speech_phone_boundaries", "mae_ms"), "{:.1f}"),
        ("speech/ phone boundaries scored (matched, or missed by a failed alignment)", ("speech_phone_boundaries", "n"), "{:d}"),
        ("... on the recordings every system aligned: within 20 ms (%)", ("speech_phone_boundaries_common", "within_20ms"), "{:.1f}"),
        ("... on the recordings every system aligned: within 25 ms (%)", ("speech_phone_boundaries_common", "within_25ms"), "{:.1f}"),
        ("... on the recordings every system aligned: MAE (ms)", ("speech_phone_boundaries_common", "mae_ms"), "{:.1f}"),
        ("GRID free phone recognition: phone error rate (%)", ("grid_phone_error_rate_pct",), "{:.1f}"),
        ("speech/ free phone recognition: phone error rate (%)", ("speech_phone_error_rate_pct",), "{:.1f}"),
        ("largest word error anywhere (s)", ("max_word_error_s",), "{:.2f}"),
        ("largest noise-marker error (s; speech/, against MFA's marker)", ("max_noise_marker_error_s",), "{:.2f}"),
        ("forced alignment speed (x real time, 1 thread)", ("align_rtf",), "{:.0f}"),
        ("alignments that failed", ("alignment_failures",), "{:d}"),
    ]
    print("| measure | " + " | ".join(names) + " |\n| --- |" + " ---: |" * len(names))
    for label, keys, fmt in rows:
        cells = []
        for name in names:
            value = r["systems"][name]
            for key in keys:
                value = value[key]
            cells.append(fmt.format(value))
        print(f"| {label} | " + " | ".join(cells) + " |")
    ours, ps = r["systems"]["ours"], r["systems"]["pocketsphinx"]
    print(f"\nspeed ratio ours / PocketSphinx (same run): {ours['align_rtf'] / ps['align_rtf']:.2f}; "
          f"{r['audio_seconds']:.0f} s of audio aligned by each; voice model chosen: {r['voice_chosen']}; "
          f"not aligned by some system: {', '.join(r['failed_utterances']) or 'none'}")
    for name, agree in r["testdata_agreement"].items():
        print(f"  pocketsphinx-testdata ({r['testdata_recordings']} recordings): {name} word boundaries within 20 ms of "
              f"PocketSphinx's {agree['within_20ms']:.1f} %, largest difference {agree['max_s']:.2f} s")
    for item in r["long_audio"]:
        print(f"  long audio: {item['minutes']:.1f} min, {item['words']} words aligned in {item['seconds']:.1f} s "
              f"({item['rtf']:.0f}x real time), peak traced memory {item['peak_mb']:.0f} MB (the audio itself {item['audio_mb']:.0f} MB)")
    for rec, by in r["speech_by_recording"].items():
        print(f"  {rec} ({r['speech_voice'][rec]} model): " + "; ".join(f"{s} {v['within_20ms']:.1f}% <=20 ms, MAE {v['mae_ms']:.1f} ms (n={v['n']})" for s, v in by.items()))


TUNING_CLIPS = 30
TUNING_PERTURBATION = {"speed": 1.1, "snr_db": 15.0, "noise_slope": 1.0}
"""GRID-perturbed: a shorter vocal tract and faster speech (speed 1.1) in pink noise at 15 dB SNR."""


def _grid_perturbed(clips, waves, group: int = 10) -> list[tuple[np.ndarray, str, list[tuple[str, float, float]]]]:
    """``(wave, transcript, reference words)`` of the clips concatenated ``group`` at a time
    (~30 s, as long as the MFA recordings, where drifts happen) and perturbed
    (:data:`TUNING_PERTURBATION`, noise seed = group number)."""
    from tools.train import Perturbation, perturb

    speed = TUNING_PERTURBATION["speed"]
    out = []
    for k in range(0, len(clips), group):
        part = clips[k:k + group]
        ref, offset = [], 0.0
        for u in part:
            ref += [(w.label, (w.start + offset) / speed, (w.end + offset) / speed) for w in u.reference.words]
            offset += waves[u.id].size / 16000
        wave = perturb(np.concatenate([waves[u.id] for u in part]), Perturbation(**TUNING_PERTURBATION, seed=k // group))
        out.append((wave, " ".join(u.transcript for u in part), ref))
    return out


def tuning(adapt_speaker: bool) -> str:
    """One line of our aligner's figures on the tuning sets of docs/audio.md (GRID: the first
    :data:`TUNING_CLIPS` held-out clips; GRID-perturbed: the same clips, :func:`_grid_perturbed`)
    and on ``speech/``, which is reported to look at, never to choose on."""
    align_fn = _ours(adapt_speaker)[0]
    clips = grid_clips(GRID_DIR, held_out_ids()[:TUNING_CLIPS])
    waves = {u.id: load_audio(u.audio) for u in clips}
    grid = [e for u in clips for e in word_boundary_errors(
        [(w.label, w.start, w.end) for w in u.reference.words], align_fn(waves[u.id], u.transcript)[0])]
    perturbed = [e for wave, text, ref in _grid_perturbed(clips, waves) for e in word_boundary_errors(ref, align_fn(wave, text)[0])]
    speech, by_recording = [], []
    for u in textgrid_speech(SPEECH_DIR / "mfa") + textgrid_speech(SPEECH_DIR / "praatio"):
        errors = phone_boundary_errors([(p.label, p.start, p.end) for p in u.reference.phones], align_fn(load_audio(u.audio), u.transcript)[1])
        speech += errors
        by_recording.append(f"{u.id} {summary(errors)['within_20ms']:.0f}")
    g, p, sp = summary(grid), summary(perturbed), summary(speech, (0.020, 0.025))
    return (f"GRID {g['within_20ms']:.1f} % / {g['mae_ms']:.1f} ms | GRID-perturbed {p['within_20ms']:.1f} % / {p['mae_ms']:.0f} ms | "
            f"speech/ {sp['within_20ms']:.1f} % (25 ms: {sp['within_25ms']:.1f} %) / {sp['mae_ms']:.0f} ms ({', '.join(by_recording)})")


def plot_alignments(out: Path, sphinx: Sphinx) -> None:
    """Spectrograms of one held-out GRID clip and one speech recording with the phone boundaries
    of the reference, ours and PocketSphinx drawn under them (``docs/audio-alignment.png``)."""
    import librosa
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lexicon = default_lexicon()
    grid = grid_clips(GRID_DIR, held_out_ids()[:1])[0]
    speech = textgrid_speech(SPEECH_DIR / "praatio")[0]
    fig, axes = plt.subplots(2, 1, figsize=(14, 8))
    for ax, utt in zip(axes, (grid, speech)):
        wave = load_audio(utt.audio)
        sphinx.add_words(lexicon.transcribe(utt.transcript).entries)
        ours = segment(wave, utt.transcript)
        rows = [("ours", [(p.label, p.start, p.end) for p in ours.phones]),
                ("PocketSphinx", sphinx.align(wave, _sphinx_words(lexicon, utt.transcript))[1])]
        if utt.reference.phones:
            rows.insert(0, ("reference", [(p.label, p.start, p.end) for p in utt.reference.phones]))
        else:  # GRID has word references only
            rows.insert(0, ("reference words", [(w.label, w.start, w.end) for w in utt.reference.words]))
        mel = librosa.power_to_db(librosa.feature.melspectrogram(y=wave, sr=16000, hop_length=160, n_mels=64))
        duration = wave.size / 16000
        ax.imshow(mel, origin="lower", aspect="auto", extent=(0, duration, len(rows), len(rows) + 4), cmap="magma")
        for k, (name, items) in enumerate(rows):
            y = len(rows) - 1 - k
            ax.text(-0.01 * duration, y + 0.5, name, ha="right", va="center", fontsize=9)
            for label, start, end in items:
                ax.add_patch(plt.Rectangle((start, y + 0.05), end - start, 0.9, fill=False, lw=0.6))
                ax.text((start + end) / 2, y + 0.5, label, ha="center", va="center", fontsize=6)
                if name == "reference":  # reference phone boundaries across the spectrogram
                    ax.axvline(start, color="cyan", lw=0.3, alpha=0.5)
        ax.set_xlim(0, duration)
        ax.set_ylim(0, len(rows) + 4)
        ax.set_yticks([])
        ax.set_xlabel("seconds")
        ax.set_title(f"{utt.id} ({utt.source}): \"{utt.transcript}\"", fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=110)


def plot_drift(out: Path, sphinx: Sphinx) -> None:
    """Per ``speech/`` recording, the signed error of every matched phone boundary against the
    reference time, ours and PocketSphinx's, with the reference words along the time axis: where
    an alignment drifts, and after which word (``docs/audio-drift.png``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lexicon = default_lexicon()
    speech = textgrid_speech(SPEECH_DIR / "mfa") + textgrid_speech(SPEECH_DIR / "praatio")
    fig, axes = plt.subplots(len(speech), 1, figsize=(15, 2.6 * len(speech)))
    for ax, utt in zip(axes, speech):
        wave = load_audio(utt.audio)
        sphinx.add_words(lexicon.transcribe(utt.transcript).entries)
        ref = [(p.label, p.start, p.end) for p in utt.reference.phones]
        ours = [(p.label, p.start, p.end) for p in segment(wave, utt.transcript).phones]
        try:
            theirs = sphinx.align(wave, _sphinx_words(lexicon, utt.transcript))[1]
        except RuntimeError:
            theirs = []
        for name, hyp, colour in (("ours", ours, "tab:blue"), ("PocketSphinx", theirs, "tab:orange")):
            pairs = phone_boundary_pairs(ref, hyp)
            within = summary([abs(h - r) for r, h in pairs])["within_20ms"]   # the table's rounding
            ax.plot([r for r, _ in pairs], [1000 * (h - r) for r, h in pairs], ".-", ms=2, lw=0.7, color=colour,
                    label=f"{name}: {within:.0f}% within 20 ms" if pairs else f"{name}: no alignment")
        ax.axhspan(-20, 20, color="green", alpha=0.15)
        ax.set_yscale("symlog", linthresh=50)
        low, high = ax.get_ylim()
        ticks = [t for t in (-1000, -100, -20, 0, 20, 100, 1000) if low <= t <= high]
        ax.set_yticks(ticks, [str(t) for t in ticks])
        for word in utt.reference.words:
            ax.text((word.start + word.end) / 2, 0.02, word.label, transform=ax.get_xaxis_transform(),
                    rotation=90, fontsize=6, ha="center", va="bottom", color="0.3")
        ax.set_xlim(0, utt.reference.duration)
        ax.set_ylabel("error (ms)")
        ax.set_title(f"{utt.id}: phone boundary error (hypothesis - reference) over time", fontsize=9)
        ax.legend(loc="upper right", fontsize=7)
    axes[-1].set_xlabel("reference time (s)")
    fig.tight_layout()
    fig.savefig(out, dpi=90)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grid-limit", type=int, default=None, help="only the first N held-out GRID clips")
    add_json_option(parser)
    parser.add_argument("--plot", type=Path, help="also draw the alignments of two recordings into this PNG")
    parser.add_argument("--drift", type=Path, help="also draw the phone boundary errors over time of every speech/ recording")
    parser.add_argument("--skip-run", action="store_true", help="only draw (--plot, --drift), no measurement")
    parser.add_argument("--tuning", action="store_true",
                        help="instead of the comparison: our figures on the tuning sets of docs/audio.md (and speech/)")
    parser.add_argument("--adapt", action="store_true", help="with --tuning: speaker adaptation on")
    parser.add_argument("--degraded", action="store_true",
                        help="instead of the comparison: both systems on degraded copies (bench/degrade.py, bench/robust.py)")
    args = parser.parse_args()
    if args.degraded:
        from bench.robust import TABLE_HEAD, run_degraded

        print(TABLE_HEAD)
        rows = run_degraded(args.grid_limit, Sphinx(), default_lexicon(), _sphinx_words)
        save("align-degraded", rows, args.json)
        return
    if args.tuning:
        print(tuning(args.adapt))
        return
    if args.plot:
        plot_alignments(args.plot, Sphinx())
    if args.drift:
        plot_drift(args.drift, Sphinx())
    if args.skip_run:
        return
    results = run(args.grid_limit)
    print_table(results)
    save("align", results, args.json)


if __name__ == "__main__":
    main()
