"""Checking uploaded media by probing its content (never trusting the name or the declared type)
and turning what the client sent into validated job inputs."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from app.errors import ApiError
from app.uploads import UploadedFile
from rewrite.errors import MediaError, NotMediaError
from rewrite.media import MediaInfo, probe

# What each upload is for, and the streams that use needs.
FOOTAGE, AUDIO, BACKGROUND = "video", "audio", "background"

# Stored file extension by FFmpeg demuxer (first name of ``container.format.name``); the
# extension is informative only, readers probe content.
_EXTENSIONS = {"mov": ".mp4", "matroska": ".mkv", "avi": ".avi", "mpeg": ".mpg", "mpegts": ".ts", "wav": ".wav",
               "mp3": ".mp3", "flac": ".flac", "ogg": ".ogg", "aac": ".aac", "flv": ".flv", "asf": ".wmv"}


@dataclass(frozen=True)
class Limits:
    """Longest media accepted, in seconds (``REWRITE_MAX_VIDEO_SECONDS``, ``REWRITE_MAX_AUDIO_SECONDS``):
    the upload size limit alone would let a tiny, very long file tie up a worker."""

    max_video_seconds: float
    max_audio_seconds: float


def check_media(upload: UploadedFile, use: str, limits: Limits) -> tuple[MediaInfo, dict[str, Any]]:
    """Probe an upload and check it can serve ``use``; returns the probe and a description of the
    file for the job record. Raises :class:`ApiError` 415 (not media), 422 (damaged, empty, a
    needed stream missing) or 413 (too long)."""
    name = upload.filename
    if upload.size == 0:
        raise ApiError(422, "empty_media", f"{name!r} is empty (0 bytes); upload the actual file")
    try:
        info = probe(upload.path)
    except MediaError as error:
        message = str(error).replace(str(upload.path), repr(name))
        raise ApiError(415 if isinstance(error, NotMediaError) else 422, error.code, message) from None
    if use in (FOOTAGE, BACKGROUND) and info.video is None:
        raise ApiError(422, "no_video_stream", f"{name!r} has no video stream; the {use} must be a video of the person")
    if use in (FOOTAGE, AUDIO) and not info.audio:
        why = ("the footage's own speech is analysed to cut it into triphone clips"
               if use == FOOTAGE else "the new audio is what the person will mouth")
        raise ApiError(422, "no_audio_stream", f"{name!r} has no audio stream; {why}")
    limit = limits.max_audio_seconds if use == AUDIO else limits.max_video_seconds
    if not math.isfinite(info.duration) or info.duration > limit:
        variable = "REWRITE_MAX_AUDIO_SECONDS" if use == AUDIO else "REWRITE_MAX_VIDEO_SECONDS"
        raise ApiError(413, "too_long", f"{name!r} lasts {info.duration:.0f} s; the limit is {limit:g} s "
                                        f"({variable}); cut it into shorter pieces")
    described: dict[str, Any] = {"filename": name, "bytes": upload.size, "duration": round(info.duration, 3)}
    if info.video is not None:
        described.update(width=info.video.display_width, height=info.video.display_height,
                         fps=round(info.video.fps, 3))
    return info, described


def stored_name(stem: str, info: MediaInfo) -> str:
    """Server-side file name for an input, e.g. ``video-0.mp4``."""
    return stem + _EXTENSIONS.get(info.container.split(",")[0], ".media")


def parse_alpha(text: str | None) -> float | None:
    """The ``alpha`` field as a number in [0, 1], or None when not given; 422 otherwise."""
    if text is None:
        return None
    try:
        alpha = float(text)
    except ValueError:
        alpha = math.nan
    if not 0.0 <= alpha <= 1.0:
        raise ApiError(422, "bad_option", f"alpha={text!r}: give a number from 0 (lip shape only) to 1 "
                                          "(phoneme context only), or leave it out for the default")
    return alpha


def parse_debug(values: list[str], allowed: tuple[str, ...]) -> list[str]:
    """``debug`` may be repeated or comma-separated; names must be known debug outputs."""
    names = [name.strip() for value in values for name in value.split(",") if name.strip()]
    unknown = [name for name in names if name not in allowed]
    if unknown:
        raise ApiError(422, "bad_option", f"unknown debug output(s) {unknown}; choose from {list(allowed)}")
    return list(dict.fromkeys(names))


def parse_webhook_url(text: str | None) -> str | None:
    """The ``webhook_url`` field if it is an http(s) URL with a host, or None when not given; 422 otherwise."""
    if text is None:
        return None
    parts = urlsplit(text)
    if parts.scheme not in ("http", "https") or not parts.hostname or len(text) > 2000:
        raise ApiError(422, "bad_option", f"webhook_url={text[:100]!r}: give an http:// or https:// URL")
    return text


def parse_name(text: str | None, default: str) -> str:
    """A subject's display name, whitespace collapsed; ``default`` (the first video's filename) if empty."""
    name = re.sub(r"\s+", " ", text or "").strip()
    if len(name) > 200:
        raise ApiError(422, "bad_option", "name is longer than 200 characters; shorten it")
    return name or default


def transcripts_for(files: list[UploadedFile], transcripts: list[str], what: str) -> list[str | None]:
    """Pair ``transcript`` fields with files in order: none at all, or one per file ('' = none)."""
    if not transcripts:
        return [None] * len(files)
    if len(transcripts) != len(files):
        raise ApiError(422, "bad_option", f"{len(transcripts)} transcript fields for {len(files)} {what} files; "
                                          "send one per file (an empty one where there is none) or none at all")
    return [text.strip() or None for text in transcripts]


def write_text(path: Path, text: str | None) -> None:
    """Write a transcript input file; no file at all means the job has no transcript."""
    if text is not None:
        path.write_text(text + "\n", encoding="utf-8")


def check_alignment(upload: UploadedFile, duration: float, media_name: str) -> tuple[str, dict[str, Any]]:
    """Read an uploaded alignment (TextGrid/JSON, any phone alphabet the reader knows) and check it
    against the duration of the media it times; returns its stored name's suffix and a
    description for the job record. 422 ``bad_alignment`` when it is unreadable or does not fit."""
    import shutil
    import tempfile

    from rewrite.audio import SegmentationError, read_alignment

    suffix = Path(upload.filename).suffix.lower()
    if suffix not in (".textgrid", ".json"):
        raise ApiError(422, "bad_alignment", f"{upload.filename!r}: an alignment must be a .TextGrid (Praat) or a .json "
                                             "file (rewrite align -o OUT.json); name the upload with its suffix")
    with tempfile.TemporaryDirectory() as work:   # the reader picks the format by suffix
        named = Path(work) / f"alignment{suffix}"
        shutil.copyfile(upload.path, named)
        try:
            seg = read_alignment(named, duration)
        except SegmentationError as error:
            message = str(error).replace(str(named), repr(upload.filename)).replace("the audio", repr(media_name))
            raise ApiError(422, "bad_alignment", message) from None
    return suffix, {"filename": upload.filename, "words": len(seg.words), "phones": len(seg.phones)}


def alignments_for(files: list[UploadedFile], alignments: list[UploadedFile], what: str) -> list[UploadedFile | None]:
    """Pair ``alignment`` uploads with files in order: none at all, or one per file."""
    if not alignments:
        return [None] * len(files)
    if len(alignments) != len(files):
        raise ApiError(422, "bad_option", f"{len(alignments)} alignment files for {len(files)} {what} files; "
                                          f"send one alignment per {what} file, in the same order, or none")
    return list(alignments)
