"""Streaming video writer: H.264 yuv420p MP4 with an optional AAC track, in sync, written atomically.

Audio is encoded alongside the video (after each frame, the audio up to that frame's end), so the
file is properly interleaved and memory stays bounded whatever the length. Sample 0 of the audio
is heard when frame 0 is shown; the AAC encoder's priming delay is recorded in the MP4 edit list,
which FFmpeg-based players and browsers honour.

The file is written to a temporary name beside ``path`` and renamed on a successful
:meth:`VideoWriter.close`; an exception inside ``with`` leaves any existing ``path`` untouched.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from collections.abc import Iterator
from fractions import Fraction
from pathlib import Path

import av
import cv2
import numpy as np
import soxr

from rewrite.errors import NoAudioStreamError, UserError
from rewrite.media._container import PathLike
from rewrite.media.audio import decoded_audio
from rewrite.media.probe import probe
from rewrite.media.reader import exact_rate, opencv_yuv

DEFAULT_PRESET = "veryfast"
DEFAULT_CRF = 18
TEXTURE_X264_PARAMS = "deadzone-inter=3:deadzone-intra=3"
"""x264 options that keep fine texture (grain, skin, lip lines): a smaller quantisation deadzone
(x264's defaults 21 / 11), so the small high-frequency coefficients of such detail are coded
instead of zeroed. The veryfast preset quantises with the deadzone (no trellis), which alone made
re-encoded grained HD mouths lose a third of their detail. 3 / 3 against the defaults: 15 % (a
720p dub) to 40 % (a 360x288 mouth store) more bytes, no measurable CPU (6 / 6 kept 0.92 of the detail re-encoding grained 720p footage at
CRF 14, 3 / 3 0.97 for 3 % more bytes: docs/decisions/2026-12-17-hd-detail-round2.md)."""
# Sample rates the AAC encoder accepts; anything else is resampled to 48 kHz.
_AAC_RATES = frozenset({96000, 88200, 64000, 48000, 44100, 32000, 24000, 22050, 16000, 12000, 11025, 8000})
_AAC_BITRATE_PER_CHANNEL = 96_000
_CONTAINERS = {".mp4": "mp4", ".m4v": "mp4", ".mov": "mov"}
X264_PRESETS = ("ultrafast", "superfast", "veryfast", "faster", "fast", "medium", "slow", "slower", "veryslow")
# FFmpeg's AVCOL_* tags for what write() produces: BT.601 matrix (OpenCV's YUV conversion), BT.709
# primaries and transfer (the RGB of ordinary footage and screens), video range.
_MATRIX_BT601 = 6  # AVCOL_SPC_SMPTE170M
_BT709 = 1  # AVCOL_PRI_BT709, AVCOL_TRC_BT709
_VIDEO_RANGE = 1  # AVCOL_RANGE_MPEG


@dataclass(frozen=True)
class ColourTags:
    """FFmpeg's AVCOL_* colour description of a video stream (matrix, primaries, transfer, range)."""

    matrix: int
    primaries: int
    transfer: int
    range: int

    @classmethod
    def of(cls, context: av.video.codeccontext.VideoCodecContext) -> ColourTags:
        return cls(context.colorspace, context.color_primaries, context.color_trc, context.color_range)

AudioInput = PathLike | tuple[np.ndarray, int]


class VideoWriter:
    """Write BGR uint8 frames to an H.264 MP4, optionally with an AAC audio track.

    Parameters
    ----------
    path : str or os.PathLike
        Output file (``.mp4``, ``.m4v`` or ``.mov``); parent directories are created.
    fps : float or Fraction
        Frame rate; 29.97-style values mean the exact NTSC rates (``30000/1001``).
    width, height : int
        Size of the frames passed to :meth:`write`. H.264 4:2:0 needs even sizes, so an odd
        width or height is padded by one pixel, repeating the last column/row (``.width`` and
        ``.height`` are the encoded, even size).
    audio : path or (array, rate), optional
        Audio track: any media file with audio, or samples as float32 in [-1, 1] of shape ``(n,)``
        (mono) or ``(n, 2)``, with their sample rate (integer PCM is scaled to [-1, 1]). Encoded as AAC;
        it starts with frame 0.
    crf : int
        x264 constant rate factor (lower is better quality, larger file; 18 is visually lossless
        for talking-head footage).
    preset : str
        x264 speed preset; ``veryfast`` encodes 720p well above real time on two cores.
    rgb : bool
        Frames are RGB instead of BGR.
    faststart : bool
        Put the MP4 index first so the file plays while it downloads.
    keyframe_interval : int, optional
        Largest number of frames between keyframes (x264's default, 250, when not given); short
        intervals make random access cheap (the subject's mouth store).
    x264_params : str
        Further x264 options, ``key=value`` pairs joined by ``:`` as for ``x264 --x264-params``
        (e.g. ``deadzone-inter=6:deadzone-intra=6``: the settings that keep fine texture).
    colour : ColourTags, optional
        The colour description of a source whose decoded frames are passed on with
        :meth:`write_decoded` (insert mode): the stream carries the source's tags, and BGR frames
        given to :meth:`write` are converted with the source's matrix and range, so both kinds of
        frame look the same. By default: BT.601 matrix, BT.709 primaries, video range.

    Raises
    ------
    UserError
        Bad size, rate or output extension.
    MediaNotFoundError, NotMediaError, CorruptMediaError, NoAudioStreamError
        When the ``audio`` file cannot be used (checked before any frame is written).
    """

    def __init__(self, path: PathLike, fps: float | Fraction, width: int, height: int, *,
                 audio: AudioInput | None = None, crf: int = DEFAULT_CRF, preset: str = DEFAULT_PRESET,
                 rgb: bool = False, faststart: bool = True, keyframe_interval: int | None = None,
                 colour: ColourTags | None = None, x264_params: str = "") -> None:
        self.path = Path(path)
        container_format = _CONTAINERS.get(self.path.suffix.lower())
        if container_format is None:
            raise UserError(f"{self.path}: output video must be an .mp4 (or .m4v/.mov) file")
        if width <= 0 or height <= 0:
            raise UserError(f"video size must be positive, got {width}x{height}")
        if preset not in X264_PRESETS:
            raise UserError(f"unknown x264 preset {preset!r}; use one of {', '.join(X264_PRESETS)}")
        if not 0 <= crf <= 51:
            raise UserError(f"crf must be between 0 (lossless) and 51, got {crf}; 18-23 is usual")
        self.rate = exact_rate(fps)
        self.fps = float(self.rate)
        self.frame_width, self.frame_height = int(width), int(height)
        self.width, self.height = self.frame_width + self.frame_width % 2, self.frame_height + self.frame_height % 2
        self._to_yuv = cv2.COLOR_RGB2YUV_I420 if rgb else cv2.COLOR_BGR2YUV_I420
        self._rgb = rgb
        self.colour = colour or ColourTags(_MATRIX_BT601, _BT709, _BT709, _VIDEO_RANGE)
        # OpenCV converts with BT.601 at video range only; other sources go through swscale
        self._opencv_yuv = opencv_yuv(self.colour.matrix, self.colour.range)
        self.frames_written = 0
        self._audio = _audio_blocks(audio) if audio is not None else None
        self._audio_pending = next(self._audio, None) if self._audio is not None else None
        self._partial = self.path.with_name(f".{self.path.name}.{os.getpid()}.partial")
        options = {"movflags": "+faststart"} if faststart else {}
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._container = av.open(str(self._partial), mode="w", format=container_format, options=options)
        except (OSError, av.error.FFmpegError) as error:
            raise UserError(f"{self.path}: cannot write here ({getattr(error, 'strerror', None) or error}); "
                            "choose another output path") from error
        try:
            self._video = self._add_video_stream(crf, preset, keyframe_interval, x264_params)
            self._audio_stream = self._add_audio_stream() if self._audio_pending is not None else None
        except BaseException:
            self._abort()
            raise
        self._audio_written = 0  # samples encoded so far
        self._closed = False

    def _add_video_stream(self, crf: int, preset: str, keyframe_interval: int | None,
                          x264_params: str) -> av.video.stream.VideoStream:
        """libx264 at the given CRF/preset, with colour tags saying how :meth:`write` converted.

        Tagging matters: untagged video is shown with the BT.601 matrix by some players and
        BT.709 by others (browsers, for HD), which shifts skin tones; tagged, all agree.
        """
        stream = self._container.add_stream("libx264", rate=self.rate)
        stream.width, stream.height = self.width, self.height
        stream.pix_fmt = "yuv420p"
        context = stream.codec_context
        context.colorspace, context.color_range = self.colour.matrix, self.colour.range
        context.color_primaries, context.color_trc = self.colour.primaries, self.colour.transfer
        context.options = {"crf": str(crf), "preset": preset, **({"x264-params": x264_params} if x264_params else {})}
        if keyframe_interval is not None:
            context.gop_size = int(keyframe_interval)
        # PyAV's default is slice threading, which x264 runs ~1.8x slower than the frame
        # threading the ffmpeg CLI uses (bench.media); AUTO lets x264 thread by frames
        context.thread_type = "AUTO"
        return stream

    def _add_audio_stream(self) -> av.audio.stream.AudioStream:
        rate, block = self._audio_pending
        layout = "mono" if block.shape[0] == 1 else "stereo"
        stream = self._container.add_stream("aac", rate=rate, layout=layout)
        stream.bit_rate = _AAC_BITRATE_PER_CHANNEL * block.shape[0]
        return stream

    def write(self, frame: np.ndarray) -> None:
        """Encode one ``(height, width, 3)`` uint8 frame (BGR unless ``rgb=True``)."""
        if frame.shape != (self.frame_height, self.frame_width, 3) or frame.dtype != np.uint8:
            raise ValueError(f"expected a ({self.frame_height}, {self.frame_width}, 3) uint8 frame, "
                             f"got {frame.shape} {frame.dtype}")
        if (self.width, self.height) != (self.frame_width, self.frame_height):
            frame = cv2.copyMakeBorder(frame, 0, self.height - self.frame_height, 0,
                                       self.width - self.frame_width, cv2.BORDER_REPLICATE)
        if self._opencv_yuv:
            # OpenCV's BGR->I420 (BT.601, 2x2 chroma averaging) is twice as fast as swscale's and
            # round-trips with less error (measured on GRID frames: 1.2 vs 2.0 mean abs difference)
            video_frame = av.VideoFrame.from_ndarray(cv2.cvtColor(frame, self._to_yuv), format="yuv420p")
        else:
            video_frame = av.VideoFrame.from_ndarray(frame, format="rgb24" if self._rgb else "bgr24").reformat(
                format="yuv420p", dst_colorspace=self.colour.matrix, dst_color_range=self.colour.range)
        self._encode(video_frame)

    def write_decoded(self, frame: av.VideoFrame) -> None:
        """Encode a decoded frame of the source described by ``colour`` as it is (no trip through BGR).

        It must have the writer's (even) size; another pixel format is converted to yuv420p.
        """
        if (frame.width, frame.height) != (self.width, self.height):
            raise ValueError(f"expected a {self.width}x{self.height} frame, got {frame.width}x{frame.height}")
        if frame.format.name != "yuv420p":
            frame = frame.reformat(format="yuv420p")
        frame.pict_type = 0  # the source's frame types would force x264's (libx264 honours them)
        self._encode(frame)

    def _encode(self, video_frame: av.VideoFrame) -> None:
        video_frame.colorspace, video_frame.color_range = self.colour.matrix, self.colour.range
        video_frame.pts = self.frames_written
        video_frame.time_base = 1 / self.rate  # the encoder's (PyAV rebases pts from a decoded frame's own)
        self._container.mux(self._video.encode(video_frame))
        self.frames_written += 1
        self._write_audio_until(self.frames_written / self.rate)

    def _write_audio_until(self, seconds: Fraction | None) -> None:
        """Encode pending audio up to ``seconds`` after frame 0 (all of it when None)."""
        if self._audio_stream is None:
            return
        rate = self._audio_stream.rate
        limit = None if seconds is None else int(seconds * rate)
        while self._audio_pending is not None and (limit is None or self._audio_written < limit):
            _, block = self._audio_pending
            take = block.shape[1] if limit is None else min(block.shape[1], limit - self._audio_written)
            frame = av.AudioFrame.from_ndarray(np.ascontiguousarray(block[:, :take]), format="fltp",
                                               layout=self._audio_stream.layout.name)
            frame.sample_rate = rate
            frame.pts = self._audio_written
            self._container.mux(self._audio_stream.encode(frame))
            self._audio_written += take
            if take < block.shape[1]:
                self._audio_pending = (rate, block[:, take:])
            else:
                self._audio_pending = next(self._audio, None)

    def close(self) -> None:
        """Flush the encoders, finish the file and move it to ``path``."""
        if self._closed:
            return
        self._closed = True
        try:
            if self.frames_written == 0:
                raise UserError(f"{self.path}: no frames were written; nothing to save")
            self._container.mux(self._video.encode(None))
            if self._audio_stream is not None:
                self._write_audio_until(None)
                self._container.mux(self._audio_stream.encode(None))
            self._container.close()
        except BaseException:
            self._abort()
            raise
        os.replace(self._partial, self.path)

    def _abort(self) -> None:
        """Drop the partial file; an existing file at ``path`` is left as it was."""
        self._closed = True
        try:
            self._container.close()
        except av.error.FFmpegError:
            pass
        self._partial.unlink(missing_ok=True)

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *rest: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self._abort()


def _audio_blocks(audio: AudioInput) -> Iterator[tuple[int, np.ndarray]]:
    """The audio to mux as ``(rate, float32 (channels, n))`` blocks at an AAC-compatible rate."""
    if isinstance(audio, tuple):
        samples, rate = audio
        return _array_blocks(np.asarray(samples), int(rate))
    info = probe(audio)
    if not info.audio:
        raise NoAudioStreamError(f"{audio}: has no audio track to put in the video; give a file with sound")
    source = info.audio[0]
    rate = source.sample_rate if source.sample_rate in _AAC_RATES else 48000
    return decoded_audio(audio, rate=rate, layout="mono" if source.channels == 1 else "stereo")


def _array_blocks(samples: np.ndarray, rate: int, block: int = 1 << 16) -> Iterator[tuple[int, np.ndarray]]:
    """Validate an ``(n,)`` / ``(n, channels)`` sample array and cut it into planar float32 blocks."""
    if samples.ndim == 1:
        samples = samples[:, None]
    if samples.ndim != 2 or samples.shape[1] not in (1, 2) or samples.shape[0] == 0:
        raise UserError(f"audio must be a non-empty (n,) or (n, 2) array, got shape {samples.shape}")
    if rate <= 0:
        raise UserError(f"audio sample rate must be positive, got {rate}")
    if np.issubdtype(samples.dtype, np.integer):  # PCM as read from a WAV file: scale to [-1, 1]
        samples = samples / float(np.iinfo(samples.dtype).max)
    planar = np.ascontiguousarray(samples.T, dtype=np.float32)
    if rate not in _AAC_RATES:
        planar = np.stack([_resample(channel, rate, 48000) for channel in planar])
        rate = 48000
    return ((rate, planar[:, i:i + block]) for i in range(0, planar.shape[1], block))


def _resample(channel: np.ndarray, rate: int, target: int) -> np.ndarray:
    return soxr.resample(channel, rate, target, quality="HQ").astype(np.float32)
