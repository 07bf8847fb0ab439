"""Segmentation objects, their triphones, and their TextGrid / JSON files."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rewrite.audio.segmentation import Interval, Segmentation, SegmentationError, Triphone, read
from rewrite.errors import UserError

DATA = Path(__file__).parent / "data" / "textgrids"


def teapot(score: float | None = None) -> Segmentation:
    """ "teapot" with silence before and after; times in seconds."""
    phones = [("sil", 0.0, 0.2), ("T", 0.2, 0.28), ("IY", 0.28, 0.45), ("P", 0.45, 0.53),
              ("AA", 0.53, 0.7), ("T", 0.7, 0.78), ("sil", 0.78, 1.0)]
    return Segmentation(
        words=[Interval("teapot", 0.2, 0.78, score)],
        phones=[Interval(label, start, end, score) for label, start, end in phones],
        duration=1.0,
        guessed_words=[],
        warnings=[],
    )


def test_triphones_of_teapot_include_the_silences_with_times() -> None:
    tri = teapot().triphones()
    assert [t.name for t in tri] == ["sil-sil-T", "sil-T-IY", "T-IY-P", "IY-P-AA", "P-AA-T", "AA-T-sil", "T-sil-sil"]
    assert tri[2] == Triphone("T", "IY", "P", 0.28, 0.45)
    assert (tri[5].start, tri[5].end) == (0.7, 0.78)


def test_short_pause_is_reported_as_silence_in_triphones() -> None:
    seg = Segmentation([], [Interval("AH", 0.0, 0.1), Interval("sp", 0.1, 0.15), Interval("B", 0.15, 0.3)], 0.3)
    assert [t.name for t in seg.triphones()] == ["sil-AH-sil", "AH-sil-B", "sil-B-sil"]
    assert seg.phones[1].label == "sp"  # the phone itself keeps its label


@pytest.mark.parametrize("suffix", [".TextGrid", ".json", ".textgrid", ".JSON"])
def test_round_trip_keeps_labels_and_exact_times(tmp_path: Path, suffix: str) -> None:
    seg = teapot(score=0.75)
    seg.guessed_words = ["teapot"]
    seg.warnings = ["a warning with \"quotes\""]
    back = read(seg.write(tmp_path / f"out{suffix}"))
    assert [(p.label, p.start, p.end) for p in back.phones] == [(p.label, p.start, p.end) for p in seg.phones]
    assert [(w.label, w.start, w.end) for w in back.words] == [("teapot", 0.2, 0.78)]
    assert back.duration == 1.0
    if suffix.lower() == ".json":  # only JSON has room for scores and notes
        assert back == seg
    else:
        assert back.phones[0].score is None and back.guessed_words == []


def test_textgrid_is_praat_long_format_with_gaps_filled(tmp_path: Path) -> None:
    seg = teapot()
    text = seg.write(tmp_path / "t.TextGrid").read_text(encoding="utf-8")
    assert text.startswith('File type = "ooTextFile"\nObject class = "TextGrid"\n')
    assert 'name = "words"' in text and 'name = "phones"' in text
    # the words tier covers [0, 1]: empty before and after the word
    assert text.count("intervals: size = 3") == 1 and text.count("intervals: size = 7") == 1


def test_json_layout_is_the_documented_one(tmp_path: Path) -> None:
    data = json.loads(teapot(score=0.5).write(tmp_path / "t.json").read_text())
    assert data["words"] == [{"word": "teapot", "start": 0.2, "end": 0.78, "score": 0.5}]
    assert data["phones"][1] == {"phone": "T", "start": 0.2, "end": 0.28, "score": 0.5}
    assert data["duration"] == 1.0 and data["guessed_words"] == [] and data["warnings"] == []


def test_reads_short_format_with_escaped_quotes_point_tiers_and_silences() -> None:
    seg = read(DATA / "teapot_short.TextGrid")
    assert [w.label for w in seg.words] == ['tea"s', "pot"]
    # stress removed, empty label -> sil, trailing sp + sil merged into one sil
    assert [p.label for p in seg.phones] == ["sil", "T", "IY", "P", "AA", "T", "sil"]
    assert (seg.phones[-1].start, seg.phones[-1].end) == (1.0, 1.2)
    assert [t.name for t in seg.triphones()][1:6] == ["sil-T-IY", "T-IY-P", "IY-P-AA", "P-AA-T", "AA-T-sil"]


def test_reads_real_mfa_textgrid() -> None:
    seg = read(DATA / "mfa" / "acoustic_corpus.TextGrid")
    transcript = (DATA / "mfa" / "acoustic_corpus.lab").read_text().split()
    words = [w.label for w in seg.words]
    assert words[:38] == transcript[:38]  # then the aligner left out an "uh"
    assert len(words) == 58 and words[-1] == "thanks"
    assert seg.duration == pytest.approx(26.72325)
    assert [p.label for p in seg.phones[:6]] == ["sil", "DH", "IH", "S", "IH", "Z"]
    assert seg.phones[1].start == pytest.approx(1.05)
    assert all(a.end <= b.start + 1e-9 for a, b in zip(seg.phones, seg.phones[1:]))


@pytest.mark.parametrize(("name", "expected"), [
    ("damon_set_test.TextGrid", ["sil", "D", "EY", "M", "AH", "N", "F", "R", "AY", "D", "DH", "AH", "AA", "M", "L", "AH", "T", "sil"]),
    ("mary.TextGrid", ["sil", "M", "AH", "R", "IY", "R", "OW", "L", "D", "TH", "AH", "B", "AH", "R", "L", "sil"]),
    ("bobby_phones.TextGrid", ["sil", "B", "AA", "B", "IY", "R", "IH", "P", "T", "DH", "AH", "L", "EH", "JH", "ER", "sil"]),
])
def test_reads_praatio_textgrids_in_sampa_ipa_and_merged_arpabet(name: str, expected: list[str]) -> None:
    seg = read(DATA / "praatio" / name)
    assert [p.label for p in seg.phones] == expected


def test_merged_label_is_split_evenly() -> None:
    seg = read(DATA / "praatio" / "bobby_phones.TextGrid")
    p, t = seg.phones[7], seg.phones[8]
    assert p.end == t.start and p.duration == pytest.approx(t.duration)


@pytest.mark.parametrize(("phones", "message"), [
    ([Interval("AH", 0.0, 0.5), Interval("B", 0.4, 0.6)], "overlaps"),
    ([Interval("AH", 0.3, 0.2)], "ends before it starts"),
    ([Interval("AH", 0.0, 1.5)], "outside the recording"),
    ([Interval("AH0", 0.0, 0.5)], "not in the phone set"),
    ([Interval("SIL", 0.0, 0.5)], "not in the phone set"),
    ([Interval("AH", 0.0, 0.5, float("nan"))], "score"),
])
def test_inconsistent_segmentations_are_rejected(phones: list[Interval], message: str) -> None:
    with pytest.raises(SegmentationError, match=message):
        Segmentation([], phones, 1.0)


@pytest.mark.parametrize(("name", "content", "message"), [
    ("a.TextGrid", 'File type = "ooTextFile"\nObject class = "TextGrid"\n0\n1\n<exists>\n1\n"IntervalTier"\n"phones"\n0\n1\n2\n0\n0.5\n"AH"\n',
     "ends early"),
    ("b.TextGrid", "hello world\n", "not a Praat TextGrid"),
    ("c.TextGrid", 'File type = "ooTextFile"\nObject class = "TextGrid"\n0\n1\n<exists>\n1\n"IntervalTier"\n"tones"\n0\n1\n1\n0\n1\n"H"\n',
     "no tier named"),
    ("d.TextGrid", 'File type = "ooTextFile"\nObject class = "TextGrid"\n0\n1\n<exists>\n1\n"IntervalTier"\n"phones"\n0\n1\n1\n0\n1\n"xyzzy"\n',
     "not ARPAbet, SAMPA or IPA"),
    ("e.TextGrid", 'File type = "ooTextFile"\nObject class = "TextGrid"\n0\n1\n<exists>\n1\n"IntervalTier"\n"phones"\n0\n1\nmany\n',
     "expected the size"),
    ("f.json", "{not json", "not valid JSON"),
    ("g.json", "[1, 2]", "not a segmentation"),
    ("h.json", '{"words": [{"word": "a", "start": "0", "end": 1}], "phones": []}', "numeric 'start'"),
    ("i.json", '{"words": [], "phones": [{"phone": "XX", "start": 0, "end": 1}]}', "not in the phone set"),
    ("j.json", '{"words": [], "phones": [], "warnings": "oops"}', "list of strings"),
    ("k.wav", "RIFF", "unknown segmentation format"),
])
def test_malformed_files_raise_clear_user_errors(tmp_path: Path, name: str, content: str, message: str) -> None:
    path = tmp_path / name
    path.write_text(content)
    with pytest.raises(UserError, match=message) as info:
        read(path)
    assert str(path) in str(info.value)


def test_binary_and_missing_files_raise_user_errors(tmp_path: Path) -> None:
    binary = tmp_path / "x.TextGrid"
    binary.write_bytes(b"ooBinaryFile\x08TextGrid\x00\xff\xfe\x80")
    with pytest.raises(SegmentationError, match="UTF-8"):
        read(binary)
    with pytest.raises(SegmentationError, match="no such file"):
        read(tmp_path / "missing.json")
    with pytest.raises(SegmentationError, match="use .TextGrid or .json"):
        teapot().write(tmp_path / "out.csv")


def test_utf16_textgrid_is_read(tmp_path: Path) -> None:
    path = tmp_path / "u.TextGrid"
    path.write_bytes((DATA / "praatio" / "mary.TextGrid").read_text(encoding="utf-8").encode("utf-16"))
    assert [p.label for p in read(path).phones][:3] == ["sil", "M", "AH"]
