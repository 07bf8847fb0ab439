"""Fixtures shared by several test modules."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rewrite.resources import sample_dir

SAMPLE = sample_dir() / "grid_s1"

SAMPLE_SUBJECT_CLIPS = ("bgwb7a", "praxzp", "lbaq5s", "swih6n", "bbbm1s", "pgbrzn")
"""Bundled ``subject`` clips of :func:`sample_subject_dir` (plus one copy of swih6n with blank frames)."""

BLANKED_FRAMES = range(30, 40)
"""Frames of the ``swih6n_blanked`` copy replaced by the empty wall (no face)."""


def sample_text(clip: str) -> str:
    """The bundled transcript of a sample clip."""
    return (SAMPLE / "transcripts" / f"{clip}.txt").read_text(encoding="utf-8")


def sample_video(clip: str) -> Path:
    return SAMPLE / "video" / f"{clip}.mp4"


def blanked_copy(source: Path, out: Path, blank: range) -> Path:
    """A copy of a clip (same audio) whose frames in ``blank`` show only the wall behind the speaker."""
    from rewrite.media import VideoReader, VideoWriter

    with VideoReader(source) as reader, VideoWriter(out, reader.fps, reader.width, reader.height, audio=source) as writer:
        for i, frame in enumerate(reader):
            writer.write(np.full_like(frame, frame[5, 5]) if i in blank else frame)
    return out


@pytest.fixture(scope="session")
def sample_subject_dir(tmp_path_factory) -> Path:
    """A subject built once per session with the real pipeline (segment, track, index) from six
    bundled clips with their transcripts and a copy of ``swih6n`` with frames 30-39 blanked.

    Treat it as read-only; tests that change a subject build or copy their own.
    """
    from rewrite.pipeline import build_subject

    tmp = tmp_path_factory.mktemp("sample-subject")
    blanked = blanked_copy(sample_video("swih6n"), tmp / "swih6n_blanked.mp4", BLANKED_FRAMES)
    videos = [sample_video(c) for c in SAMPLE_SUBJECT_CLIPS] + [blanked]
    texts = [sample_text(c) for c in SAMPLE_SUBJECT_CLIPS] + [sample_text("swih6n")]
    build_subject(videos, tmp / "subject", transcripts=texts)
    return tmp / "subject"


EDIT_CLIPS = ("bbbm1s", "pgbrzn", "lbaq5s")
"""Bundled clips joined into :func:`sample_edit` (9 s)."""


def joined_edit(clips: list[Path], out: Path, *, side_by_side: Path | None = None) -> Path:
    """An edit as an editor exports it: ``clips`` joined (picture and sound) by the bundled ffmpeg,
    AAC without noise substitution; with ``side_by_side``, that clip's picture is put to the right
    of the first clip's (two people in frame, the sound the first clip's)."""
    import subprocess

    import imageio_ffmpeg

    listing = out.with_suffix(".txt")
    listing.write_text("".join(f"file '{c}'\n" for c in clips), encoding="utf-8")
    inputs = ["-f", "concat", "-safe", "0", "-i", str(listing)]
    if side_by_side is not None:
        inputs = ["-i", str(clips[0]), "-i", str(side_by_side), "-filter_complex", "[0:v][1:v]hstack=inputs=2[v]",
                  "-map", "[v]", "-map", "0:a"]
    subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-loglevel", "error", "-y", *inputs, "-c:v", "libx264",
                    "-preset", "veryfast", "-crf", "18", "-pix_fmt", "yuv420p", "-c:a", "aac", "-b:a", "128k",
                    "-aac_pns", "0", str(out)], check=True)
    return out


@pytest.fixture(scope="session")
def sample_edit(tmp_path_factory) -> Path:
    """9 s of edit (three bundled clips not used as line audio) for insert mode."""
    return joined_edit([sample_video(c) for c in EDIT_CLIPS], tmp_path_factory.mktemp("edit") / "edit.mp4")
