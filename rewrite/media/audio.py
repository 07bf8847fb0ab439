"""Audio decoding: mono float32 at an analysis rate (:func:`load_audio`) and the streaming decoder
the writer muxes from (:func:`decoded_audio`).

Samples are placed on the file's timeline, whose zero is the container's start, the same zero the
:class:`~rewrite.media.VideoReader` uses: if the audio track starts later than the video it is
preceded by silence, and encoder priming before time zero is dropped. So sample
``round(t * sr)`` is heard at the moment video frame time ``t`` is shown.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import soxr

from rewrite.errors import EmptyMediaError, NoAudioStreamError, UserError
from rewrite.media._container import PathLike, check_complete, media_errors, open_input, stated_end


def load_audio(path: PathLike, sr: int = 16000) -> np.ndarray:
    """Decode the audio of any media file to mono float32 at ``sr`` Hz.

    Channels are averaged; the rate is converted with soxr (high quality, the resampler librosa
    uses too), chunk by chunk, so only the output is held in memory.

    Parameters
    ----------
    path : str or os.PathLike
        An audio file (wav, mp3, m4a, flac, ogg, ...) or a video file with an audio track
        (its first audio stream is used).
    sr : int
        Output sample rate in Hz (16 kHz is what the phoneme models expect).

    Returns
    -------
    numpy.ndarray
        Shape ``(n,)``, float32, nominally in [-1, 1], sample 0 at the file's time zero.

    Raises
    ------
    MediaNotFoundError, NotMediaError, CorruptMediaError, EmptyMediaError, NoAudioStreamError
    """
    if sr <= 0:
        raise UserError(f"sample rate must be positive, got {sr}")
    resampler: soxr.ResampleStream | None = None
    chunks: list[np.ndarray] = []
    for rate, block in decoded_audio(path):
        mono = block.mean(axis=0, dtype=np.float32) if block.shape[0] > 1 else block[0]
        if resampler is None and rate != sr:
            resampler = soxr.ResampleStream(rate, sr, 1, dtype="float32", quality="HQ")
        chunks.append(resampler.resample_chunk(mono) if resampler is not None else mono)
    if resampler is not None:
        chunks.append(resampler.resample_chunk(np.zeros(0, np.float32), last=True))
    samples = np.concatenate(chunks) if chunks else np.zeros(0, np.float32)
    if samples.size == 0:
        raise EmptyMediaError(f"{path}: the audio track holds no samples; re-export the file with its audio")
    return samples


def decoded_audio(path: PathLike, *, rate: int | None = None, layout: str | None = None
                  ) -> Iterator[tuple[int, np.ndarray]]:
    """Decode the first audio stream of ``path`` in blocks, on the file's timeline.

    Parameters
    ----------
    path : str or os.PathLike
        Any media file with an audio stream.
    rate : int, optional
        Convert to this sample rate (libswresample); default the stream's own rate.
    layout : str, optional
        Convert to this channel layout (``"mono"``, ``"stereo"``); default the stream's own.

    Yields
    ------
    (int, numpy.ndarray)
        The sample rate and a float32 block of shape ``(channels, n)``. The first block starts
        at time zero of the file (leading silence added or leading samples dropped as needed).
    """
    path = Path(path)
    with open_input(path) as container:
        if not container.streams.audio:
            raise NoAudioStreamError(f"{path}: has no audio track; give a file with the speech audio "
                                     "(wav, mp3, m4a, flac, ogg, or a video with sound)")
        stream = container.streams.audio[0]
        origin = Fraction(container.start_time or 0, av.time_base)
        resampler = av.AudioResampler(format="fltp", layout=layout, rate=rate)
        out_rate = rate or stream.codec_context.sample_rate
        remaining = _samples_to_end(container, stream, origin, out_rate)
        skip: int | None = None  # samples to drop (> 0) or silence to insert (< 0) at the start
        produced = 0
        with media_errors(path, "decoding audio"):
            for frame in itertools.chain(container.decode(stream), [None]):  # None flushes the resampler
                if skip is None and frame is not None:
                    start = (frame.pts * frame.time_base - origin) if frame.pts is not None else Fraction(0)
                    skip = -round(start * out_rate)
                for converted in resampler.resample(frame):
                    block, skip = _trim_start(converted.to_ndarray(), skip or 0)
                    if remaining is not None:
                        block = block[:, :remaining]
                        remaining -= block.shape[1]
                    if block.shape[1]:
                        produced += block.shape[1]
                        yield out_rate, block
        check_complete(path, "audio", produced / out_rate, stated_end(container))


def _samples_to_end(container: av.container.InputContainer, stream: av.audio.stream.AudioStream,
                    origin: Fraction, rate: int) -> int | None:
    """Samples from time zero to the end of the audio track, where the container states it exactly.

    MP4/MOV record the track length in the edit list, which excludes the AAC encoder's padding of
    the last frame; other containers' durations may be estimates (e.g. MP3 from the bit rate), so
    there every decoded sample is kept.
    """
    if not container.format.name.startswith("mov") or not stream.duration:
        return None
    end = ((stream.start_time or 0) + stream.duration) * stream.time_base - origin
    return max(0, round(end * rate))


def _trim_start(block: np.ndarray, skip: int) -> tuple[np.ndarray, int]:
    """Apply a pending start correction to a ``(channels, n)`` block; return the block and what is left.

    ``skip > 0`` drops that many leading samples (priming, or audio before the file's time zero);
    ``skip < 0`` prepends that much silence (an audio track that starts late).
    """
    block = np.asarray(block, dtype=np.float32)
    if skip < 0:
        silence = np.zeros((block.shape[0], -skip), dtype=np.float32)
        return np.concatenate([silence, block], axis=1), 0
    if skip > 0:
        dropped = min(skip, block.shape[1])
        return block[:, dropped:], skip - dropped
    return block, 0
