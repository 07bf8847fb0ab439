"""HDR and wide-gamut footage to SDR BT.709 frames, through the ffmpeg binary imageio-ffmpeg ships.

Phones record HDR by default (an iPhone: HEVC 10-bit, BT.2020 primaries, HLG; others PQ). PyAV's
swscale converts only the YUV matrix, not the transfer curve or the primaries, so such frames come
out grey and washed out (docs/media.md, "HDR footage", measures it). PyAV's FFmpeg has no zscale
(libzimg); the imageio-ffmpeg binary has, so :class:`ToneMapper` keeps one ``ffmpeg`` process per
reader that takes the decoded frames PyAV shows (raw, on its stdin) and returns them tone-mapped
(raw BGR/RGB, on its stdout): PyAV still demuxes, seeks and times every frame, so frame count and
timestamps are those of any other video, and one frame is in flight at a time (bounded memory).

The chain follows ITU-R BT.2408: HDR reference white (203 cd/m^2) becomes SDR white, highlights
up to a 1000 cd/m^2 peak are compressed with the Mobius curve, which leaves everything below half
of SDR white's linear light (faces, mouths) unchanged.
"""

from __future__ import annotations

import itertools
import queue
import subprocess
import tempfile
import threading
from collections.abc import Iterator
from fractions import Fraction
from pathlib import Path
from typing import BinaryIO

import av
import numpy as np

from rewrite.errors import UserError

# FFmpeg's AVCOL_TRC_* / AVCOL_PRI_* / AVCOL_SPC_* codes, with the names ffmpeg's filters take.
_TRC_PQ, _TRC_HLG = 16, 18
_PRIMARIES_BT2020 = 9
_HDR_TRANSFERS = {_TRC_PQ: "PQ", _TRC_HLG: "HLG"}
_TRANSFER_NAMES = {1: "bt709", 6: "smpte170m", 14: "bt2020-10", 15: "bt2020-12", _TRC_PQ: "smpte2084",
                   _TRC_HLG: "arib-std-b67"}
_PRIMARY_NAMES = {1: "bt709", 6: "smpte170m", _PRIMARIES_BT2020: "bt2020", 11: "smpte431", 12: "smpte432"}
_MATRIX_NAMES = {1: "bt709", 5: "bt470bg", 6: "smpte170m", 9: "bt2020nc", 10: "bt2020c"}
# cd/m^2 of HDR reference white (BT.2408), which becomes SDR white, and of the peak compressed into it.
_REFERENCE_WHITE = 203
_PEAK = 1000
# The Mobius curve is linear below this linear-light level (SDR white = 1).
_MOBIUS_KNEE = 0.5


def hdr_kind(transfer: int, primaries: int) -> str | None:
    """``"HLG"``, ``"PQ"`` or ``"BT.2020"`` (wide gamut, SDR curve) for footage swscale cannot show right, else None."""
    if transfer in _HDR_TRANSFERS:
        return _HDR_TRANSFERS[transfer]
    return "BT.2020" if primaries == _PRIMARIES_BT2020 else None


def hdr_warning(kind: str) -> str:
    """What a report says about footage of ``kind`` (see :func:`hdr_kind`)."""
    if kind == "BT.2020":
        return "wide-gamut (BT.2020) footage converted to SDR BT.709 with the ffmpeg binary"
    return f"HDR ({kind}) footage tone-mapped to SDR BT.709 with the ffmpeg binary"


def filter_chain(frame: av.VideoFrame) -> str:
    """The ffmpeg filter chain taking ``frame``'s kind of picture to SDR BT.709 RGB.

    The frame's own tags say what it is (untagged matrix or primaries are taken as BT.2020).
    """
    transfer = _TRANSFER_NAMES.get(frame.color_trc, "bt709")
    tags = (f"setparams=color_trc={transfer}:color_primaries={_PRIMARY_NAMES.get(frame.color_primaries, 'bt2020')}"
            f":colorspace={_MATRIX_NAMES.get(frame.colorspace, 'bt2020nc')}"
            f":range={'pc' if frame.color_range == 2 else 'tv'}")
    linear = f"zscale=t=linear:npl={_REFERENCE_WHITE},format=gbrpf32le,zscale=p=bt709"
    tonemap = (f",tonemap=mobius:param={_MOBIUS_KNEE}:desat=0:peak={_PEAK / _REFERENCE_WHITE:.4f}"
               if frame.color_trc in _HDR_TRANSFERS else "")
    return f"{tags},{linear}{tonemap},zscale=t=bt709,format=gbrp"


class ToneMapper:
    """Tone-map decoded HDR frames to SDR BT.709 BGR frames of the same size.

    :meth:`map` turns PyAV's ``(time, frame)`` stream into the same stream of SDR ``bgr24``
    frames (with the source frames' timing fields), which the reader converts, rescales and
    rotates as it does any decoded frame. A thread writes the frames to ``ffmpeg`` while the
    images are read back in order (ffmpeg holds a frame until the next one arrives, so writing
    and reading cannot alternate in one thread).

    Raises
    ------
    UserError
        When the ffmpeg binary is missing or fails (its own message is quoted).
    """

    def __init__(self, path: Path) -> None:
        self.path = path

    def map(self, decoded: Iterator[tuple[Fraction, av.VideoFrame]]) -> Iterator[tuple[Fraction, av.VideoFrame]]:
        """The same frames at the same times, tone-mapped (a generator: closing it ends ffmpeg)."""
        first = next(decoded, None)
        if first is None:
            return
        with tempfile.TemporaryFile() as log:
            width, height = first[1].width, first[1].height
            process = self._start(first[1], log)
            times: queue.Queue = queue.Queue()
            feeder = _Feeder(itertools.chain([first], decoded), process.stdin, times)
            try:
                while (item := times.get()) is not _END:
                    time, source = item
                    image = np.empty((height, width, 3), np.uint8)
                    if process.stdout.readinto(memoryview(image).cast("B")) != image.nbytes:  # buffered: all or EOF
                        feeder.join()
                        raise self._failure(process, log)
                    yield time, _like(source, image)
                feeder.join()
                if feeder.broken or process.wait() != 0:  # ffmpeg ended before taking every frame
                    raise self._failure(process, log)
            finally:
                process.kill()  # first: a feeder blocked writing to it gets a broken pipe
                feeder.stop()
                process.wait()
                process.stdout.close()

    def _start(self, frame: av.VideoFrame, log: BinaryIO) -> subprocess.Popen:
        import imageio_ffmpeg  # the binary is located (and its absence reported) only for HDR input

        try:
            ffmpeg = imageio_ffmpeg.get_ffmpeg_exe()
        except RuntimeError as error:
            raise UserError(f"{self.path}: is HDR footage, which needs the ffmpeg binary of imageio-ffmpeg "
                            f"to tone-map it, and that binary is missing ({error}); reinstall imageio-ffmpeg "
                            "or convert the video to SDR BT.709 first") from None
        command = [ffmpeg, "-nostdin", "-v", "error", "-f", "rawvideo", "-pix_fmt", _pipe_format(frame),
                   "-video_size", f"{frame.width}x{frame.height}", "-i", "pipe:0",
                   "-vf", filter_chain(frame), "-fps_mode", "passthrough",
                   "-f", "rawvideo", "-pix_fmt", "bgr24", "pipe:1"]
        try:
            return subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log)
        except OSError as error:
            raise UserError(f"{self.path}: is HDR footage, which is tone-mapped to SDR by the ffmpeg binary, and "
                            f"that cannot be run ({error.strerror}); unset IMAGEIO_FFMPEG_EXE or reinstall "
                            "imageio-ffmpeg, or convert the video to SDR BT.709 first") from None

    def _failure(self, process: subprocess.Popen, log: BinaryIO) -> UserError:
        process.kill()
        process.wait()
        log.seek(0)
        said = log.read().decode(errors="replace").strip().splitlines()
        reason = said[-1] if said else f"it exited with code {process.returncode}"
        return UserError(f"{self.path}: tone-mapping this HDR footage to SDR with the ffmpeg binary failed "
                         f"({reason}); convert the video to SDR BT.709 first (e.g. export it as "
                         "'Most Compatible' / H.264 on the phone)")


_END = object()


class _Feeder:
    """A thread writing decoded frames to ffmpeg's stdin and ``(time, frame)`` to ``times`` (then ``_END``).

    It owns the decoding iterator (a generator runs in one thread only); an error decoding is kept
    and re-raised by :meth:`join`, so a damaged file reports the same error as the PyAV path.
    """

    def __init__(self, decoded: Iterator[tuple[Fraction, av.VideoFrame]], stdin: BinaryIO,
                 times: queue.Queue) -> None:
        self._stopping = threading.Event()
        self._error: BaseException | None = None
        self.broken = False  # ffmpeg stopped reading (it failed)
        self._thread = threading.Thread(target=self._run, args=(decoded, stdin, times), name="hdr-feed",
                                        daemon=True)
        self._thread.start()

    def _run(self, decoded: Iterator, stdin: BinaryIO, times: queue.Queue) -> None:
        try:
            for time, frame in decoded:
                if self._stopping.is_set():
                    break
                stdin.write(_raw_planes(frame))
                times.put((time, frame))
        except BrokenPipeError:
            self.broken = True  # the reader reports why
        except BaseException as error:  # noqa: BLE001 - re-raised in the consuming thread by join()
            self._error = error
        finally:
            close = getattr(decoded, "close", None)
            if close is not None:
                close()
            try:
                stdin.close()  # ffmpeg flushes its last frames and exits
            except BrokenPipeError:
                pass
            times.put(_END)

    def join(self) -> None:
        """Wait for the thread; raise the error decoding raised, if any."""
        self._thread.join()
        if self._error is not None:
            raise self._error

    def stop(self) -> None:
        self._stopping.set()
        self._thread.join()


def _like(source: av.VideoFrame, image: np.ndarray) -> av.VideoFrame:
    """``image`` as a full-range BGR frame with the timing of ``source``."""
    frame = av.VideoFrame.from_ndarray(image, format="bgr24")
    frame.pts, frame.time_base, frame.duration = source.pts, source.time_base, source.duration
    return frame


def _pipe_format(frame: av.VideoFrame) -> str:
    """The ``rawvideo`` pixel format frames go to ffmpeg in: 10-bit 4:2:0 (what phones record) as
    it is; any other layout as 16-bit 4:4:4, a lossless widening (swscale changes no colour between
    two YUV formats)."""
    even = frame.width % 2 == 0 and frame.height % 2 == 0
    return "yuv420p10le" if frame.format.name == "yuv420p10le" and even else "yuv444p16le"


def _raw_planes(frame: av.VideoFrame) -> bytes:
    """The frame's packed planes in :func:`_pipe_format`."""
    if _pipe_format(frame) == "yuv420p10le":
        return frame.to_ndarray().tobytes()  # Y, U, V planes one after another
    wide = frame.reformat(format="yuv444p16le").to_ndarray()  # (H, W, 3): interleaved
    return np.ascontiguousarray(np.moveaxis(wide, 2, 0)).tobytes()
