"""Plain helpers the tests call themselves: the bundled sample's files, footage and edits made from
them, small real media files, polling. Imported normally (``from support import sample_video``).

Why a module and not conftest.py: pytest's guidance is that fixtures go in conftest.py, which
pytest finds and loads itself, and that functions and constants tests import directly go in a
helper module. Every conftest.py is loaded under the same module name, so ``from conftest import``
picks whichever is first on ``sys.path``; and what is used while a module is collected
(``parametrize`` lists, module constants) cannot be a fixture. pytest's default ``prepend``
import mode puts this directory on ``sys.path``, as for ``test_service_harness``.
"""

from __future__ import annotations

import json
import subprocess
import time
import wave
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from rewrite.resources import sample_dir

SAMPLE = sample_dir() / "grid_s1"

SAMPLE_SUBJECT_CLIPS = ("bgwb7a", "praxzp", "lbaq5s", "swih6n", "bbbm1s", "pgbrzn")
"""Bundled clips of conftest's ``sample_subject_dir`` (plus one copy of swih6n with blank frames)."""

BLANKED_FRAMES = range(30, 40)
"""Frames of the ``swih6n_blanked`` copy replaced by the empty wall (no face)."""

EDIT_CLIPS = ("bbbm1s", "pgbrzn", "lbaq5s")
"""Bundled clips joined into conftest's ``sample_edit`` (9 s)."""


def sample_video(clip: str) -> Path:
    return SAMPLE / "video" / f"{clip}.mp4"


def sample_transcript(clip: str) -> Path:
    return SAMPLE / "transcripts" / f"{clip}.txt"


def sample_text(clip: str) -> str:
    """The bundled transcript of a sample clip."""
    return sample_transcript(clip).read_text(encoding="utf-8")


def blanked_copy(source: Path, out: Path, blank: range) -> Path:
    """A copy of a clip (same audio) whose frames in ``blank`` show only the wall behind the speaker."""
    from rewrite.media import VideoReader, VideoWriter

    with VideoReader(source) as reader, VideoWriter(out, reader.fps, reader.width, reader.height, audio=source) as writer:
        for i, frame in enumerate(reader):
            writer.write(np.full_like(frame, frame[5, 5]) if i in blank else frame)
    return out


def joined_edit(clips: list[Path], out: Path, *, side_by_side: Path | None = None) -> Path:
    """An edit as an editor exports it: ``clips`` joined (picture and sound) by the bundled ffmpeg,
    AAC without noise substitution; with ``side_by_side``, that clip's picture is put to the right
    of the first clip's (two people in frame, the sound the first clip's)."""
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


def silent_wav(path: Path, seconds: float = 0.0) -> Path:
    """A 16 kHz mono 16-bit WAV file of ``seconds`` of silence; by default a well-formed file with
    no samples in it."""
    with wave.open(str(path), "wb") as handle:
        handle.setnchannels(1)
        handle.setsampwidth(2)
        handle.setframerate(16000)
        handle.writeframes(b"\0\0" * int(16000 * seconds))
    return path


def with_version(directory: Path, version: int) -> dict:
    """Rewrite a subject directory's manifest to claim format ``version``; the new manifest."""
    path = directory / "subject.json"
    manifest = json.loads(path.read_text())
    manifest["version"] = version
    path.write_text(json.dumps(manifest))
    return manifest


def wait_for(condition: Callable[[], Any], timeout: float, what: str, every: float = 0.1) -> Any:
    """The first truthy value of ``condition()`` within ``timeout`` seconds; else AssertionError."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(every)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def hdr_clip(path: Path, transfer: str, frames: int = 12) -> Path:
    """The GRID clip as phones record HDR: HEVC 10-bit, BT.2020, ``transfer`` (HLG or PQ), tagged.

    SDR white becomes HDR reference white (203 cd/m^2, ITU-R BT.2408's SDR-to-HDR mapping), so a
    right decode gives back the SDR picture.
    """
    import imageio_ffmpeg

    clip = sample_dir() / "grid_s1" / "video" / "bbaf2n.mp4"
    subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-loglevel", "error", "-y", "-i", str(clip), "-an",
                    "-frames:v", str(frames), "-vf",
                    "setparams=color_primaries=bt709:color_trc=bt709:colorspace=smpte170m:range=tv,zscale=t=linear,"
                    f"format=gbrpf32le,zscale=p=2020:t={transfer}:m=2020_ncl:r=limited:npl=203,format=yuv420p10le",
                    "-c:v", "libx265", "-preset", "ultrafast", "-crf", "10",
                    "-x265-params", f"log-level=error:colorprim=bt2020:transfer={transfer}:colormatrix=bt2020nc",
                    "-color_primaries", "bt2020", "-color_trc", transfer, "-colorspace", "bt2020nc", "-tag:v", "hvc1",
                    str(path)], check=True)
    return path
