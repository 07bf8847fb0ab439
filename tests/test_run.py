"""``rewrite run`` and :func:`rewrite.pipeline.run`: one shot, the subject cache, the bundled sample, errors."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from rewrite.cli import main
from rewrite.cli.dub import DEBUG_KINDS, insert_summary
from rewrite.cli.run import sample_inputs
from rewrite.composite import DEBUG_KINDS as COMPOSITE_DEBUG_KINDS
from rewrite.media import probe
from rewrite.errors import UserError
from rewrite.face.track import PersonAt
from rewrite.pipeline import cached_subject, subject_cache_key
from support import sample_transcript as transcript
from support import sample_video as video

CLIPS = ("bgwb7a", "praxzp", "lbaq5s")


def _footage_args(videos: list[Path], texts: list[str], tmp_path: Path) -> list[str]:
    """``rewrite run`` options naming ``videos`` and their transcripts (written to files)."""
    args = [arg for v in videos for arg in ("--video", str(v))]
    for i, text in enumerate(texts):
        (tmp_path / f"t{i}.txt").write_text(text, encoding="utf-8")
        args += ["--video-transcript", str(tmp_path / f"t{i}.txt")]
    return args


def test_run_reuses_the_cached_subject_and_says_where_the_result_is(sample_subject_dir, sample_subject_sources,
                                                                      tmp_path, capsys):
    # The session's sample subject, filed in a cache under the key of the footage it was built from:
    # run must find it there and only dub (a rebuild would rewrite its files).
    videos, texts = sample_subject_sources
    cache = tmp_path / "cache"
    entry = cache / subject_cache_key(videos, texts)
    shutil.copytree(sample_subject_dir, entry)
    before = {p: p.stat().st_mtime_ns for p in entry.rglob("*")}
    args = _footage_args(videos, texts, tmp_path)
    args += ["--audio", str(video("bbaf2n")), "--audio-transcript", str(transcript("bbaf2n"))]
    args += ["--cache-dir", str(cache)]
    out = tmp_path / "out" / "a.mp4"
    background = video("bbbm3a")   # a held-out clip's footage as the background (it is tracked there)
    options = ["--debug-output", "contact_sheet", "--background", str(background)]
    assert main(["-q", "run", *args, "-o", str(out), *options]) == 0
    assert capsys.readouterr().out.strip() == str(out)                      # says where the result is
    assert [p.name for p in cache.iterdir()] == [entry.name]
    assert {p: p.stat().st_mtime_ns for p in entry.rglob("*")} == before    # not rebuilt
    info = probe(out)
    assert info.video.width == 360 and info.audio and abs(info.duration - 3.0) < 0.1
    for side in ("a.contact_sheet.png", "a.alignment.TextGrid", "a.selection.json"):
        assert (out.parent / side).is_file()


def test_failed_build_leaves_nothing_in_the_cache(tmp_path):
    not_video = tmp_path / "notes.mp4"
    not_video.write_text("these are not frames\n")
    cache = tmp_path / "cache"
    with pytest.raises(UserError):
        cached_subject([not_video], None, cache_dir=cache)
    assert not any(cache.iterdir())


def test_cache_key_follows_content_not_names(tmp_path):
    copy = tmp_path / "renamed.mp4"
    shutil.copyfile(video(CLIPS[0]), copy)
    texts = [transcript(CLIPS[0]).read_text()]
    key = subject_cache_key([video(CLIPS[0])], texts)
    assert subject_cache_key([copy], texts) == key                       # same bytes, another name
    assert subject_cache_key([copy], ["another transcript"]) != key
    assert subject_cache_key([copy], None) != key
    assert subject_cache_key([copy], texts, person="auto") == key
    assert len({key, subject_cache_key([copy], texts, person=1), subject_cache_key([copy], texts, person="largest"),
                subject_cache_key([copy], texts, person=PersonAt(10, 20))}) == 4   # another person: another subject
    with copy.open("ab") as handle:
        handle.write(b"\0")
    assert subject_cache_key([copy], texts) != key


def test_run_inserts_a_line_into_an_edit(sample_subject_dir, sample_subject_sources, sample_edit, tmp_path, capsys):
    videos, texts = sample_subject_sources
    cache = tmp_path / "cache"
    shutil.copytree(sample_subject_dir, cache / subject_cache_key(videos, texts, person="center"))
    args = _footage_args(videos, texts, tmp_path)
    args += ["--audio", str(video("bbaf2n")), "--cache-dir", str(cache), "--background", str(sample_edit),
             "--at", "1.5", "--until", "3", "--person", "center"]
    out = tmp_path / "fixed.mp4"
    assert main(["-q", "run", *args, "-o", str(out)]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    insert = json.loads((tmp_path / "fixed.selection.json").read_text())["insert"]
    assert insert_summary(insert) == "line 1 at 1.5-3 s (38 frames, trimmed); person center; sound outside copied"
    assert len(list(cache.iterdir())) == 1 and probe(out).video.frame_count == probe(sample_edit).video.frame_count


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
