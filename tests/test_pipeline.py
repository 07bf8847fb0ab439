"""``rewrite subject build`` and ``rewrite dub`` end to end, through the library and the CLI."""

from __future__ import annotations

import json
import shutil
import wave

import pytest
from conftest import sample_text, sample_video

from rewrite.cli import main
from rewrite.errors import UserError
from rewrite.media import probe
from rewrite.pipeline import dub

AUDIO = "bgan4n"  # held out: "bin green at n four now"


@pytest.fixture(scope="module")
def dubbed(sample_subject_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("dub") / "out.mp4"
    return dub(sample_subject_dir, sample_video(AUDIO), out, transcript=sample_text(AUDIO))


def test_dub_writes_a_video_as_long_as_the_audio_and_its_side_files(dubbed):
    info = probe(dubbed.video)
    audio = probe(sample_video(AUDIO))
    assert info.video is not None and info.audio
    assert abs(info.duration - audio.duration) <= 1 / info.video.fps + 0.03
    assert info.video.fps == pytest.approx(25.0)
    assert set(dubbed.artifacts) >= {"alignment.TextGrid", "selection.json"}
    assert all(path.is_file() for path in dubbed.artifacts.values())


def test_selection_report_lists_every_target_triphone(dubbed):
    report = json.loads(dubbed.artifacts["selection.json"].read_text())
    rows = report["selection"]
    assert len(rows) == report["triphones"] == len(dubbed.selection)
    assert report["fallbacks"] == sum(r["fallback"] for r in rows) > 0
    for row in rows:
        assert set(row) >= {"triphone", "clip", "clip_triphone", "video", "d_p", "d_s", "fallback", "start", "end"}
        assert row["fallback"] == (row["triphone"] != row["clip_triphone"])
    assert rows[0]["start"] == 0 and rows[-1]["end"] == pytest.approx(report["duration"], abs=1e-3)
    assert [w["word"] for w in report["words"]] == sample_text(AUDIO).split()
    assert all(0 < w["confidence"] <= 1 for w in report["words"]) and report["doubtful_alignment"] is False


def test_cli_build_report_and_dub(tmp_path, capsys):
    transcripts = tmp_path / "texts"
    transcripts.mkdir()
    (transcripts / "pgbrzn.txt").write_text(sample_text("pgbrzn"))
    subject = tmp_path / "subject"
    assert main(["-q", "subject", "build", str(sample_video("pgbrzn")), "--transcripts", str(transcripts),
                 "-o", str(subject)]) == 0
    assert capsys.readouterr().out.strip() == str(subject)
    assert main(["subject", "report", str(subject)]) == 0
    assert "Phonemes:" in capsys.readouterr().out
    text = tmp_path / "audio.txt"
    text.write_text(sample_text(AUDIO))
    out, report = tmp_path / "dub.mp4", tmp_path / "report.json"
    assert main(["-q", "dub", str(subject), str(sample_video(AUDIO)), "--transcript", str(text), "-o", str(out),
                 "--report", str(report), "--alpha", "0.7"]) == 0
    assert probe(out).video is not None
    assert json.loads(report.read_text())["alpha"] == 0.7


def test_build_and_dub_with_alignments_made_elsewhere(dubbed, tmp_path, capsys):
    """``subject build --alignments DIR`` and ``dub --alignment FILE``: the timing is used as given."""
    from rewrite.audio import read

    alignments = tmp_path / "alignments"
    alignments.mkdir()
    assert main(["-q", "align", str(sample_video("pgbrzn")), "--transcript", str(_text_file(tmp_path, "pgbrzn")),
                 "-o", str(alignments / "pgbrzn.json")]) == 0
    subject = tmp_path / "subject"
    assert main(["-q", "subject", "build", str(sample_video("pgbrzn")), "--alignments", str(alignments),
                 "-o", str(subject)]) == 0
    stored = json.loads(next((subject / "segmentation").glob("*.json")).read_text())
    assert stored["phones"] == json.loads((alignments / "pgbrzn.json").read_text())["phones"]
    given = dubbed.artifacts["alignment.TextGrid"]   # a TextGrid of the dub's audio, as another tool would hand it over
    out = tmp_path / "dub.mp4"
    capsys.readouterr()
    assert main(["-q", "dub", str(subject), str(sample_video(AUDIO)), "--alignment", str(given), "-o", str(out)]) == 0
    phones = [(p.label, p.start, p.end) for p in read(tmp_path / "dub.alignment.TextGrid").phones]
    assert phones == [(p.label, p.start, p.end) for p in read(given).phones]
    assert "both a transcript and an alignment" in one_line_error(
        capsys, ["dub", str(subject), str(sample_video(AUDIO)), "--alignment", str(given),
                 "--transcript", str(_text_file(tmp_path, AUDIO)), "-o", str(tmp_path / "two.mp4")])


def _text_file(tmp_path, clip: str):
    path = tmp_path / f"{clip}.txt"
    path.write_text(sample_text(clip))
    return path


def one_line_error(capsys, argv) -> str:
    try:
        code = main(argv)
    except SystemExit as exit:  # argparse's own option errors
        code = exit.code
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("rewrite") and "error: " in err and "\n" not in err and "Traceback" not in err
    return err


def test_bad_inputs_are_one_line_errors(sample_subject_dir, tmp_path, capsys):
    audio = str(sample_video(AUDIO))
    out = str(tmp_path / "o.mp4")
    assert "no such subject directory" in one_line_error(capsys, ["dub", str(tmp_path / "missing"), audio, "-o", out])
    old = tmp_path / "old"
    shutil.copytree(sample_subject_dir, old, ignore=shutil.ignore_patterns("mouths", "footage"))
    manifest = json.loads((old / "subject.json").read_text())
    manifest["version"] = 0
    (old / "subject.json").write_text(json.dumps(manifest))
    assert "version 0" in one_line_error(capsys, ["dub", str(old), audio, "-o", out])
    empty = tmp_path / "empty.wav"
    with wave.open(str(empty), "wb") as w:
        w.setnchannels(1), w.setsampwidth(2), w.setframerate(16000)
    assert "empty" in one_line_error(capsys, ["dub", str(sample_subject_dir), str(empty), "-o", out]).lower()
    assert "alpha" in one_line_error(capsys, ["dub", str(sample_subject_dir), audio, "-o", out, "--alpha", "2"])
    assert "no such file" in one_line_error(capsys, ["subject", "build", str(tmp_path / "none.mp4"), "-o", str(tmp_path / "s")])
    assert "already holds a subject" in one_line_error(capsys, ["subject", "build", audio, "-o", str(sample_subject_dir)])


def test_empty_audio_is_a_user_error_in_the_library(sample_subject_dir, tmp_path):
    empty = tmp_path / "empty.wav"
    with wave.open(str(empty), "wb") as w:
        w.setnchannels(1), w.setsampwidth(2), w.setframerate(16000)
    with pytest.raises(UserError):
        dub(sample_subject_dir, empty, tmp_path / "o.mp4")
