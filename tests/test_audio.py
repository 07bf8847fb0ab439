"""Phoneme segmentation on real speech: the bundled GRID sample's held-out clips.

The acoustic models never saw these clips (bench/grid_split.py holds them out of training).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from rewrite.audio import Segmentation, read, segment
from tools.corpus import read_grid_align
from rewrite.errors import NoSpeechError, UserError
from rewrite.media import load_audio
from rewrite.resources import sample_dir

SAMPLE = sample_dir() / "grid_s1"
HELD_OUT = ("bbaf2n", "bbbm3a", "bgan4n", "bbws9s")
SR = 16000
REWRITE = [sys.executable, "-c", "import sys; from rewrite.cli import main; sys.exit(main())"]


def _clip(clip_id: str) -> tuple[np.ndarray, str, Segmentation]:
    wave = load_audio(SAMPLE / "video" / f"{clip_id}.mp4")
    text = (SAMPLE / "transcripts" / f"{clip_id}.txt").read_text().strip()
    return wave, text, read_grid_align(SAMPLE / "align" / f"{clip_id}.align")


@pytest.fixture(scope="module")
def clips() -> dict[str, tuple[np.ndarray, str, Segmentation]]:
    return {clip_id: _clip(clip_id) for clip_id in HELD_OUT}


def _boundary_errors(ref: Segmentation, hyp: Segmentation, offset: float = 0.0) -> np.ndarray:
    assert [w.label for w in hyp.words] == [w.label for w in ref.words]
    return np.array([abs(h.start - offset - r.start) for r, h in zip(ref.words, hyp.words)]
                    + [abs(h.end - offset - r.end) for r, h in zip(ref.words, hyp.words)])


def test_held_out_clips_align_close_to_the_corpus_alignment(clips):
    errors = []
    for wave, text, ref in clips.values():
        seg = segment(wave, text)
        assert seg.duration == pytest.approx(wave.size / SR)
        assert not seg.warnings and not seg.guessed_words
        errors.append(_boundary_errors(ref, seg))
        # phones tile the recording, every word is covered by its phones
        assert seg.phones[0].start == 0.0 and seg.phones[-1].end == pytest.approx(seg.duration)
        assert all(a.end == pytest.approx(b.start) for a, b in zip(seg.phones, seg.phones[1:]))
        assert all(0.0 <= p.score <= 1.0 for p in seg.phones + seg.words)
    errors = np.concatenate(errors)
    assert np.mean(errors <= 0.020) >= 0.6, errors
    assert np.mean(errors) < 0.030, errors


def test_triphones_follow_the_aligned_phones(clips):
    wave, text, _ = clips["bbaf2n"]
    seg = segment(wave, text)
    names = [t.name for t in seg.triphones()]
    assert "sil-B-IH" in names and "B-IH-N" in names  # "bin" after the leading silence


def test_out_of_vocabulary_word_is_guessed_and_still_aligned(clips):
    wave, _, ref = clips["bbaf2n"]
    seg = segment(wave, "bin bloo at f two now")  # "bloo" is not in CMUdict
    assert seg.guessed_words == ["bloo"]
    assert any("bloo" in w for w in seg.warnings)
    errors = _boundary_errors(Segmentation([w if w.label != "blue" else type(w)("bloo", w.start, w.end) for w in ref.words],
                                           [], ref.duration), seg)
    assert np.median(errors) < 0.03


def test_noise_markers_are_tokens_with_a_garbage_pronunciation():
    from rewrite.audio.lexicon import default_lexicon
    from rewrite.audio.phones import NOISE

    text = default_lexicon().transcribe("gonna cough here <VOCNOISE> yeah, saying [adif] bunch {Breath  In} (cough)")
    assert text.words == ["gonna", "cough", "here", "<vocnoise>", "yeah", "saying", "[adif]", "bunch", "{breath in}", "cough"]
    assert [e.pronunciations for e in text.entries if e.word[0] in "<[{"] == [((NOISE,),)] * 3
    assert not text.guessed_words and not text.warnings
    assert (text.tokens[3].start, text.tokens[3].end) == (17, 27)  # the span of "<VOCNOISE>"


def test_noise_marker_in_the_transcript_takes_the_noise_not_letters(clips):
    """A ``<cough>`` in the transcript is a garbage model over the noise, reported as ``sil``."""
    wave, text, ref = clips["bbaf2n"]
    cut = ref.words[2].start  # "bin blue | at f two now"
    burst = np.random.default_rng(1).standard_normal(int(0.4 * SR)) * np.hanning(int(0.4 * SR))
    burst *= 2.0 * np.sqrt(np.mean(wave ** 2))
    noisy = np.concatenate([wave[:int(cut * SR)], burst.astype(np.float32), wave[int(cut * SR):]])
    words = text.split()
    seg = segment(noisy, " ".join(words[:2] + ["<COUGH>"] + words[2:]))
    assert [w.label for w in seg.words] == words[:2] + ["<cough>"] + words[2:]
    assert not seg.guessed_words
    cough = seg.words[2]
    assert cough.start < cut + 0.1 and cough.end > cut + 0.3  # it covers most of the burst
    inside = [p.label for p in seg.phones if p.start >= cough.start and p.end <= cough.end]
    assert inside and set(inside) == {"sil"}
    shifted = Segmentation([type(w)(w.label, w.start + (0.4 if k >= 2 else 0.0), w.end + (0.4 if k >= 2 else 0.0))
                            for k, w in enumerate(ref.words)], [], ref.duration + 0.4)
    without = Segmentation([w for w in seg.words if w.label != "<cough>"], [], seg.duration)
    assert np.median(_boundary_errors(shifted, without)) < 0.03


def test_mismatching_transcript_warns_with_low_word_scores(clips):
    wave, text, _ = clips["bbaf2n"]
    good = segment(wave, text)
    bad = segment(wave, "the quick brown fox jumps over the lazy dog")
    assert not good.warnings
    assert any("fits the audio badly" in w for w in bad.warnings)
    assert len(bad.words) == 9
    assert np.median([w.score for w in bad.words]) < 0.5 * np.median([w.score for w in good.words])


def test_free_recognition_finds_most_phones(clips):
    from rewrite.audio.lexicon import default_lexicon
    from rewrite.audio.recognize import phone_errors

    edits = ref_len = 0
    for wave, text, _ in clips.values():
        seg = segment(wave)
        assert seg.words == [] and seg.phones
        hyp = [p.label for p in seg.phones if p.label not in ("sil", "sp")]
        prons = [e.pronunciations for e in default_lexicon().transcribe(text).entries]
        edits += phone_errors(prons, hyp)
        ref_len += sum(len(p[0]) for p in prons)
    assert edits / ref_len < 0.35


def test_silence_is_a_clear_error():
    with pytest.raises(NoSpeechError, match="silent"):
        segment(np.zeros(2 * SR, dtype=np.float32), "bin blue")
    with pytest.raises(NoSpeechError, match="silent"):
        segment(np.random.default_rng(0).normal(0, 1e-4, 2 * SR).astype(np.float32))


@pytest.mark.parametrize("kind", ["noise", "tone", "hum"])
def test_steady_non_speech_is_a_clear_error(kind):
    t = np.arange(3 * SR) / SR
    rng = np.random.default_rng(0)
    wave = {"noise": 0.1 * rng.standard_normal(t.size),
            "tone": 0.3 * np.sin(2 * np.pi * 440 * t),
            "hum": 0.2 * np.sin(2 * np.pi * 50 * t) + 0.02 * rng.standard_normal(t.size)}[kind]
    for transcript in (None, "bin blue at f two now"):
        with pytest.raises(NoSpeechError, match="steady sound|no speech"):
            segment(wave.astype(np.float32), transcript)


def test_very_short_audio(clips):
    wave, _, ref = clips["bbaf2n"]
    bin_word = ref.words[0]  # "bin"
    piece = wave[int((bin_word.start - 0.05) * SR):int((bin_word.end + 0.05) * SR)]
    seg = segment(piece, "bin")
    assert [w.label for w in seg.words] == ["bin"]
    assert [p.label for p in seg.phones if p.label not in ("sil", "sp")] == ["B", "IH", "N"]
    # per-utterance CMVN over a third of a second of mostly speech blurs the edges (docs/audio.md)
    assert seg.words[0].start < 0.1 and seg.words[0].end > bin_word.end - bin_word.start
    # fewer frames than the transcript has HMM states: an even spread, flagged
    tiny = segment(piece[: int(0.06 * SR)], "bin blue at f two now")
    assert len(tiny.words) == 6 and any("too short" in w for w in tiny.warnings)
    assert all(w.score == 0.0 for w in tiny.words)
    with pytest.raises(NoSpeechError):
        segment(piece[:80])


def test_bad_inputs_are_user_errors(clips):
    wave, _, _ = clips["bbaf2n"]
    with pytest.raises(UserError, match="mono"):
        segment(np.stack([wave, wave]))
    with pytest.raises(UserError, match="no words"):
        segment(wave, "  ... !!! ")


def test_long_audio_in_bounded_time_and_memory(clips):
    """Three minutes of speech (the held-out clips over and over) align in linear time and memory."""
    order = [HELD_OUT[k % 4] for k in range(60)]
    wave = np.concatenate([clips[c][0] for c in order])
    text = " ".join(clips[c][1] for c in order)
    tracemalloc.start()
    t0 = time.perf_counter()
    seg = segment(wave, text)
    elapsed = time.perf_counter() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    minutes = wave.size / SR / 60
    assert minutes > 2.9
    assert elapsed < 20.0 * minutes            # loose: the shared 2-core machine is noisy
    assert peak < 150e6 * minutes               # features, scores and the path, not a full trellis
    assert len(seg.words) == len(text.split()) and not seg.warnings
    # the 31st clip, 90 s in, is still aligned as well as a clip on its own
    offset = sum(clips[c][0].size for c in order[:30]) / SR
    n_before = sum(len(clips[c][1].split()) for c in order[:30])
    ref = clips[order[30]][2]
    mine = Segmentation([w for w in seg.words[n_before:n_before + len(ref.words)]], [], seg.duration)
    assert np.mean(_boundary_errors(ref, mine, offset)) < 0.040


def test_cli_writes_textgrid_and_json(tmp_path):
    video = SAMPLE / "video" / "bbbm3a.mp4"
    transcript = SAMPLE / "transcripts" / "bbbm3a.txt"
    for name in ("out.TextGrid", "out.json"):
        out = tmp_path / name
        done = subprocess.run([*REWRITE, "align", str(video), "--transcript", str(transcript),
                               "-o", str(out)], capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr
        seg = read(out)
        assert [w.label for w in seg.words] == transcript.read_text().split()
        assert seg.phones[0].label == "sil"
    data = json.loads((tmp_path / "out.json").read_text())
    assert {"word", "start", "end", "score"} <= set(data["words"][0])
    free = tmp_path / "free.json"
    done = subprocess.run([*REWRITE, "align", str(video), "-o", str(free)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert read(free).words == [] and len(read(free).phones) > 5


def test_cli_user_errors_are_one_line(tmp_path):
    video = SAMPLE / "video" / "bbbm3a.mp4"
    for args in (["-o", str(tmp_path / "out.txt")], ["--transcript", str(tmp_path / "missing.txt"), "-o", str(tmp_path / "o.json")]):
        done = subprocess.run([*REWRITE, "align", str(video), *args],
                              capture_output=True, text=True, timeout=120)
        assert done.returncode == 2
        assert done.stderr.count("\n") == 1 and done.stderr.startswith("rewrite")
    silent = tmp_path / "silence.wav"
    import soundfile

    soundfile.write(silent, np.zeros(SR, dtype=np.float32), SR)
    done = subprocess.run([*REWRITE, "align", str(silent), "-o", str(tmp_path / "s.json")],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "silent" in done.stderr and "Traceback" not in done.stderr


def test_gender_specific_model_is_chosen_per_utterance(clips):
    from rewrite.audio.adapt import choose_model, shipped_models
    from rewrite.audio.features import features

    models = shipped_models()
    assert {"male", "female", "male_grid_s1"} <= set(models)
    data = Path(__file__).parent / "data" / "audio"
    female = load_audio(data / "female_synthetic_slt.wav")
    assert choose_model(models, features(female))[0].name == "female"
    for wave, _, _ in clips.values():  # the GRID speaker's own model fits his held-out clips best
        assert choose_model(models, features(wave))[0].name == "male_grid_s1"
    seg = segment(female, (data / "female_synthetic_slt.txt").read_text())
    assert len(seg.words) == 10 and not [w for w in seg.warnings if "badly" in w]


def test_speaker_adaptation_keeps_a_good_alignment(clips):
    wave, text, ref = clips["bgan4n"]
    plain, adapted = segment(wave, text, adapt_speaker=False), segment(wave, text, adapt_speaker=True)
    assert np.mean(_boundary_errors(ref, adapted)) < np.mean(_boundary_errors(ref, plain)) + 0.010
