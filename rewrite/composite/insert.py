"""Insert mode: new lines put into a long edit at given times, everything else left as it was.

An ADR editor replaces one line of a finished edit: the output is the edit (same length, size
and frame rate), with the mouth changed only inside each line's window and the line's sound in
place of the dialogue there. Outside the windows the frames are the edit's, decoded and
re-encoded at :data:`INSERT_CRF` (near-lossless) straight from the decoder's YUV (only the
windows' frames are converted to BGR and back), and the sound is the edit's own AAC packets
(:mod:`rewrite.media.splice`). At each window edge the composite fades in and out over
:data:`BLEND_SECONDS`, inside the window.

Only the windows are tracked, and the edit streams through once (decode, composite inside the
windows, encode), so memory and tracking time do not grow with the edit's length.
"""

from __future__ import annotations

import itertools
import tempfile
from concurrent.futures import ThreadPoolExecutor
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import av
import cv2
import numpy as np

from rewrite.composite.render import (Background, Footage, MouthLibrary, _fit_plan, render_frames,
                                      subject_library)
from rewrite.errors import NoFaceError, UserError
from rewrite.face import track_video
from rewrite.face.track import Person, person_text
from rewrite.media import VideoReader, VideoWriter
from rewrite.media.writer import ColourTags
from rewrite.media._container import open_input
from rewrite.media.audio import decoded_audio
from rewrite.media.splice import Replacement, new_packets, splice_soundtrack
from rewrite.outputs import atomic_output
from rewrite.progress import ProgressFn, report

if TYPE_CHECKING:
    from rewrite.subject import Subject
    from rewrite.timing import MouthPlan

INSERT_CRF = 12
"""x264 quality of the re-encoded edit: frames outside the windows stay within ~45 dB of the input."""

BLEND_SECONDS = 0.12
"""Length of the fade between the edit's mouth and the new one at each window edge (inside it)."""

AudioSource = str | Path | tuple[np.ndarray, int]


@dataclass(frozen=True)
class Line:
    """One new line for the edit: its mouth plan, its sound, and where it goes (seconds)."""

    plan: MouthPlan
    audio: AudioSource
    at: float
    until: float | None = None


@dataclass(frozen=True)
class Window:
    """Where a line goes: seconds ``[start, stop)`` of the edit, frames ``[first, first + count)``."""

    start: float
    stop: float
    first: int
    count: int
    line_seconds: float

    def as_dict(self) -> dict[str, float | int]:
        return {"start": round(self.start, 4), "stop": round(self.stop, 4), "first_frame": self.first,
                "frames": self.count, "line_seconds": round(self.line_seconds, 4),
                "fit": "padded" if self.stop - self.start > self.line_seconds + 1e-6
                else "trimmed" if self.stop - self.start < self.line_seconds - 1e-6 else "exact"}


def place_lines(lines: Sequence[tuple[float, float | None, float]], edit_seconds: float, fps: float,
                video_start: float = 0.0) -> list[Window]:
    """The windows of ``(at, until, line seconds)`` lines in an edit of ``edit_seconds`` at ``fps``
    whose first frame is at ``video_start`` seconds (frames are counted from it).

    Raises
    ------
    UserError
        A window before 0, past the edit's end, empty, or overlapping another (lines are named by
        their position in the request, from 1).
    """
    windows = []
    for number, (at, until, seconds) in enumerate(lines, 1):
        stop = at + seconds if until is None else until
        name = f"line {number}" if len(lines) > 1 else "the line"
        if at < 0 or at >= edit_seconds:
            raise UserError(f"{name}: --at {at:g} s is outside the edit (0 to {edit_seconds:.3f} s); "
                            "give a time inside it")
        if stop <= at:
            raise UserError(f"{name}: --until {stop:g} s is not after --at {at:g} s; give a later --until")
        if stop > edit_seconds + 0.5 / fps:
            raise UserError(f"{name}: it would end at {stop:.3f} s, after the edit's end ({edit_seconds:.3f} s); "
                            "give an earlier --at, or --until to trim it")
        stop = min(stop, edit_seconds)
        first, end = max(0, round((at - video_start) * fps)), round((stop - video_start) * fps)
        windows.append((number, Window(at, stop, first, max(1, end - first), seconds)))
    ordered = sorted(windows, key=lambda item: item[1].start)
    for (a, before), (b, after) in itertools.pairwise(ordered):
        if after.start < before.stop:
            raise UserError(f"line {b} ({after.start:g}-{after.stop:g} s) overlaps line {a} "
                            f"({before.start:g}-{before.stop:g} s); move one, or shorten it with until")
    return [window for _, window in windows]


def line_samples(audio: AudioSource) -> tuple[np.ndarray, int]:
    """A line's sound as float32 ``(n, channels)`` and its rate (lines are seconds long)."""
    if isinstance(audio, tuple):
        samples, rate = audio
        samples = np.asarray(samples)
        if np.issubdtype(samples.dtype, np.integer):
            samples = samples / float(np.iinfo(samples.dtype).max)
        return np.asarray(samples, np.float32), int(rate)
    blocks = list(decoded_audio(audio))
    return np.concatenate([block for _, block in blocks], axis=1).T, blocks[0][0]


@dataclass(frozen=True)
class InsertResult:
    """What :func:`render_insert` did: the windows (in the lines' order), the person followed,
    whether the edit's sound was copied (False: re-encoded), and the frames composited."""

    windows: list[Window]
    person: str
    sound_copied: bool
    frames_changed: int

    def as_dict(self) -> dict:
        return {"person": self.person, "sound": "copied" if self.sound_copied else "re-encoded",
                "frames_changed": self.frames_changed, "windows": [w.as_dict() for w in self.windows]}


def fade(count: int, fps: float) -> np.ndarray:
    """``float32[count]``: the composite's weight over a window (rises and falls over :data:`BLEND_SECONDS`)."""
    steps = max(1, round(BLEND_SECONDS * fps))
    n = np.arange(count)
    return np.clip(np.minimum((n + 1) / (steps + 1), (count - n) / (steps + 1)), 0, 1).astype(np.float32)


def render_insert(subject: Subject, edit: str | Path, lines: Sequence[Line], out_path: str | Path, *,
                  person: Person = "auto", progress: ProgressFn | None = None) -> InsertResult:
    """Write ``out_path``: ``edit`` with every line of ``lines`` in place (see the module docstring).

    Raises
    ------
    UserError
        Lines outside the edit or overlapping (:func:`place_lines`).
    NoFaceError
        No usable face of ``person`` inside a window.
    """
    edit = Path(edit)
    video_start = first_frame_time(edit)
    sounds = [line_samples(line.audio) for line in lines]
    with (atomic_output(out_path) as partial, tempfile.TemporaryDirectory(prefix="rewrite-insert-") as tmp,
          VideoReader(edit, start=video_start) as reader, ThreadPoolExecutor(1) as sound_worker):
        rate, fps, n_frames = reader.rate, reader.fps, reader.frame_count
        windows = place_lines([(line.at, line.until, len(s) / r) for line, (s, r) in zip(lines, sounds)],
                              video_start + n_frames / fps, fps, video_start)
        replacements = [Replacement(w.start, w.stop, s, r) for w, (s, r) in zip(windows, sounds)]
        # the windows' new sound packets are encoded beside the picture (FFmpeg releases the GIL)
        new_sound = sound_worker.submit(new_packets, edit, replacements)
        report(progress, "render", 0.0)
        tracks, plans = [], []
        for number, (line, window) in enumerate(zip(lines, windows), 1):
            try:
                tracks.append(track_video(edit, person=person, start=video_start + window.first / rate,
                                          frames=window.count))
            except NoFaceError as error:
                raise NoFaceError(f"line {number} at {window.start:g}-{window.stop:g} s: {error}") from None
            plans.append(_fit_plan(line.plan, window.count))
            report(progress, "render", 0.2 * number / len(lines))
        library = subject_library(subject, [subject.track(v) for v in range(len(subject.videos))],
                                  np.concatenate([sources for sources, _ in plans]))
        changed = 0
        picture = Path(tmp) / "video.mp4"
        passed = _Passthrough(reader, edit)
        with VideoWriter(picture, rate, reader.width, reader.height, crf=INSERT_CRF, colour=passed.colour) as writer:
            for i in sorted(range(len(windows)), key=lambda i: windows[i].first):
                window, (sources, weights) = windows[i], plans[i]
                passed.copy(writer, window.first - writer.frames_written)
                changed += _composite_window(writer, passed.images(window.count), Footage(edit, tracks[i]),
                                             library, sources, weights, fade(window.count, fps))
                report(progress, "render", 0.2 + 0.75 * writer.frames_written / n_frames)
            passed.copy(writer, n_frames - writer.frames_written)
        spliced = splice_soundtrack(edit, picture, partial, replacements, video_start=video_start,
                                    new=new_sound.result())
    report(progress, "render", 1.0)
    return InsertResult(windows, person_text(person), spliced.copied, changed)


def _composite_window(writer: VideoWriter, frames: Iterator[np.ndarray], footage: Footage, library: MouthLibrary,
                      sources: np.ndarray, weights: np.ndarray, weight: np.ndarray) -> int:
    """Composite one window's ``frames`` and encode them, faded in and out by ``weight``; the frames changed.

    Only the fades need the edit's own frame beside the composite, so only they are copied, and
    blended only where the composite touched the frame (elsewhere both are the same pixels).
    """
    originals: dict[int, np.ndarray] = {}

    def kept(images: Iterator[np.ndarray]) -> Iterator[np.ndarray]:
        for n, image in enumerate(images):
            if weight[n] < 1:
                originals[n] = image.copy()
            yield image

    background = Background(footage, np.arange(len(weight)))
    changed = 0
    for n, (_, result, composite) in enumerate(render_frames(background, library, sources, weights,
                                                             frames=kept(frames), keep_original=False)):
        original = originals.pop(n, None)
        if composite.roi is not None:
            changed += 1
            if original is not None:
                x0, y0, x1, y1 = composite.roi
                result[y0:y1, x0:x1] = cv2.addWeighted(result[y0:y1, x0:x1], float(weight[n]),
                                                       original[y0:y1, x0:x1], 1.0 - float(weight[n]), 0.0)
        writer.write(result)
    return changed


def first_frame_time(edit: Path) -> float:
    """Seconds from the edit's time zero to its first frame (x264's B-frame delay, an offset track):
    the output keeps it, so every frame stays at its time."""
    with open_input(edit) as container:
        stream = container.streams.video[0]
        return max(0.0, float((stream.start_time or 0) * stream.time_base) - (container.start_time or 0) / av.time_base)


def edit_seconds(edit: Path) -> tuple[float, float, float]:
    """(length in seconds to the last frame's end, frame rate, first frame's time) of an edit."""
    start = first_frame_time(edit)
    with VideoReader(edit, start=start) as reader:
        return start + reader.frame_count / reader.fps, reader.fps, start


class _Passthrough:
    """The edit's frames in order: those outside the windows go to the encoder as decoded (YUV,
    with the edit's colour tags: no BGR rounding, no conversion cost), those inside as BGR.

    An edit whose stored pixels are not what is shown (rotated, anamorphic, odd-sized) is
    converted throughout, as the compositing sees it.
    """

    def __init__(self, reader: VideoReader, edit: Path) -> None:
        self._reader = reader
        video = reader.info.video
        self.direct = reader.stored_geometry and video.width % 2 == 0 and video.height % 2 == 0
        self._frames = reader.decoded() if self.direct else iter(reader)
        self.colour = None
        if self.direct:
            with open_input(edit) as container:
                self.colour = ColourTags.of(container.streams.video[0].codec_context)

    def copy(self, writer: VideoWriter, count: int) -> None:
        """Re-encode the next ``count`` frames of the edit unchanged."""
        for frame in itertools.islice(self._frames, max(0, count)):
            if self.direct:
                writer.write_decoded(frame)
            else:
                writer.write(frame)

    def images(self, count: int) -> Iterator[np.ndarray]:
        """The next ``count`` frames as BGR arrays (for the compositing)."""
        frames = itertools.islice(self._frames, count)
        return (self._reader.image(frame) for frame in frames) if self.direct else frames
