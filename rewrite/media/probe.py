"""What a media file holds: container, duration, video and audio stream properties.

:func:`probe` reads the header, the packet index (or, when the container has no full index, the
first packets) and decodes one video frame, so it is cheap for any length of file but still
reports what matters downstream: the true frame count, whether the frame rate varies, the
rotation a player would apply, and the pixel aspect ratio.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

import av
import numpy as np

from rewrite.errors import EmptyMediaError
from rewrite.media._container import PathLike, check_complete, media_errors, open_input, stated_end
from rewrite.media.hdr import hdr_kind, hdr_warning

# Frame intervals varying by more than this fraction of the median mean the rate is variable
# (timestamp rounding of a constant rate, e.g. 33/34 ms at 29.97 fps in 1/1000 s, stays below).
_VFR_TOLERANCE = 0.1
# Without a full packet index, only this many packets are demuxed to judge the frame rate.
_MAX_SCANNED_PACKETS = 3000


@dataclass(frozen=True)
class VideoInfo:
    """The first video stream.

    Attributes
    ----------
    codec : str
        FFmpeg decoder name, e.g. ``"h264"``.
    width, height : int
        Stored picture size in pixels, *before* rotation (what the decoder outputs).
    fps : float
        Nominal frame rate: the stream's average rate (frames / duration), which is the
        rate :class:`~rewrite.media.VideoReader` outputs by default.
    frame_count : int
        Number of frames stored in the stream (from the index, else estimated from duration).
    variable_frame_rate : bool
        Whether frame intervals vary (phone and screen recordings often do).
    rotation : int
        Degrees counter-clockwise the picture must be turned to display upright (FFmpeg's
        display matrix convention, 0, 90, 180 or 270; a phone held upright is usually 270).
    pixel_aspect : Fraction
        Sample (pixel) aspect ratio: ``1`` for square pixels, e.g. ``16/15`` for PAL 4:3 DV.
    start_time : float
        Time of the first frame on the file's timeline, in seconds.
    duration : float
        Duration of the video stream in seconds.
    hdr : str or None
        ``"HLG"`` or ``"PQ"`` for HDR footage (phones record it by default), ``"BT.2020"`` for a
        wide gamut with an SDR curve, None for SDR: the reader tone-maps the first two and converts
        the third to BT.709 (:mod:`rewrite.media.hdr`).
    """

    codec: str
    width: int
    height: int
    fps: float
    frame_count: int
    variable_frame_rate: bool
    rotation: int
    pixel_aspect: Fraction
    start_time: float
    duration: float
    hdr: str | None = None

    @property
    def warnings(self) -> list[str]:
        """What a report should tell the user about how these frames are read (e.g. tone-mapped HDR)."""
        return [hdr_warning(self.hdr)] if self.hdr else []

    @property
    def display_width(self) -> int:
        """Width of upright, square-pixel frames (what the reader outputs by default)."""
        return self._display_size()[0]

    @property
    def display_height(self) -> int:
        """Height of upright, square-pixel frames (what the reader outputs by default)."""
        return self._display_size()[1]

    def _display_size(self) -> tuple[int, int]:
        width, height = square_pixel_size(self.width, self.height, self.pixel_aspect)
        return (height, width) if self.rotation in (90, 270) else (width, height)


@dataclass(frozen=True)
class AudioInfo:
    """One audio stream: FFmpeg decoder name, sample rate in Hz, number of channels."""

    codec: str
    sample_rate: int
    channels: int


@dataclass(frozen=True)
class MediaInfo:
    """A media file: container format name, duration in seconds, its video and audio streams."""

    path: Path
    container: str
    duration: float
    video: VideoInfo | None
    audio: list[AudioInfo] = field(default_factory=list)


def probe(path: PathLike) -> MediaInfo:
    """Describe the streams of a media file.

    Parameters
    ----------
    path : str or os.PathLike
        Any file FFmpeg reads (video or audio).

    Returns
    -------
    MediaInfo

    Raises
    ------
    MediaNotFoundError, NotMediaError, CorruptMediaError, EmptyMediaError
        When the file is missing, not media, damaged or truncated, or holds nothing.
    """
    with open_input(path) as container:
        return probe_container(container, Path(path))


def probe_container(container: av.container.InputContainer, path: Path) -> MediaInfo:
    """:func:`probe` on an already opened container (the reader uses it to avoid reopening).

    Every step runs under :func:`media_errors`: a damaged header can make any PyAV call fail
    (a seek on a bit-flipped MP4 raises ``av.error.PermissionError``), and that is the file's fault.
    """
    with media_errors(path, "reading the file's streams"):
        video = _video_info(container, path) if container.streams.video else None
        audio = [
            AudioInfo(codec=s.codec_context.name, sample_rate=int(s.codec_context.sample_rate or 0),
                      channels=int(s.codec_context.channels or 0))
            for s in container.streams.audio
        ]
        duration = _container_duration(container, video)
    if duration <= 0 and (video is None or video.frame_count == 0):
        raise EmptyMediaError(f"{path}: the file has zero length (no frames or samples); re-export it")
    return MediaInfo(path=path, container=container.format.name, duration=duration, video=video, audio=audio)


def square_pixel_size(width: int, height: int, pixel_aspect: Fraction) -> tuple[int, int]:
    """Frame size with square pixels: the width is stretched (or shrunk) by the pixel aspect."""
    if pixel_aspect == 1:
        return width, height
    return max(1, round(width * pixel_aspect)), height


def _container_duration(container: av.container.InputContainer, video: VideoInfo | None) -> float:
    if container.duration is not None and container.duration > 0:
        return container.duration / av.time_base
    ends = [float((s.start_time or 0) * s.time_base + s.duration * s.time_base)
            for s in container.streams if s.duration and s.time_base]
    if video is not None:
        ends.append(video.start_time + video.duration)
    return max(ends, default=0.0)


def _frame_rate(stream: av.video.stream.VideoStream) -> Fraction | None:
    for rate in (stream.average_rate, stream.guessed_rate, stream.base_rate):
        if rate is not None and rate > 0:
            return Fraction(rate)
    return None


def _timestamps(container: av.container.InputContainer, stream: av.video.stream.VideoStream,
                path: Path) -> tuple[np.ndarray, bool]:
    """Frame timestamps (stream time base) and whether they cover the whole stream.

    From the MP4 sample table when there is one; otherwise by demuxing (not decoding) up to
    ``_MAX_SCANNED_PACKETS`` packets, which also reveals a cut file whose header states a longer
    length (a truncated Matroska file still carries its full Duration).
    """
    entries = stream.index_entries
    if entries and len(entries) == stream.frames:
        return np.sort(np.array([e.timestamp for e in entries], dtype=np.int64)), True
    stamps: list[int] = []
    end = 0.0  # end time of the last packet of any stream
    complete = True
    with media_errors(path, "reading packets"):
        for packet in container.demux():
            if packet.pts is not None and packet.time_base is not None:
                end = max(end, float((packet.pts + (packet.duration or 0)) * packet.time_base))
                if packet.stream.index == stream.index:
                    stamps.append(packet.pts)
            if len(stamps) >= _MAX_SCANNED_PACKETS:
                complete = False
                break
    container.seek(0)
    if complete:
        check_complete(path, "data", end, stated_end(container))
    return np.sort(np.array(stamps, dtype=np.int64)), complete


def is_variable_rate(timestamps: np.ndarray) -> bool:
    """Whether the intervals between sorted frame timestamps vary beyond timestamp rounding."""
    intervals = np.diff(timestamps)
    if intervals.size < 2:
        return False
    median = float(np.median(intervals))
    return median > 0 and float(np.max(np.abs(intervals - median))) > _VFR_TOLERANCE * median


def _first_frame_rotation(container: av.container.InputContainer, stream, path: Path) -> int | None:
    """Rotation of the first decodable frame, or None if the stream holds no frame."""
    with media_errors(path, "decoding the first video frame"):
        for frame in container.decode(stream):
            return int(round(frame.rotation / 90.0)) % 4 * 90
    return None


def _video_info(container: av.container.InputContainer, path: Path) -> VideoInfo:
    stream = container.streams.video[0]
    time_base = stream.time_base or Fraction(1, 90000)
    timestamps, complete = _timestamps(container, stream, path)
    rotation = _first_frame_rotation(container, stream, path)
    container.seek(0)
    start = float((stream.start_time or 0) * time_base)
    if stream.duration:
        duration = float(stream.duration * time_base)
    elif complete and timestamps.size:  # e.g. Matroska: no stream duration, but every timestamp seen
        last_interval = np.median(np.diff(timestamps)) if timestamps.size > 1 else 0
        duration = float((int(timestamps[-1] - timestamps[0]) + int(last_interval)) * time_base)
    elif container.duration:
        duration = max(0.0, container.duration / av.time_base - start)
    else:
        duration = 0.0
    rate = _frame_rate(stream)
    if stream.frames > 0:
        frame_count = int(stream.frames)
    elif complete:
        frame_count = int(timestamps.size)
    else:
        frame_count = round(duration * float(rate)) if rate else 0
    if rotation is None:
        frame_count = 0
    if rate is None:
        rate = Fraction(frame_count) / Fraction(duration) if duration > 0 and frame_count else Fraction(25)
    sar = stream.sample_aspect_ratio
    return VideoInfo(
        codec=stream.codec_context.name,
        width=int(stream.codec_context.width),
        height=int(stream.codec_context.height),
        fps=float(rate),
        frame_count=frame_count,
        variable_frame_rate=is_variable_rate(timestamps),
        rotation=rotation or 0,
        pixel_aspect=Fraction(sar) if sar and sar > 0 else Fraction(1),
        start_time=start,
        duration=duration,
        hdr=hdr_kind(stream.codec_context.color_trc, stream.codec_context.color_primaries),
    )
