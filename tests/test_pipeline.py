"""``rewrite subject build`` and ``rewrite dub`` end to end, through the library and the CLI."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from support import hdr_clip, sample_text, sample_video, silent_wav, with_version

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
    # the render's per-frame plausibility: every output frame measured, none pasted beyond the limit
    check = report["render"]["plausibility"]
    assert len(check["frames"]) == report["render"]["frames"] - report["render"]["without_face"] > 0
    assert check["passed_through"] == dubbed.passed_through == sum(f["worst"] > 1 for f in check["frames"])
    assert check["max_worst_shown"] <= 1.0 and all("d_v" in row for row in rows)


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


def test_report_says_an_hdr_background_was_tone_mapped(sample_subject_dir, dubbed, tmp_path):
    """A user's HDR background is read tone-mapped to SDR; the dub's report (and so the CLI) says so."""
    background = hdr_clip(tmp_path / "hlg.mov", "arib-std-b67", frames=80)
    result = dub(sample_subject_dir, sample_video(AUDIO), tmp_path / "hdr.mp4",
                 alignment=dubbed.artifacts["alignment.TextGrid"], background=background)
    report = json.loads(result.artifacts["selection.json"].read_text())
    assert "HDR (HLG) footage tone-mapped to SDR BT.709 with the ffmpeg binary" in report["warnings"]
    assert report["doubtful_alignment"] is False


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
    with_version(old, 0)
    assert "version 0" in one_line_error(capsys, ["dub", str(old), audio, "-o", out])
    empty = silent_wav(tmp_path / "empty.wav")
    assert "empty" in one_line_error(capsys, ["dub", str(sample_subject_dir), str(empty), "-o", out]).lower()
    assert "alpha" in one_line_error(capsys, ["dub", str(sample_subject_dir), audio, "-o", out, "--alpha", "2"])
    assert "no such file" in one_line_error(capsys, ["subject", "build", str(tmp_path / "none.mp4"), "-o", str(tmp_path / "s")])
    assert "already holds a subject" in one_line_error(capsys, ["subject", "build", audio, "-o", str(sample_subject_dir)])


def test_empty_audio_is_a_user_error_in_the_library(sample_subject_dir, tmp_path):
    empty = silent_wav(tmp_path / "empty.wav")
    with pytest.raises(UserError):
        dub(sample_subject_dir, empty, tmp_path / "o.mp4")


# --- insert mode: a line put into an edit at a time ----------------------------------------------------

def _frame_psnr(a, b) -> list[float]:
    """PSNR per frame of two videos of the same length."""
    from rewrite.media import VideoReader

    values = []
    with VideoReader(a) as left, VideoReader(b) as right:
        assert left.frame_count == right.frame_count and left.fps == right.fps
        for x, y in zip(left, right):
            mse = float(np.mean((x.astype(np.float32) - y) ** 2))
            values.append(10 * np.log10(255 ** 2 / max(mse, 1e-10)))
    return values


def _sound(path):
    from rewrite.media.audio import decoded_audio

    blocks = list(decoded_audio(path))
    return np.concatenate([b for _, b in blocks], axis=1), blocks[0][0]


def test_insert_mode_changes_only_the_window(sample_subject_dir, sample_edit, tmp_path):
    line = sample_video("bbaf2n")  # 3 s, not in the edit
    out = tmp_path / "edit-fixed.mp4"
    result = dub(sample_subject_dir, line, out, transcript=sample_text("bbaf2n"), background=sample_edit, at=3.0)
    window = result.insert["windows"][0]
    assert window["start"] == 3.0 and window["fit"] == "exact" and abs(window["stop"] - 6.0) < 0.05
    assert result.insert["sound"] == "copied" and result.insert["person"] == "auto"
    assert probe(out).video.frame_count == probe(sample_edit).video.frame_count  # the edit's length, not the line's
    assert abs(probe(out).duration - probe(sample_edit).duration) < 0.04
    psnr = np.array(_frame_psnr(sample_edit, out))
    inside = np.zeros(len(psnr), bool)
    inside[window["first_frame"]:window["first_frame"] + window["frames"]] = True
    assert psnr[~inside].min() >= 40  # outside: the edit's frames, re-encoded near-losslessly
    assert psnr[inside].min() < psnr[~inside].min() - 3  # inside: the mouth changed
    original, rate = _sound(sample_edit)
    output, _ = _sound(out)
    assert original.shape == output.shape
    same = np.ones(original.shape[1], bool)
    same[round(window["start"] * rate):round(window["stop"] * rate)] = False
    assert np.array_equal(original[:, same], output[:, same])  # outside: sample-identical after decoding
    assert not np.allclose(original[:, ~same], output[:, ~same], atol=1e-2)  # inside: the new line
    report = json.loads(result.artifacts["selection.json"].read_text())
    assert report["insert"]["windows"][0]["first_frame"] == window["first_frame"] and report["triphones"] > 5


def test_insert_until_pads_lines_and_refuses_overlaps(sample_subject_dir, sample_edit, tmp_path):
    from rewrite.pipeline import LineRequest, dub_lines

    line = sample_video("bbaf2n")
    lines = [LineRequest(line, 0.5, 4.5, sample_text("bbaf2n")), LineRequest(line, 5.0, 6.0, sample_text("bbaf2n"))]
    result = dub_lines(sample_subject_dir, sample_edit, lines, tmp_path / "two.mp4")
    first, second = result.insert["windows"]
    assert (first["fit"], second["fit"]) == ("padded", "trimmed") and second["frames"] == 25
    assert set(result.artifacts) == {"line1.alignment.TextGrid", "line2.alignment.TextGrid", "selection.json"}
    output, rate = _sound(tmp_path / "two.mp4")
    # past the line's end (3 s), the padded stretch is silence
    assert np.abs(output[:, round(3.7 * rate):round(4.3 * rate)]).max() < 1e-2
    with pytest.raises(UserError, match="overlaps line 1"):
        dub_lines(sample_subject_dir, sample_edit, [lines[0], LineRequest(line, 4.0)], tmp_path / "bad.mp4")
    with pytest.raises(UserError, match="after the edit's end"):
        dub(sample_subject_dir, line, tmp_path / "bad.mp4", background=sample_edit, at=8.0)
    assert not (tmp_path / "bad.mp4").exists()
