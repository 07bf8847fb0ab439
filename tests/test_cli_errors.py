"""Bad input and bad outputs at the command line: one line, exit 2, nothing lost, nothing half-written.

Real files throughout (bundled clips, a text file named .mp4, a truncated mp4, ...). Outputs are
checked before the work starts; an existing output is replaced only by a complete new one, and a
command's own input is never overwritten.
"""

from __future__ import annotations

import hashlib
import shutil
import socket
import subprocess
from pathlib import Path

import numpy as np
import pytest

from support import sample_text, sample_video
from rewrite.cli import main
from rewrite.client import Client, ClientError
from rewrite.media import VideoWriter, load_audio
from test_service_harness import REWRITE, free_port

CLIP = sample_video("bbaf2n")


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _one_line_error(capsys: pytest.CaptureFixture[str], *args: str) -> str:
    """Run ``rewrite -q ARGS`` in-process; it must fail with exit 2 and one line on stderr."""
    try:
        status = main(["-q", *args])
    except SystemExit as stop:  # argparse's own option errors exit (with our format and status)
        status = stop.code
    assert status == 2
    err = capsys.readouterr().err
    assert err.startswith("rewrite") and err.count("\n") == 1 and "Traceback" not in err, err
    return err


@pytest.fixture
def files(tmp_path: Path) -> dict[str, Path]:
    """Inputs users get wrong: a directory, text named .mp4, an empty and a truncated mp4, a file."""
    out = {"dir": tmp_path / "folder.mp4", "text": tmp_path / "notes.mp4", "empty": tmp_path / "empty.mp4",
           "truncated": tmp_path / "cut.mp4", "file": tmp_path / "plain.txt"}
    out["dir"].mkdir()
    out["text"].write_text("these are not frames\n")
    out["empty"].touch()
    out["truncated"].write_bytes(CLIP.read_bytes()[:30000])
    out["file"].write_text("a file, not a directory\n")
    return out


@pytest.mark.parametrize(("kind", "message"), [
    ("dir", "is a directory"), ("text", "not an audio or video file"), ("empty", "empty (0 bytes)"),
    ("truncated", "truncated"),
])
@pytest.mark.parametrize("command", ["align", "track", "dub"])
def test_unusable_inputs_are_named_with_what_to_do(capsys, tmp_path, files, sample_subject_dir, command, kind,
                                                     message):
    media = str(files[kind])
    args = {"align": ["align", media, "-o", str(tmp_path / "a.json")],
            "track": ["track", media, "-o", str(tmp_path / "t.npz")],
            "dub": ["dub", str(sample_subject_dir), media, "-o", str(tmp_path / "d.mp4")]}[command]
    assert message in _one_line_error(capsys, *args)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in files.values())  # nothing new


@pytest.mark.parametrize(("output", "message"), [
    ("{dir}", "is a directory"),
    ("{file}/out.{ext}", "not a directory"),      # a parent that is a file: before any work, not after it
    ("out.wrong", "must end in"),
])
@pytest.mark.parametrize(("command", "ext"), [("align", "json"), ("track", "npz"), ("run", "mp4")])
def test_outputs_that_cannot_be_written_are_refused_before_the_work(capsys, tmp_path, files, command, ext, output,
                                                                     message):
    target = output.format(dir=files["dir"], file=files["file"], ext=ext)
    target = target if target.startswith("/") else str(tmp_path / target)
    args = {"align": ["align", str(CLIP), "-o", target],
            "track": ["track", str(CLIP), "-o", target],
            "run": ["run", "--video", str(CLIP), "--audio", str(CLIP), "--cache-dir", str(tmp_path / "cache"),
                    "-o", target]}[command]
    assert message in _one_line_error(capsys, *args)
    assert not (tmp_path / "cache").exists()      # refused before the subject build


def test_an_input_is_never_overwritten(capsys, tmp_path, sample_subject_dir):
    line = shutil.copyfile(CLIP, tmp_path / "line.mp4")
    before = _digest(line)
    err = _one_line_error(capsys, "dub", str(sample_subject_dir), str(line), "-o", str(line))
    assert "also an input" in err
    err = _one_line_error(capsys, "track", str(line), "-o", str(tmp_path / "t.npz"), "--preview", str(line))
    assert "also an input" in err
    assert _digest(line) == before and sorted(p.name for p in tmp_path.iterdir()) == ["line.mp4"]


def test_a_failed_dub_leaves_no_output_and_keeps_the_old_one(capsys, tmp_path, sample_subject_dir):
    # a background without a face fails in the render stage, after the audio was aligned
    background = tmp_path / "wall.mp4"
    with VideoWriter(background, 25, 160, 128) as writer:
        for _ in range(10):
            writer.write(np.full((128, 160, 3), 90, np.uint8))
    old = tmp_path / "take.mp4"
    shutil.copyfile(CLIP, old)
    before = _digest(old)
    err = _one_line_error(capsys, "dub", str(sample_subject_dir), str(CLIP), "-o", str(old),
                          "--background", str(background))
    assert "no usable face" in err
    assert _digest(old) == before                                       # the earlier take is intact
    assert sorted(p.name for p in tmp_path.iterdir()) == ["take.mp4", "wall.mp4"]  # no side files, no partials


def test_align_replaces_an_existing_output_only_when_it_has_a_new_one(capsys, tmp_path):
    out = tmp_path / "line.json"
    out.write_text("an earlier alignment\n")
    silent = tmp_path / "silence.wav"
    import soundfile

    soundfile.write(silent, np.zeros(16000, np.float32), 16000)
    assert "silent" in _one_line_error(capsys, "align", str(silent), "-o", str(out))
    assert out.read_text() == "an earlier alignment\n"
    assert main(["-q", "align", str(CLIP), "--transcript", str(sample_video("bbaf2n").parents[1] / "transcripts" /
                                                                "bbaf2n.txt"), "-o", str(out)]) == 0
    assert '"words"' in out.read_text() and sorted(p.name for p in tmp_path.iterdir()) == ["line.json", "silence.wav"]
    assert out.stat().st_mode & 0o777 == silent.stat().st_mode & 0o777   # the usual mode, not a temporary file's 0600


def test_transcripts_that_are_not_text_are_one_line_errors(capsys, tmp_path):
    latin1 = tmp_path / "line.txt"
    latin1.write_bytes("caf\xe9 au lait".encode("latin-1"))
    assert "not UTF-8" in _one_line_error(capsys, "align", str(CLIP), "--transcript", str(latin1),
                                          "-o", str(tmp_path / "a.json"))
    # the remote commands read transcripts before talking to any service
    assert "not UTF-8" in _one_line_error(capsys, "remote", "subject", "create", str(CLIP), "--transcript", str(latin1))
    assert "give one per file" in _one_line_error(capsys, "remote", "subject", "create", str(CLIP),
                                                  "--transcript", str(latin1), "--transcript", str(latin1))


def test_alignments_that_do_not_fit_are_one_line_errors(capsys, tmp_path, sample_subject_dir):
    """An alignment of another (longer) recording, a file of words only, a broken file, a count
    that does not match the videos: each refused, saying what is wrong and what to do."""
    from rewrite.audio import Interval, Segmentation

    out = str(tmp_path / "o.mp4")
    longer = Segmentation([Interval("hello", 0.5, 4.5)], [Interval("sil", 0.0, 0.5), Interval("HH", 0.5, 4.5)], 5.0)
    cases = {
        "run to 5.00 s but the audio lasts 2.98 s": longer.write(tmp_path / "longer.TextGrid"),
        "has no phone intervals": Segmentation([Interval("bin", 0.5, 1.0)], [], 3.0).write(tmp_path / "words.json"),
        "not valid JSON": tmp_path / "broken.json",
    }
    (tmp_path / "broken.json").write_text("{\"words\": [")
    for message, path in cases.items():
        assert message in _one_line_error(capsys, "dub", str(sample_subject_dir), str(CLIP), "--alignment", str(path), "-o", out)
    assert "one alignment per video" in _one_line_error(
        capsys, "run", "--video", str(CLIP), "--video", str(CLIP), "--video-alignment", str(cases["has no phone intervals"]),
        "--audio", str(CLIP), "-o", out)
    assert not Path(out).exists()


def test_remote_options_are_checked_before_any_upload(capsys, tmp_path):
    assert "is not a service URL" in _one_line_error(capsys, "remote", "--url", "localhost:8000", "subject", "list")
    assert "outside [0, 1]" in _one_line_error(capsys, "remote", "dub", "sub_x", str(CLIP), "--alpha", "2")
    assert "invalid choice" in _one_line_error(capsys, "remote", "dub", "sub_x", str(CLIP), "--debug-output", "x")
    notes = tmp_path / "notes.txt"
    notes.write_text("keep me\n")
    assert "must end in" in _one_line_error(capsys, "remote", "dub", "sub_x", str(CLIP), "-o", str(notes))
    assert notes.read_text() == "keep me\n"
    with pytest.raises(ClientError, match="not a service URL"):
        Client("ftp://example.org")


def test_serve_on_a_busy_port_is_a_one_line_error(tmp_path):
    port = free_port()
    with socket.create_server(("127.0.0.1", port)):
        done = subprocess.run([REWRITE, "serve", "--port", str(port), "--workers", "0", "--data-dir",
                               str(tmp_path / "data")], capture_output=True, text=True, timeout=120,
                              env={"REWRITE_API_KEYS": "k", "PATH": "/usr/bin:/bin"})
    assert done.returncode == 2 and done.stderr.startswith("rewrite: error: cannot listen on 127.0.0.1:")
    assert len(done.stderr.splitlines()) == 1


def test_transcript_audio_pair_is_still_a_working_dub(tmp_path, sample_subject_dir):
    # the checks must not get in the way: the README's dub with --report and a debug view
    audio = tmp_path / "line.wav"
    import soundfile

    soundfile.write(audio, load_audio(CLIP), 16000)
    transcript = tmp_path / "line.txt"
    transcript.write_text(sample_text("bbaf2n"), encoding="utf-8")
    out = tmp_path / "out" / "dubbed.mp4"
    assert main(["-q", "dub", str(sample_subject_dir), str(audio), "--transcript", str(transcript), "-o", str(out),
                 "--report", str(tmp_path / "reports" / "selection.json"), "--debug-output", "contact_sheet"]) == 0
    assert sorted(p.name for p in out.parent.iterdir()) == [
        "dubbed.alignment.TextGrid", "dubbed.contact_sheet.png", "dubbed.mp4", "dubbed.selection.json"]
    assert (tmp_path / "reports" / "selection.json").read_bytes() == (out.parent / "dubbed.selection.json").read_bytes()


def test_insert_and_person_options_are_checked_before_the_work(capsys, tmp_path, sample_subject_dir, sample_edit):
    out = str(tmp_path / "out.mp4")
    dub = ["dub", str(sample_subject_dir), str(CLIP), "-o", out]
    assert "give the edit as --background" in _one_line_error(capsys, *dub, "--at", "2")
    assert "--until needs --at" in _one_line_error(capsys, *dub, "--background", str(sample_edit), "--until", "2")
    assert "is not after --at" in _one_line_error(capsys, *dub, "--background", str(sample_edit), "--at", "3",
                                                  "--until", "2")
    assert "a point X,Y[@T]" in _one_line_error(capsys, *dub, "--person", "left")
    assert "after the edit's end" in _one_line_error(capsys, *dub, "--background", str(sample_edit), "--at", "8.5")
    assert "is not a number" in _one_line_error(capsys, *dub, "--background", str(sample_edit), "--at", "soon")
    assert "a point X,Y[@T]" in _one_line_error(capsys, "subject", "build", str(CLIP), "-o", str(tmp_path / "s"),
                                                "--person", "1,2,3")
    assert "a point X,Y[@T]" in _one_line_error(capsys, "remote", "dub", "sub_x", str(CLIP), "--person", "x")
    assert "--until needs --at" in _one_line_error(capsys, "remote", "batch", "sub_x", str(CLIP), "--background",
                                                   str(sample_edit), "--until", "3")
    assert not (tmp_path / "out.mp4").exists()
