"""Streaming video reader: upright, square-pixel, constant-frame-rate BGR frames from any video.

Frames come out at a constant rate whatever the input (variable-rate phone footage included), so
downstream stages can treat frame ``i`` as time ``start + i / fps``. The time of a frame is on
the file's timeline, whose zero is the container's start (the earliest stream), the same zero
:func:`rewrite.media.load_audio` uses: frame ``i`` and audio sample ``round((start + i / fps) * sr)``
are simultaneous.

Rate conversion follows FFmpeg's ``fps`` filter (rounding to the nearest output tick): output tick
``i`` shows the latest source frame whose time is before ``tick_i + 0.5 / fps``; source frames are
dropped or repeated as needed, and ticks before the first source frame repeat it. Only the frames
shown are converted to BGR, so dropping is cheap. Memory is bounded whatever the length: the frame
being shown plus at most ``_DECODE_AHEAD`` decoded frames queued by the decoding thread.
"""

from __future__ import annotations

import itertools
import math
import queue
import threading
from collections.abc import Callable, Iterator
from fractions import Fraction
from pathlib import Path

import av
import cv2
import numpy as np
from av.video.reformatter import VideoReformatter

from rewrite.errors import CorruptMediaError, EmptyMediaError, NoVideoStreamError, UserError
from rewrite.media._container import PathLike, check_complete, media_errors, open_input
from rewrite.media.hdr import ToneMapper
from rewrite.media.probe import MediaInfo, probe_container, square_pixel_size

_ROTATE = {90: cv2.ROTATE_90_COUNTERCLOCKWISE, 180: cv2.ROTATE_180, 270: cv2.ROTATE_90_CLOCKWISE}
# Decoded frames the background decoder may run ahead of the consumer (memory: this many
# decoded YUV frames, ~1.4 MB each at 1280x720).
_DECODE_AHEAD = 8
# FFmpeg's AVCOL_SPC_* matrices that it converts as BT.601 (unspecified, BT470BG, SMPTE170M), AVCOL_RANGE_JPEG
_BT601_MATRICES = frozenset({2, 5, 6})
_FULL_RANGE = 2
# A file declaring fewer frames per second than this has a damaged header (no camera records it).
_MIN_FILE_FPS = 0.5


def exact_rate(fps: float | Fraction) -> Fraction:
    """An exact frame rate for ``fps``: NTSC-style rates such as 29.97 become ``30000/1001``.

    Users type 29.97 or 23.976 meaning the NTSC rates ``n * 1000 / 1001``; using the decimal
    literally would drift from such footage by one frame every ~16 minutes.
    """
    rate = Fraction(fps).limit_denominator(1_000_000)
    if rate <= 0:
        raise UserError(f"frame rate must be positive, got {fps}; pass e.g. 25 or 29.97")
    ntsc = Fraction(round(rate * Fraction(1001, 1000)) * 1000, 1001)
    if rate.denominator != 1 and abs(rate - ntsc) < Fraction(1, 200):
        return ntsc
    rate = rate.limit_denominator(1001)
    if rate <= 0:
        raise UserError(f"frame rate {fps} is too low (below 1/1001 frames per second); pass e.g. 25 or 29.97")
    return rate


def opencv_yuv(matrix: int, colour_range: int) -> bool:
    """Whether YUV of FFmpeg's colour ``matrix`` (AVCOL_SPC_*) and ``colour_range`` (AVCOL_RANGE_*) is
    what OpenCV's I420 conversions read and write: BT.601 at video range."""
    return matrix in _BT601_MATRICES and colour_range != _FULL_RANGE


class VideoReader:
    """Iterate the frames of a video as ``(H, W, 3)`` uint8 arrays, BGR (OpenCV's order).

    Parameters
    ----------
    path : str or os.PathLike
        The video file.
    start : float
        Seconds from the beginning of the file to start at. Accurate to the frame (decoding
        starts at the keyframe before and discards up to ``start``), not keyframe-rounded.
    fps : float, optional
        Output frame rate; default the stream's average rate. Source frames are repeated or
        dropped to keep this rate constant (variable-rate input becomes constant-rate).
    rgb : bool
        Yield RGB instead of BGR (same cost: the colour conversion writes either order).
    square_pixels : bool
        Rescale the width of non-square-pixel (anamorphic) video to square pixels, as a player
        would show it; with ``False`` the stored pixels are returned and ``info.video.pixel_aspect``
        says how to interpret them.
    threads : int
        Decoder threads; 0 lets FFmpeg choose (one per core, frame and slice threading).

    Attributes
    ----------
    info : MediaInfo
        :func:`probe` of the file.
    fps : float
        Output frame rate (``rate`` is the same as an exact :class:`~fractions.Fraction`).
    width, height : int
        Output frame size, after rotation and pixel-aspect correction.
    frame_count : int
        Exactly the number of frames the iteration yields: from ``start`` to the end of the video
        stream at ``fps`` (so consumers can preallocate).

    Raises
    ------
    MediaNotFoundError, NotMediaError, CorruptMediaError, EmptyMediaError, NoVideoStreamError
        For unusable files (when opening, or ``CorruptMediaError`` while iterating damaged data).
    UserError
        For a negative or past-the-end ``start`` or a non-positive ``fps``.

    Examples
    --------
    >>> with VideoReader("talk.mp4", start=1.5) as reader:     # doctest: +SKIP
    ...     for index, frame in enumerate(reader):
    ...         t = reader.time_of(index)
    """

    def __init__(self, path: PathLike, *, start: float = 0.0, fps: float | None = None, rgb: bool = False,
                 square_pixels: bool = True, threads: int = 0) -> None:
        self.path = Path(path)
        self._container = open_input(path)
        try:
            for stream in self._container.streams.video[:1]:  # before probing opens the decoder
                stream.thread_type = "AUTO"
                stream.codec_context.thread_count = threads
            self.info: MediaInfo = probe_container(self._container, self.path)
            self._setup(start, fps, rgb, square_pixels)
        except BaseException:
            self._container.close()
            raise

    def _setup(self, start: float, fps: float | None, rgb: bool, square_pixels: bool) -> None:
        video = self.info.video
        if video is None:
            raise NoVideoStreamError(f"{self.path}: has no video stream (it is audio only); "
                                     "give a video of the person talking")
        if video.frame_count == 0:
            raise EmptyMediaError(f"{self.path}: the video stream holds no frames; re-export the video")
        if fps is None and not video.fps >= _MIN_FILE_FPS:
            raise CorruptMediaError(f"{self.path}: the video declares {video.fps:g} frames per second; its header is "
                                    "damaged; re-export the video")
        self._stream = self._container.streams.video[0]
        self.rate = exact_rate(fps if fps is not None else video.fps)
        self.fps = float(self.rate)
        self.start = Fraction(start).limit_denominator(1_000_000)
        self._origin = Fraction(self._container.start_time or 0, av.time_base)
        end = Fraction(video.start_time + video.duration).limit_denominator(1_000_000) - self._origin
        if start < 0:
            raise UserError(f"start must be >= 0 seconds, got {start}")
        if self.start >= end:
            raise UserError(f"start {float(start):.3f} s is at or past the end of the video "
                            f"({float(end):.3f} s) in {self.path}; give an earlier start")
        self._end = end
        self.frame_count = max(1, round((end - self.start) * self.rate))
        self._format = "rgb24" if rgb else "bgr24"
        sar = video.pixel_aspect if square_pixels else Fraction(1)
        self._decoded_size = square_pixel_size(video.width, video.height, sar)
        self._rotate = _ROTATE.get(video.rotation)
        width, height = self._decoded_size
        self.width, self.height = (height, width) if video.rotation in (90, 270) else (width, height)
        self._reformatter = VideoReformatter()
        # HDR frames are tone-mapped by the ffmpeg binary; everything else converts in swscale
        self._tone_mapper = ToneMapper(self.path) if video.hdr else None
        self._decoder: _Prefetch | None = None
        self._started = False

    def time_of(self, index: int) -> float:
        """Time in seconds (file timeline) of output frame ``index``."""
        return float(self.start + index / self.rate)

    def __iter__(self) -> Iterator[np.ndarray]:
        if self._started:
            raise RuntimeError("a VideoReader iterates once; open a new one to read again")
        self._started = True
        return self._frames(self._convert)

    def decoded(self) -> Iterator[av.VideoFrame]:
        """The same frames as iterating, still in the decoder's YUV (repeats are the same object).

        For callers that re-encode most frames unchanged (insert mode): they skip two colour
        conversions and their rounding, and convert only the frames they edit with :meth:`image`.
        Valid only when :attr:`stored_geometry` (no rotation or pixel-aspect rescaling to apply).
        """
        if self._started:
            raise RuntimeError("a VideoReader iterates once; open a new one to read again")
        self._started = True
        return self._frames(None)

    @property
    def stored_geometry(self) -> bool:
        """True when the output frames are the stored pixels (upright, square pixels, SDR: no tone mapping)."""
        return (self._rotate is None and self._tone_mapper is None
                and self._decoded_size == (self.info.video.width, self.info.video.height))

    @property
    def plain_yuv420p(self) -> bool:
        """True when :meth:`decoded` frames are yuv420p, BT.601 matrix, video range, at the output
        geometry: the YUV that OpenCV's I420 conversions read and :class:`~rewrite.media.VideoWriter`
        writes by default, so a caller can edit them in YUV and encode them as they are."""
        context = self._stream.codec_context
        return (self.stored_geometry and context.pix_fmt == "yuv420p"
                and opencv_yuv(context.colorspace, context.color_range))

    def image(self, frame: av.VideoFrame) -> np.ndarray:
        """A frame of :meth:`decoded` as the contiguous BGR/RGB array iterating would give."""
        return self._convert(frame)

    def __len__(self) -> int:
        return self.frame_count

    def __enter__(self) -> VideoReader:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def close(self) -> None:
        """Stop the background decoder and release the file (also done by ``with``)."""
        if self._decoder is not None:
            self._decoder.stop()
        self._container.close()

    def _timed_frames(self) -> Iterator[tuple[Fraction, av.VideoFrame]]:
        """Decoded frames with their time on the file timeline, from the keyframe before ``start``."""
        stream = self._stream
        time_base = stream.time_base
        with media_errors(self.path, "seeking"):
            if self.start > 0:
                target = int((self.start + self._origin) / time_base)
                self._container.seek(target, stream=stream, backward=True, any_frame=False)
            else:
                self._container.seek(0)
        last: Fraction | None = None
        step = 1 / self.rate
        with media_errors(self.path, "decoding video"):
            for frame in self._container.decode(stream):
                pts = frame.pts
                if pts is None:
                    time = last + step if last is not None else self.start
                else:
                    time = pts * time_base - self._origin
                last = time
                yield time, frame

    def _convert(self, frame: av.VideoFrame) -> np.ndarray:
        """YUV frame -> contiguous BGR/RGB array: one swscale pass (colour, range, pixel aspect), then rotation.

        The frame's own colour matrix and range tags are honoured (untagged means BT.601 video
        range, FFmpeg's default), so full-range phone video is not crushed.
        """
        width, height = self._decoded_size
        with media_errors(self.path, "converting a decoded frame"):
            converted = self._reformatter.reformat(frame, width=width, height=height, format=self._format,
                                                   src_color_range=frame.color_range, interpolation="AREA")
        image = converted.to_ndarray()
        if self._rotate is not None:
            return cv2.rotate(image, self._rotate)
        return np.ascontiguousarray(image)  # swscale pads rows to its SIMD alignment

    def _frames(self, convert: Callable[[av.VideoFrame], np.ndarray] | None) -> Iterator:
        # Demuxing and decoding run in a background thread (FFmpeg releases the GIL), so they
        # overlap with the colour conversion here and with whatever the consumer does per frame.
        # HDR frames come out of the background thread already tone-mapped (every decoded frame).
        timed = self._timed_frames()
        if self._tone_mapper is not None and convert is not None:
            timed = self._tone_mapper.map(timed)
        self._decoder = _Prefetch(timed, _DECODE_AHEAD)
        try:
            yield from self._constant_rate(self._decoder, convert)
        finally:
            self._decoder.stop()

    def _constant_rate(self, decoded: Iterator[tuple[Fraction, av.VideoFrame]],
                       convert: Callable[[av.VideoFrame], np.ndarray] | None) -> Iterator:
        index = 0
        held: av.VideoFrame | None = None
        held_until = self.start  # when the held frame stops being shown
        for time, frame in decoded:
            if held is not None:
                # ticks before this frame takes over show the held frame
                shown = min(self.frame_count, self._ticks_before(time)) - index
                yield from self._repeat(held, shown, convert)
                index += max(0, shown)
                if index >= self.frame_count:
                    return
            held = frame
            held_until = time + _frame_duration(frame, 1 / self.rate)
        if held is None:
            raise CorruptMediaError(f"{self.path}: no video frame could be decoded after {float(self.start):.3f} s; "
                                    "the file is damaged; re-export it")
        check_complete(self.path, "video", float(held_until), float(self._end))
        # the last frame is shown until the stated end, so exactly ``frame_count`` frames come out
        yield from self._repeat(held, self.frame_count - index, convert)

    def _ticks_before(self, time: Fraction) -> int:
        """Number of output ticks a source frame starting at ``time`` comes too late for.

        Tick ``i`` (at ``start + i / fps``) shows a frame only if the frame starts before
        ``tick_i + 0.5 / fps`` (FFmpeg's fps filter rounding to the nearest tick).
        """
        return max(0, math.floor((time - self.start) * self.rate - Fraction(1, 2)) + 1)

    def _repeat(self, frame: av.VideoFrame, times: int,
                convert: Callable[[av.VideoFrame], np.ndarray] | None) -> Iterator:
        """Yield the converted frame ``times`` times; repeats are copies, so callers may edit them
        (without ``convert``, the decoded frame itself)."""
        if times <= 0:
            return
        if convert is None:
            yield from itertools.repeat(frame, times)
            return
        image = convert(frame)
        for _ in range(times - 1):
            yield image.copy()
        yield image


class _Failure:
    def __init__(self, error: BaseException) -> None:
        self.error = error


_DONE = object()


class _Prefetch:
    """Run an iterator in a background thread, at most ``depth`` items ahead of its consumer.

    Errors raised by the iterator are re-raised in the consuming thread; :meth:`stop` ends the
    thread early (the consumer stopped reading) without leaving it blocked on a full queue.
    """

    def __init__(self, source: Iterator, depth: int) -> None:
        self._queue: queue.Queue = queue.Queue(maxsize=depth)
        self._stopping = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(source,), name="media-decode", daemon=True)
        self._thread.start()

    def _run(self, source: Iterator) -> None:
        try:
            for item in source:
                if not self._put(item):
                    return
            self._put(_DONE)
        except BaseException as error:  # noqa: BLE001 - handed to the consumer, which re-raises it
            self._put(_Failure(error))
        finally:
            close = getattr(source, "close", None)
            if close is not None:
                close()

    def _put(self, item: object) -> bool:
        while not self._stopping.is_set():
            try:
                self._queue.put(item, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False

    def __iter__(self) -> Iterator:
        while True:
            item = self._queue.get()
            if item is _DONE:
                return
            if isinstance(item, _Failure):
                raise item.error
            yield item

    def stop(self) -> None:
        self._stopping.set()
        self._thread.join()


def _frame_duration(frame: av.VideoFrame, default: Fraction) -> Fraction:
    """How long a decoded frame is shown (its own duration field when the container set one)."""
    if frame.duration and frame.time_base:
        return frame.duration * frame.time_base
    return default
