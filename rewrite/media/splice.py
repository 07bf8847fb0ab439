"""Replace stretches of a video's soundtrack and leave every other sample as it was.

Insert mode (:mod:`rewrite.composite.insert`) puts new lines into a long edit: the sound outside
the replaced windows must stay the edit's own. Re-encoding the whole AAC track would change every
sample (AAC is lossy), so an AAC track in an MP4/MOV is *copied packet by packet* and only the
packets inside a window are replaced by freshly encoded ones. An AAC packet holds 1024 samples,
and the decoder overlaps each packet with the one before, so replacing packets ``[a, b]``
changes the decoded samples of packets ``a .. b+1`` only: the replaced packets are chosen so that
stretch lies inside the window, and decoding the output gives the edit's samples outside it
exactly (docs/compositing.md, "Insert mode"). The new sound fades in and out inside the window,
after a guard of the edit's own sound at each edge that covers the splice's overlap.

Other audio codecs or containers have no packet grid to splice on: their track is decoded,
the windows replaced, and the whole track re-encoded as AAC (the samples outside the windows then
differ by the codec's loss; the report says so).
"""

from __future__ import annotations

import heapq
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import soxr

from rewrite.errors import NoAudioStreamError
from rewrite.media._container import PathLike, media_errors, open_input

AAC_FRAME = 1024
"""Samples per AAC-LC packet."""

BLEND_SECONDS = 0.04
"""Length of the cross-fade between the edit's sound and the new line at each window edge."""

GUARD_PACKETS = 2
"""AAC packets of the edit's own sound kept at each window edge before the fade (the splice overlap)."""

_BITRATE_PER_CHANNEL = 128_000


@dataclass(frozen=True)
class Replacement:
    """New sound for the window ``[start, stop)`` seconds of the edit's timeline.

    ``samples`` (float32 ``(n,)`` or ``(n, channels)`` at ``rate``) start at ``start``; shorter
    than the window, the rest is silence; longer, the end is cut.
    """

    start: float
    stop: float
    samples: np.ndarray
    rate: int


@dataclass(frozen=True)
class SpliceResult:
    """How the soundtrack was made: ``copied`` is True when the edit's AAC packets were kept."""

    copied: bool
    packets_replaced: int


def splice_soundtrack(edit: PathLike, video: PathLike, out_path: PathLike,
                      replacements: Sequence[Replacement], *, video_start: float = 0.0,
                      new: dict[int, bytes] | None = None) -> SpliceResult:
    """Write ``out_path`` (mp4): the video stream of ``video`` and the edit's sound with ``replacements``.

    ``video`` is a video-only file (as :class:`rewrite.media.VideoWriter` writes it) whose frame
    0 is shown ``video_start`` seconds after the edit's time zero (where the edit's own first
    frame is). Both inputs are read packet by packet, so memory does not grow with the edit's length.
    ``new`` is :func:`new_packets` of the same edit and replacements when the caller made them
    already (insert mode encodes them while the picture is encoded); by default they are made here.

    Raises
    ------
    NoAudioStreamError
        The edit has no sound to replace a stretch of.
    """
    with open_input(edit) as source, open_input(video) as picture:
        if not source.streams.audio:
            raise NoAudioStreamError(f"{edit}: has no audio track, so there is no dialogue to replace; "
                                     "give the edit with its sound")
        track = source.streams.audio[0]
        copy = _copyable(source, track)
        with av.open(str(out_path), mode="w", format="mp4", options={"movflags": "+faststart"}) as output:
            video_out = output.add_stream_from_template(picture.streams.video[0])
            if copy:
                audio_out = output.add_stream_from_template(track)
                if new is None:
                    new = _new_packets(Path(edit), track, _origin(source), replacements)
                sound = _copied_packets(source, track, new)
            else:
                rate, layout = _aac_format(track)
                audio_out = output.add_stream("aac", rate=rate, layout=layout)
                audio_out.bit_rate = _BITRATE_PER_CHANNEL * audio_out.codec_context.channels
                sound = _reencoded_packets(Path(edit), replacements, rate, layout)
            pictures = _timed(picture.demux(picture.streams.video[0]), Fraction(video_start).limit_denominator(100_000))
            replaced = 0
            with media_errors(edit, "copying the sound"):
                for _, packet, kind in heapq.merge(pictures, sound, key=lambda item: item[0]):
                    packet.stream = video_out if kind == "video" else audio_out
                    replaced += kind == "new"
                    output.mux(packet)
    return SpliceResult(copy, replaced)


def _timed(packets: Iterable[av.Packet], delay: Fraction) -> Iterator[tuple[Fraction, av.Packet, str]]:
    """Video packets with data, ``delay`` seconds later, keyed by decode time for interleaving."""
    for packet in packets:
        if packet.size == 0 or packet.dts is None:
            continue
        shift = round(delay / packet.time_base)
        packet.pts, packet.dts = packet.pts + shift, packet.dts + shift
        yield packet.dts * packet.time_base, packet, "video"


def new_packets(edit: PathLike, replacements: Sequence[Replacement]) -> dict[int, bytes] | None:
    """The new AAC packets :func:`splice_soundtrack` puts in place of the edit's, by packet index;
    None when the edit's sound is not AAC-LC in MP4/MOV (then the whole track is re-encoded) or
    there is none (:func:`splice_soundtrack` says so)."""
    with open_input(edit) as source:
        if not source.streams.audio or not _copyable(source, source.streams.audio[0]):
            return None
        return _new_packets(Path(edit), source.streams.audio[0], _origin(source), replacements)


def _copyable(source: av.container.InputContainer, track: av.audio.stream.AudioStream) -> bool:
    """Whether the edit's sound packets can be copied (AAC-LC in an MP4/MOV container)."""
    return track.codec_context.name == "aac" and source.format.name.startswith("mov") \
        and (track.codec_context.profile or "LC") == "LC"


def _origin(source: av.container.InputContainer) -> Fraction:
    """The edit's time zero (its earliest stream's start), in seconds."""
    return Fraction(source.start_time or 0, av.time_base)


def _copied_packets(source: av.container.InputContainer, track: av.audio.stream.AudioStream,
                    new: dict[int, bytes]) -> Iterator[tuple[Fraction, av.Packet, str]]:
    """The edit's AAC packets on the output's timeline, those in ``new`` (by index) swapped for new ones.

    Positions are counted as a decoder plays the track: packet ``k`` sounds from sample
    ``first + 1024 * k`` (``first``: the first packet's time, negative for the encoder's priming),
    whatever its timestamp says; joined clips leave timestamp jumps of a few samples that players
    do not honour, and neither does :func:`rewrite.media.load_audio`.
    """
    shift = round(_origin(source) / track.time_base)  # the output's zero is the edit's time zero
    new = dict(new)
    for index, packet in enumerate(p for p in source.demux(track) if p.size and p.pts is not None):
        kind = "copy"
        if index in new:
            fresh = av.Packet(new.pop(index))
            fresh.pts, fresh.dts, fresh.duration = packet.pts, packet.dts, packet.duration
            fresh.time_base = packet.time_base
            packet, kind = fresh, "new"
        packet.pts, packet.dts = packet.pts - shift, packet.dts - shift
        yield packet.dts * packet.time_base, packet, kind


def _new_packets(edit: Path, track: av.audio.stream.AudioStream, origin: Fraction,
                 replacements: Sequence[Replacement]) -> dict[int, bytes]:
    """New AAC packets for every window, by packet index (one demuxing pass, no decoding outside).

    For a window ``[start, stop)``, packets ``k`` whose sound starts at ``s_k >= start`` with
    ``s_k + 2 * 1024 <= stop`` are replaced: the decoded sound they touch (``s_k .. s_k + 2048``)
    stays inside the window. The edit's packets around each window are decoded for the mix.
    """
    rate = track.codec_context.sample_rate
    margin = GUARD_PACKETS + 4  # packets decoded and encoded before the first replaced one
    first_sample, spans = None, []
    with open_input(edit) as container:
        stream = container.streams.audio[0]
        kept: dict[int, av.Packet] = {}
        for index, packet in enumerate(p for p in container.demux(stream) if p.size and p.pts is not None):
            if first_sample is None:
                first_sample = round((packet.pts * stream.time_base - origin) * rate)
                spans = [_packet_span(item, rate, first_sample) for item in replacements]
            if any(lo - margin <= index <= hi + margin for lo, hi in spans):
                kept[index] = packet
    new: dict[int, bytes] = {}
    for item, (lo, hi) in zip(replacements, spans):
        if hi >= lo:
            new.update(_window_packets(track, kept, first_sample, item, range(lo - margin, hi + margin + 1), lo, hi))
    return new


def _packet_span(item: Replacement, rate: int, first_sample: int) -> tuple[int, int]:
    """Indices ``(lo, hi)`` of the packets a window replaces (``hi < lo``: none)."""
    start, stop = round(item.start * rate), round(item.stop * rate)
    lo = -(-(start - first_sample) // AAC_FRAME)
    hi = (stop - 2 * AAC_FRAME - first_sample) // AAC_FRAME
    return max(lo, 0), hi


def _window_packets(track: av.audio.stream.AudioStream, kept: dict[int, av.Packet], first_sample: int,
                    item: Replacement, around: range, lo: int, hi: int) -> dict[int, bytes]:
    """Packets ``lo..hi`` re-encoded from the edit's decoded sound there with the line mixed in."""
    context = track.codec_context
    rate, layout, channels = context.sample_rate, context.layout.name, context.channels
    decoder = av.CodecContext.create("aac", "r")
    decoder.extradata = context.extradata
    decoder.sample_rate, decoder.layout = rate, layout
    resampler = av.AudioResampler(format="fltp", layout=layout, rate=rate)
    blocks, begin = [], None
    for index in around:
        if index not in kept:
            continue
        for frame in decoder.decode(kept[index]):
            for converted in resampler.resample(frame):
                blocks.append(converted.to_ndarray().astype(np.float32))
        if begin is None:
            begin = first_sample + index * AAC_FRAME
    original = np.concatenate(blocks, axis=1)
    mixed = _mix(original, begin, _Window.of(item, rate, channels))
    encoder = _aac_encoder(rate, layout, channels)
    packets = {}
    for packet in _encode(encoder, [(begin, mixed)], layout):
        index = (int(packet.pts) - first_sample) // AAC_FRAME
        if lo <= index <= hi:
            packets[index] = bytes(packet)
    return packets


def line_gain(n: int, rate: int) -> np.ndarray:
    """``float32[n]``: the new line's share over a window of ``n`` samples (the edit's is 1 minus it).

    Zero for the guard at each edge (the splice overlap, :data:`GUARD_PACKETS`), then a raised-cosine
    fade of :data:`BLEND_SECONDS`; both shrink for a very short window.
    """
    guard = min(GUARD_PACKETS * AAC_FRAME, n // 4)
    fade = max(1, min(round(BLEND_SECONDS * rate), n // 4))
    position = np.arange(n, dtype=np.float64)
    rise = np.clip((position - guard) / fade, 0, 1)
    fall = np.clip((n - guard - position) / fade, 0, 1)
    ramp = np.minimum(rise, fall)
    return (0.5 - 0.5 * np.cos(np.pi * ramp)).astype(np.float32)


def _line_samples(item: Replacement, rate: int, channels: int, n: int) -> np.ndarray:
    """The line at the edit's rate and channel count, cut or padded with silence to ``n`` samples."""
    samples = np.asarray(item.samples, np.float32)
    samples = samples[:, None] if samples.ndim == 1 else samples
    if item.rate != rate:
        samples = soxr.resample(samples, item.rate, rate, quality="HQ").astype(np.float32)
        samples = samples[:, None] if samples.ndim == 1 else samples
    samples = samples.T
    if samples.shape[0] != channels:
        samples = np.repeat(samples.mean(axis=0, keepdims=True), channels, axis=0)
    out = np.zeros((channels, n), np.float32)
    out[:, :min(n, samples.shape[1])] = samples[:, :n]
    return out


@dataclass(frozen=True)
class _Window:
    """A replacement ready to mix: its first sample, the line's samples and their gain (made once,
    however many decoded blocks the window spans)."""

    first: int
    line: np.ndarray
    gain: np.ndarray

    @classmethod
    def of(cls, item: Replacement, rate: int, channels: int) -> _Window:
        first, last = round(item.start * rate), round(item.stop * rate)
        return cls(first, _line_samples(item, rate, channels, last - first), line_gain(last - first, rate))


def _mix(original: np.ndarray, start_sample: int, window: _Window) -> np.ndarray:
    """``original`` (fltp from ``start_sample``) with ``window`` cross-faded to its line."""
    lo = max(window.first - start_sample, 0)
    hi = min(window.first + len(window.gain) - start_sample, original.shape[1])
    if hi <= lo:
        return original
    part = slice(lo + start_sample - window.first, hi + start_sample - window.first)
    mixed = original.copy()
    mixed[:, lo:hi] = original[:, lo:hi] * (1 - window.gain[part]) + window.line[:, part] * window.gain[part]
    return mixed


def _encode(encoder: av.CodecContext, blocks: Iterable[tuple[int, np.ndarray]], layout: str
            ) -> Iterator[av.Packet]:
    """AAC packets of consecutive ``(first sample, fltp block)`` blocks, fed in 1024-sample frames;
    ``packet.pts`` is the sample where the packet's sound starts (the encoder's priming is before the first)."""
    pending, position = None, None
    for start, block in blocks:
        if pending is None:
            pending, position = block, start
        else:
            pending = np.concatenate([pending, block], axis=1)
        while pending.shape[1] >= AAC_FRAME:
            yield from encoder.encode(_frame(pending[:, :AAC_FRAME], position, encoder, layout))
            pending, position = pending[:, AAC_FRAME:], position + AAC_FRAME
    if pending is not None and pending.shape[1]:
        yield from encoder.encode(_frame(pending, position, encoder, layout))
    yield from encoder.encode(None)


def _aac_encoder(rate: int, layout: str, channels: int) -> av.CodecContext:
    """FFmpeg's AAC-LC encoder at 128 kb/s per channel, without noise substitution (it would
    advance the decoder's noise generator differently from the packets it replaces)."""
    encoder = av.CodecContext.create("aac", "w")
    encoder.sample_rate, encoder.layout, encoder.format = rate, layout, "fltp"
    encoder.bit_rate = _BITRATE_PER_CHANNEL * channels
    encoder.time_base = Fraction(1, rate)
    encoder.options = {"aac_pns": "0"}
    return encoder


def _frame(block: np.ndarray, start: int, encoder: av.CodecContext, layout: str) -> av.AudioFrame:
    frame = av.AudioFrame.from_ndarray(np.ascontiguousarray(block, np.float32), format="fltp", layout=layout)
    frame.sample_rate, frame.pts, frame.time_base = encoder.sample_rate, start, encoder.time_base
    return frame


_AAC_RATES = frozenset({96000, 88200, 64000, 48000, 44100, 32000, 24000, 22050, 16000, 12000, 11025, 8000})


def _aac_format(track: av.audio.stream.AudioStream) -> tuple[int, str]:
    rate = track.codec_context.sample_rate
    return (rate if rate in _AAC_RATES else 48000), ("mono" if track.codec_context.channels == 1 else "stereo")


def _reencoded_packets(edit: Path, replacements: Sequence[Replacement], rate: int, layout: str
                       ) -> Iterator[tuple[Fraction, av.Packet, str]]:
    """The whole soundtrack decoded, the windows replaced, encoded as AAC (a track that cannot be copied)."""
    from rewrite.media.audio import decoded_audio

    channels = 1 if layout == "mono" else 2
    encoder = _aac_encoder(rate, layout, channels)

    windows = [_Window.of(item, rate, channels) for item in replacements]

    def mixed_blocks() -> Iterator[tuple[int, np.ndarray]]:
        position = 0
        for _, block in decoded_audio(edit, rate=rate, layout=layout):
            for window in windows:
                block = _mix(block, position, window)
            yield position, block
            position += block.shape[1]

    for packet in _encode(encoder, mixed_blocks(), layout):
        packet.time_base = encoder.time_base
        yield packet.dts * packet.time_base, packet, "audio"
