"""Corpus loaders (GRID alignments, TextGrid speech) and the synthetic corpus' pure parts."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from tools import synth
from tools.corpus import grid_clips, read_grid_align, textgrid_speech
from rewrite.audio.lexicon import default_lexicon
from rewrite.audio.phones import PHONEMES
from rewrite.audio.segmentation import SegmentationError
from rewrite.resources import sample_dir
from support import silent_wav

GRID = sample_dir() / "grid_s1"
DATA = Path(__file__).parent / "data" / "textgrids"


def test_grid_align_units_and_silences() -> None:
    seg = read_grid_align(GRID / "align" / "bbaf2n.align")
    assert [w.label for w in seg.words] == ["bin", "blue", "at", "f", "two", "now"]
    assert (seg.words[0].start, seg.words[0].end) == (23750 / 25000, 29500 / 25000)
    assert seg.duration == 74500 / 25000 and seg.phones == []


def test_bundled_grid_clips_have_audio_transcripts_and_alignments() -> None:
    clips = grid_clips(GRID)
    assert len(clips) == 37
    for clip in clips:
        assert clip.audio.is_file() and clip.speaker == "s1" and clip.gender == "male"
        assert clip.transcript.split() == [w.label for w in clip.reference.words]


def test_grid_clips_in_the_order_asked() -> None:
    assert [c.id for c in grid_clips(GRID, ["bgwb7a", "bbaf2n"])] == ["bgwb7a", "bbaf2n"]


@pytest.mark.parametrize("line", ["0 100", "a b sil", "0 100 sil extra", "-5 10 x"])
def test_malformed_align_lines_are_user_errors(tmp_path: Path, line: str) -> None:
    path = tmp_path / "x.align"
    path.write_text(f"0 23750 sil\n{line}\n")
    with pytest.raises(SegmentationError, match=r"x.align:2"):
        read_grid_align(path)


def test_missing_align_file_is_a_user_error(tmp_path: Path) -> None:
    with pytest.raises(SegmentationError, match="no such alignment file"):
        read_grid_align(tmp_path / "nope.align")


def test_textgrid_speech_pairs_wavs_with_textgrids_and_transcripts(tmp_path: Path) -> None:
    shutil.copy(DATA / "mfa" / "acoustic_corpus.TextGrid", tmp_path)
    shutil.copy(DATA / "mfa" / "acoustic_corpus.lab", tmp_path)
    shutil.copy(DATA / "praatio" / "bobby_phones.TextGrid", tmp_path)
    (tmp_path / "manifest.tsv").write_text("name\tspeaker\tgender\nacoustic_corpus\tmfa1\tmale\n")
    for name in ("acoustic_corpus", "bobby", "lonely"):
        silent_wav(tmp_path / f"{name}.wav", 0.1)
    utterances = {u.id: u for u in textgrid_speech(tmp_path, source="test")}
    assert sorted(utterances) == ["acoustic_corpus", "bobby"]  # "lonely" has no TextGrid
    mfa = utterances["acoustic_corpus"]
    assert mfa.transcript.startswith("this is the acoustic corpus") and mfa.gender == "male" and mfa.speaker == "mfa1"
    assert len(mfa.reference.phones) == 216
    assert utterances["bobby"].reference.phones[1].label == "B" and utterances["bobby"].gender is None


def test_rich_sentences_are_deterministic_distinct_and_cover_every_phoneme() -> None:
    sentences = synth.rich_sentences(80)
    assert sentences == synth.rich_sentences(80) and len(set(sentences)) == 80
    lexicon = default_lexicon()
    transcripts = [lexicon.transcribe(s) for s in sentences]
    assert all(t.guessed_words == [] for t in transcripts)
    covered = {p for t in transcripts for e in t.entries for p in e.pronunciations[0]}
    assert covered == set(PHONEMES)


def test_synthesiser_timings_become_a_closed_segmentation() -> None:
    printed = "\n".join([
        "UTT\tslt_0000", "W\tHello\t0.22\t0.56", "W\tworld\t0.56\t0.89",
        "S\tpau\t0\t0.22", "S\thh\t0.22\t0.28", "S\tax\t0.28\t0.33", "S\tl\t0.33\t0.41", "S\tow\t0.41\t0.56",
        "S\tw\t0.56\t0.63", "S\ter\t0.63\t0.73", "S\tl\t0.73\t0.82", "S\td\t0.82\t0.89", "S\tpau\t0.89\t1.2",
        "festival chatter that is not a timing line",
    ])
    words, segments = synth._parse_festival_output(printed)["slt_0000"]
    seg = synth.to_segmentation(words, synth.convert_intervals(segments, "arpabet"), duration=1.25)
    assert [p.label for p in seg.phones] == ["sil", "HH", "AH", "L", "OW", "W", "ER", "L", "D", "sil"]
    assert seg.phones[-1].end == 1.25 and [w.label for w in seg.words] == ["hello", "world"]
    assert [t.name for t in seg.triphones()][:2] == ["sil-sil-HH", "sil-HH-AH"]
