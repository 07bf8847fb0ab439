"""Media I/O (stage 0): probe files, stream video frames in and out, load audio for analysis.

Everything runs in-process on PyAV (FFmpeg's libraries; no system ffmpeg needed). Conventions
(see ``docs/media.md``): frames are BGR uint8 ``(H, W, 3)``, upright, square-pixel, at a constant
frame rate; video and audio share one timeline whose zero is the file's start, so frame ``i`` of
a :class:`VideoReader` and sample ``round(reader.time_of(i) * sr)`` of :func:`load_audio` are
simultaneous. Every unusable input raises a specific :class:`rewrite.errors.MediaError`.
"""

from rewrite.media.audio import load_audio
from rewrite.media.probe import AudioInfo, MediaInfo, VideoInfo, probe
from rewrite.media.reader import VideoReader
from rewrite.media.writer import VideoWriter

__all__ = ["AudioInfo", "MediaInfo", "VideoInfo", "VideoReader", "VideoWriter", "load_audio", "probe"]
