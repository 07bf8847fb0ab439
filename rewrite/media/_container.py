"""Opening media files with PyAV, and turning every FFmpeg failure into a :class:`MediaError`.

All of ``rewrite.media`` opens files through :func:`open_input` and runs decoding under
:func:`media_errors`, so no raw PyAV/FFmpeg exception ever reaches a user: each becomes one of the
specific :mod:`rewrite.errors` types with a message saying what is wrong and what to do.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import av
import av.error

from rewrite.errors import (
    CorruptMediaError,
    EmptyMediaError,
    MediaError,
    MediaNotFoundError,
    NotMediaError,
)

PathLike = str | os.PathLike[str]

# A stream ending more than this before the length the file states has lost data (truncated).
TRUNCATION_SLACK_S = 0.5
# Containers whose muxer writes the exact length in the header (Matroska's Duration, WAV's data
# size, FLAC's sample count), so a shorter stream means the file was cut. Others may only
# estimate it (MP3 and ADTS from the bit rate; MPEG-TS), and MP4 is checked by its sample table.
_EXACT_LENGTH_FORMATS = ("matroska", "wav", "flac", "w64", "aiff")

# Demuxers FFmpeg picks for single pictures: a still image is not footage or speech.
_IMAGE_FORMATS = frozenset({"image2", "apng"})
_IMAGE_FORMAT_SUFFIX = "_pipe"

# File signatures of containers we expect: when FFmpeg cannot open a file that starts with one of
# these, the file is damaged media (usually truncated), not some other kind of file.
_MAGIC_AT_0 = (b"RIFF", b"ID3", b"fLaC", b"OggS", b"\x1a\x45\xdf\xa3", b"FORM", b"\x00\x00\x01\xba", b"\x00\x00\x01\xb3")
_MAGIC_AT_4 = (b"ftyp", b"moov", b"mdat", b"free", b"wide", b"skip")


def looks_like_media(head: bytes) -> bool:
    """Whether the first bytes of a file carry a known audio/video container signature.

    Used only to choose between "not a media file" and "damaged media file" after FFmpeg
    failed to open it, so the user is told the right thing to do.
    """
    return head.startswith(_MAGIC_AT_0) or head[4:8] in _MAGIC_AT_4


def check_file(path: PathLike) -> Path:
    """Raise the right :class:`MediaError` if ``path`` is not an existing, non-empty file."""
    path = Path(path)
    if not path.exists():
        raise MediaNotFoundError(f"{path}: no such file; check the path")
    if not path.is_file():
        raise MediaNotFoundError(f"{path}: is a directory, not a media file; give the path of a video or audio file")
    if path.stat().st_size == 0:
        raise EmptyMediaError(f"{path}: the file is empty (0 bytes); re-export or re-copy it")
    return path


def _read_head(path: Path) -> bytes:
    with path.open("rb") as handle:
        return handle.read(16)


def open_input(path: PathLike) -> av.container.InputContainer:
    """Open ``path`` for reading; every failure becomes a specific :class:`MediaError`."""
    path = check_file(path)
    try:
        container = av.open(str(path), mode="r", metadata_errors="ignore")
    except PermissionError as error:
        raise MediaError(f"{path}: cannot be read ({error.strerror}); check its permissions") from error
    except (av.error.FFmpegError, OSError, UnicodeDecodeError) as error:
        if looks_like_media(_read_head(path)):
            raise CorruptMediaError(
                f"{path}: the media file is damaged or truncated and cannot be opened ({_reason(error)}); "
                "re-export or re-download it"
            ) from error
        raise NotMediaError(
            f"{path}: not an audio or video file FFmpeg can read; give a video (mp4, mov, mkv, ...) "
            "or audio file (wav, mp3, m4a, flac, ogg)"
        ) from error
    fmt = container.format.name
    if fmt in _IMAGE_FORMATS or fmt.endswith(_IMAGE_FORMAT_SUFFIX):
        container.close()
        raise NotMediaError(f"{path}: is a still image ({fmt.removesuffix(_IMAGE_FORMAT_SUFFIX)}), not a video or audio file; "
                            "give a video of the person talking or an audio file")
    if not container.streams.video and not container.streams.audio:
        container.close()
        raise EmptyMediaError(f"{path}: the file holds no audio or video streams; re-export it with its audio/video")
    try:
        _check_streams(container, path)
        _check_not_truncated(container, path)
    except CorruptMediaError:
        container.close()
        raise
    return container


def _check_streams(container: av.container.InputContainer, path: Path) -> None:
    """Every audio and video stream has a decoder and a usable time base (a damaged header can
    give an unknown codec tag, or a time scale of 0 that PyAV turns into a division by zero)."""
    with media_errors(path, "reading the stream headers"):
        for stream in (*container.streams.video, *container.streams.audio):
            if stream.codec_context is None:
                raise CorruptMediaError(
                    f"{path}: its {stream.type} stream uses a codec FFmpeg cannot decode (unknown or damaged codec "
                    "tag); re-export the file (e.g. as H.264/AAC mp4 or PCM wav)")
            _ = stream.time_base, stream.start_time, stream.duration


def _check_not_truncated(container: av.container.InputContainer, path: Path) -> None:
    """A packet index (MP4 sample table) pointing past the end of the file means it was cut short."""
    size = path.stat().st_size
    for stream in container.streams:
        entries = stream.index_entries
        if entries and (last := entries[-1]).pos + last.size > size:
            raise CorruptMediaError(
                f"{path}: the file is truncated (its index expects {last.pos + last.size} bytes, "
                f"the file has {size}); re-copy or re-export it"
            )


def stated_end(container: av.container.InputContainer) -> float | None:
    """The file's length in seconds where its header states it exactly, else None."""
    if container.duration is None or not container.format.name.startswith(_EXACT_LENGTH_FORMATS):
        return None
    return container.duration / av.time_base


def check_complete(path: PathLike, what: str, decoded_end: float, expected_end: float | None) -> None:
    """Raise :class:`CorruptMediaError` if ``what`` ends well before the length the file states."""
    if expected_end is not None and decoded_end < expected_end - TRUNCATION_SLACK_S:
        raise CorruptMediaError(
            f"{path}: the {what} stops at {decoded_end:.2f} s but the file says it lasts {expected_end:.2f} s; "
            "the file is truncated or damaged; re-copy or re-export it"
        )


def _reason(error: BaseException) -> str:
    """FFmpeg's own short explanation, without PyAV's errno/filename decoration."""
    if isinstance(error, av.error.FFmpegError) and error.strerror:
        return str(error.strerror)
    return str(error) or type(error).__name__


@contextmanager
def media_errors(path: PathLike, doing: str) -> Iterator[None]:
    """Map FFmpeg errors raised while ``doing`` something with ``path`` to :class:`CorruptMediaError`.

    Decoding only fails on damaged data (a readable header was checked when opening), so a
    decode-time FFmpeg error means the file is corrupt or truncated. PyAV turns some absurd header
    values (a zero time base, a huge count) into Python's arithmetic errors; those are the file's too.
    """
    try:
        yield
    except (av.error.FFmpegError, ZeroDivisionError, OverflowError) as error:
        raise CorruptMediaError(
            f"{path}: the media data is damaged or truncated ({_reason(error)} while {doing}); "
            "re-export or re-download the file"
        ) from error
