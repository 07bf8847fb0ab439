"""Alignment on real speech that is not clean studio audio, and with transcripts that are wrong.

The bundled held-out GRID clips, degraded by ``bench/degrade.py`` (phone band, noise, music,
level, long silence) or written at other rates and channel counts; transcripts with a word
missing, a word too many, or of another sentence altogether. The reference is the corpus'
word alignment.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
import soundfile
import soxr

from bench import degrade, vad
from rewrite.audio import Interval, Segmentation, SegmentationError, condition, read, read_alignment, segment
from tools.corpus import read_grid_align
from rewrite.media import load_audio
from rewrite.resources import sample_dir

SAMPLE = sample_dir() / "grid_s1"
SR = 16000
WITHIN_20MS = 0.020 + 1e-9
"""An error of 20 ms, as the benchmarks count it: 1.15 - 1.13 is 0.020000000000000018 in floats."""


def _clip(clip_id: str) -> tuple[np.ndarray, str, Segmentation]:
    wave = load_audio(SAMPLE / "video" / f"{clip_id}.mp4")
    text = (SAMPLE / "transcripts" / f"{clip_id}.txt").read_text().strip()
    return wave, text, read_grid_align(SAMPLE / "align" / f"{clip_id}.align")


BABBLE = ("bbbm1s", "bbir6n", "bbiz1s", "bbwgzn", "bbwm4n", "bgah3a")
"""Subject clips of the sample (other sentences of the same speaker) mixed as babble."""


@pytest.fixture(scope="module")
def clips() -> dict[str, tuple[np.ndarray, str, Segmentation]]:
    return {c: _clip(c) for c in ("bgan4n", "bbbm3a", "bbaf2n")}


@pytest.fixture(scope="module")
def babble() -> list[np.ndarray]:
    return [load_audio(SAMPLE / "video" / f"{c}.mp4") for c in BABBLE]


def _errors(ref: Segmentation, hyp: Segmentation, shift: float = 0.0, skip: int | None = None) -> np.ndarray:
    """Word start and end errors (s), the reference's word ``skip`` left out."""
    words = [w for k, w in enumerate(ref.words) if k != skip]
    assert [w.label for w in hyp.words] == [w.label for w in words]
    return np.array([abs(h.start - shift - r.start) for r, h in zip(words, hyp.words)]
                    + [abs(h.end - shift - r.end) for r, h in zip(words, hyp.words)])


def _write(path, wave: np.ndarray, rate: int, channels: int = 1):
    soundfile.write(path, np.stack([wave] * channels, axis=1) if channels > 1 else wave, rate)
    return path


@pytest.mark.parametrize("case", ["phone band 8 kHz file", "48 kHz stereo", "white noise 20 dB", "babble 15 dB",
                                  "5 s of silence at both ends", "30 dB quieter", "clipped"])
def test_degraded_real_speech_still_aligns(clips, babble, tmp_path, case):
    wave, text, ref = clips["bgan4n"]
    shift = 0.0
    if case == "phone band 8 kHz file":
        audio = _write(tmp_path / "phone.wav", degrade.phone_band(wave, keep_rate=False), 8000)
    elif case == "48 kHz stereo":
        audio = _write(tmp_path / "stereo.wav", soxr.resample(wave, SR, 48000), 48000, channels=2)
    elif case == "white noise 20 dB":
        audio = degrade.add_noise(wave, 20, "white")
    elif case == "babble 15 dB":
        audio = degrade.add_noise(wave, 15, "babble", babble_from=babble)
    elif case == "5 s of silence at both ends":
        audio, shift = degrade.pad_silence(wave, 5.0, 5.0)
    elif case == "30 dB quieter":
        audio = degrade.change_level(wave, -30)
    else:
        audio = degrade.change_level(wave, 20)
    seg = segment(audio, text)
    errors = _errors(ref, seg, shift)
    worst = 0.2 if case.startswith("babble") else 0.1   # babble of the same voice can start the first word early
    assert errors.max() < worst and np.mean(errors <= WITHIN_20MS) >= 0.5, errors
    assert not any("badly" in w for w in seg.warnings), seg.warnings
    assert seg.phones[0].start == 0.0 and seg.phones[-1].end == pytest.approx(seg.duration)


def test_long_ends_under_a_music_bed_are_cut_where_a_level_threshold_kept_them(clips):
    """5 s before and 8 s after the speech, under a music bed at 10 dB SNR over the speech:
    every frame is within 35 dB of the loud ones, so the level threshold that chose the span
    before (``bench.vad.threshold_span``) kept all 16 s, and the alignment moved words by 6 s
    (measured). The HMM's span holds the words and their margin, not much more; the words stay
    in place and the warnings name times of the recording, not of the analysed stretch."""
    wave, text, ref = clips["bbaf2n"]
    audio = vad.padded(wave, "music", 10.0, seed=3)
    assert vad.threshold_span(audio) == (0, audio.size)
    first, end = (sample / SR for sample in condition.speech_span(audio))
    start, stop = vad.LEAD + ref.words[0].start, vad.LEAD + ref.words[-1].end
    assert 0.3 <= start - first <= 1.0 and 0.3 <= end - stop <= 1.2, (first, end, start, stop)
    seg = segment(audio, text)
    errors = _errors(ref, seg, vad.LEAD)
    assert errors.max() < 0.2 and np.mean(errors <= WITHIN_20MS) >= 0.3, errors
    assert not any("badly" in w for w in seg.warnings), seg.warnings
    named = [float(t) for w in seg.warnings for t in re.findall(r"at (\d+\.\d+) s", w)]
    assert all(start - 0.1 <= t <= stop for t in named), seg.warnings
    assert seg.phones[0].start == 0.0 and seg.phones[-1].end == pytest.approx(seg.duration)


def test_the_span_of_a_clean_clip_is_its_speech_and_short_ends_are_kept(clips):
    """GRID clips have under 1 s of room noise at each end: nothing is cut (the models were
    trained on whole clips). With every end cut, the span is the words and the margin."""
    wave, _, ref = clips["bgan4n"]
    assert condition.speech_span(wave) == (0, wave.size)
    first, end = (sample / SR for sample in condition.speech_span(wave, min_cut=0.0))
    margin = condition.MARGIN_SECONDS
    assert first == pytest.approx(ref.words[0].start - margin, abs=0.15)
    assert end == pytest.approx(min(wave.size / SR, ref.words[-1].end + margin), abs=0.15)


@pytest.mark.parametrize("case", ["empty", "0.5 s of speech", "digital silence", "a tone", "steady white noise"])
def test_nothing_is_cut_where_there_is_no_speech_and_silence_to_tell_apart(clips, case):
    rng = np.random.default_rng(0)
    wave = {"empty": np.zeros(0), "0.5 s of speech": clips["bgan4n"][0][8000:16000], "digital silence": np.zeros(10 * SR),
            "a tone": np.sin(np.arange(10 * SR) * 0.1), "steady white noise": 0.1 * rng.standard_normal(10 * SR)}[case]
    assert condition.speech_span(wave.astype(np.float32)) == (0, wave.size)


def test_a_music_bed_misleads_the_gmms_loudly_and_the_automatic_choice_not(clips):
    """A music bed 20 dB under the speech moves the GMMs' words by over a second (they know no
    music): that result must say so. The automatic choice takes the Sphinx model there, whose
    words stay close (0.11 s measured)."""
    wave, text, ref = clips["bgan4n"]
    music = degrade.add_noise(wave, 20, "music")
    grid = segment(music, text, acoustic="grid")
    if _errors(ref, grid).max() > 0.1:
        assert any("badly" in w for w in grid.warnings) and any("low confidence" in w for w in grid.warnings)
    assert _errors(ref, segment(music, text)).max() < 0.2


def test_a_word_missing_from_the_transcript_is_found_and_the_rest_recovers(clips):
    wave, text, ref = clips["bbbm3a"]   # "bin blue by m three again": "by" left out
    words = text.split()
    seg = segment(wave, " ".join(words[:2] + words[3:]))
    assert np.max(_errors(ref, seg, skip=2)) <= 0.04
    [warning] = [w for w in seg.warnings if "not in the transcript" in w]
    assert "after 'blue' (word 2)" in warning
    said = ref.words[2]
    start, end = (float(t) for t in warning.split(" at ")[1].split(" s ")[0].split("-"))
    assert abs(start - said.start) < 0.05 and abs(end - said.end) < 0.05


def test_a_word_the_audio_does_not_say_is_skipped_and_named(clips):
    wave, text, ref = clips["bgan4n"]
    words = text.split()
    seg = segment(wave, " ".join(words[:3] + ["seven"] + words[3:]))
    assert [w.label for w in seg.words] == words
    assert np.max(_errors(ref, seg)) <= 0.03
    assert any("not heard" in w and "'seven' (word 4)" in w for w in seg.warnings), seg.warnings


def test_a_wrong_transcript_warns_and_a_right_one_does_not(clips):
    """Three sentences, the middle one replaced by another: the warnings say where."""
    waves, texts = zip(*[(clips[c][0], clips[c][1]) for c in ("bgan4n", "bbbm3a", "bbaf2n")])
    wave = np.concatenate(waves)
    right = segment(wave, " ".join(texts))
    assert not right.warnings
    wrong = segment(wave, " ".join([texts[0], "place red with g seven soon", texts[2]]))
    assert wrong.warnings
    named = " ".join(wrong.warnings)
    assert any(f"'{w}'" in named for w in ("place", "red", "with", "g", "seven", "soon"))
    assert "after 'now' (word 6)" in named   # where the second sentence starts
    scores = {w.label: w.score for w in right.words}
    assert min(s for s in scores.values()) > 0.05


def test_word_confidence_is_written_to_the_textgrid_and_read_back(clips, tmp_path):
    wave, text, _ = clips["bgan4n"]
    seg = segment(wave, text)
    back = read(seg.write(tmp_path / "line.TextGrid"))
    assert [w.score for w in back.words] == pytest.approx([w.score for w in seg.words], abs=0.005)
    assert "confidence" in (tmp_path / "line.TextGrid").read_text()


def _sampa_textgrid(seg: Segmentation, path, shift: float = 0.0):
    """``seg`` (moved ``shift`` s later) as another aligner would write it: SAMPA labels, silences
    as Praat's empty intervals."""
    from rewrite.audio.phones import _SAMPA

    sampa: dict[str, str] = {"sil": "", "sp": ""}
    for label, phone in _SAMPA.items():
        sampa.setdefault(phone, label)
    moved = Segmentation([Interval(w.label, w.start + shift, w.end + shift) for w in seg.words],
                         [Interval(p.label, p.start + shift, p.end + shift) for p in seg.phones], seg.duration + shift)
    text = moved.write(path).read_text()
    path.write_text(re.sub(r'text = "([A-Z]+|sil|sp)"', lambda m: f'text = "{sampa[m.group(1)]}"', text))
    return path


def test_an_alignment_from_elsewhere_is_read_checked_and_tiled(clips, tmp_path):
    wave, text, _ = clips["bgan4n"]
    seg = segment(wave, text)
    given = read_alignment(_sampa_textgrid(seg, tmp_path / "mine.TextGrid"), wave)
    assert [p.label for p in given.phones if p.label != "sil"] == [p.label for p in seg.phones if p.label not in ("sil", "sp")]
    assert given.phones[0].start == 0.0 and given.phones[-1].end == pytest.approx(wave.size / SR)
    assert all(a.end == pytest.approx(b.start) for a, b in zip(given.phones, given.phones[1:]))
    with pytest.raises(SegmentationError, match=r"run to 4\.\d\d s but the audio lasts 2\.\d\d s; is it the alignment of this audio"):
        read_alignment(_sampa_textgrid(seg, tmp_path / "late.TextGrid", shift=2.0), wave)
    with pytest.raises(SegmentationError, match="no phone intervals"):
        read_alignment(Segmentation(seg.words, [], seg.duration).write(tmp_path / "words.json"), wave)
    with pytest.raises(SegmentationError, match="before the middle of the audio"):
        read_alignment(tmp_path / "mine.TextGrid", np.concatenate([wave, wave, wave]))
