"""``rewrite run`` and :func:`rewrite.pipeline.run`: one shot, the subject cache, the bundled sample, errors."""

from __future__ import annotations

import shutil

import pytest

from rewrite.cli import main
from rewrite.cli.run import DEBUG_KINDS, sample_inputs
from rewrite.composite import DEBUG_KINDS as COMPOSITE_DEBUG_KINDS
from rewrite.media import probe
from rewrite.pipeline import subject_cache_key
from rewrite.resources import sample_dir

SAMPLE = sample_dir() / "grid_s1"
CLIPS = ("bgwb7a", "praxzp", "lbaq5s")


def video(clip):
    return SAMPLE / "video" / f"{clip}.mp4"


def transcript(clip):
    return SAMPLE / "transcripts" / f"{clip}.txt"


def test_run_builds_once_then_reuses_the_cached_subject(tmp_path, capsys):
    cache = tmp_path / "cache"
    args = [arg for clip in CLIPS for arg in ("--video", str(video(clip)))]
    args += [arg for clip in CLIPS for arg in ("--video-transcript", str(transcript(clip)))]
    args += ["--audio", str(video("bbaf2n")), "--audio-transcript", str(transcript("bbaf2n")), "--cache-dir", str(cache)]
    assert main(["-q", "run", *args, "-o", str(tmp_path / "a.mp4"), "--debug-output", "contact_sheet"]) == 0
    assert capsys.readouterr().out.strip() == str(tmp_path / "a.mp4")   # says where the result is
    entries = [p for p in cache.iterdir()]
    assert len(entries) == 1 and entries[0].name == subject_cache_key([video(c) for c in CLIPS],
                                                                      [transcript(c).read_text() for c in CLIPS])
    built = {p: p.stat().st_mtime_ns for p in entries[0].rglob("*")}
    assert main(["-q", "run", *args, "-o", str(tmp_path / "b.mp4")]) == 0
    assert {p: p.stat().st_mtime_ns for p in entries[0].rglob("*")} == built   # not rebuilt
    for name in ("a.mp4", "b.mp4"):
        info = probe(tmp_path / name)
        assert info.video.width == 360 and info.audio and abs(info.duration - 3.0) < 0.1
    assert (tmp_path / "a.contact_sheet.png").is_file()
    assert (tmp_path / "a.alignment.TextGrid").is_file() and (tmp_path / "a.selection.json").is_file()


def test_cache_key_follows_content_not_names(tmp_path):
    copy = tmp_path / "renamed.mp4"
    shutil.copyfile(video(CLIPS[0]), copy)
    texts = [transcript(CLIPS[0]).read_text()]
    key = subject_cache_key([video(CLIPS[0])], texts)
    assert subject_cache_key([copy], texts) == key                       # same bytes, another name
    assert subject_cache_key([copy], ["another transcript"]) != key
    assert subject_cache_key([copy], None) != key
    with copy.open("ab") as handle:
        handle.write(b"\0")
    assert subject_cache_key([copy], texts) != key


def test_bundled_sample_inputs(tmp_path):
    videos, transcripts, audio, text = sample_inputs(tmp_path)
    assert len(videos) == len(transcripts) == 32 and all(v.is_file() for v in videos)
    assert abs(probe(audio).duration - 12.0) < 0.1 and len(text.split()) == 24   # four held-out sentences
    assert not {v.stem for v in videos} & {"bbaf2n", "bbbm3a", "bgan4n", "bbws9s"}


def test_debug_kinds_match_the_renderer():
    assert DEBUG_KINDS == COMPOSITE_DEBUG_KINDS


@pytest.mark.parametrize(("args", "message"), [
    (["--video", str(video("bgwb7a"))], "give both --video"),
    (["--audio", str(video("bbaf2n"))], "give both --video"),
    (["--video", str(video("bgwb7a")), "--audio", str(video("bbaf2n")),
      "--video-transcript", str(transcript("bgwb7a")), "--video-transcript", str(transcript("praxzp"))],
     "one transcript per video"),
    (["--video", "/nonexistent.mp4", "--audio", str(video("bbaf2n"))], "no such file"),
])
def test_bad_arguments_are_one_line_errors(tmp_path, capsys, args, message):
    assert main(["-q", "run", *args, "-o", str(tmp_path / "x.mp4"), "--cache-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and "Traceback" not in err
