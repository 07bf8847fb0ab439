"""The compositing stage: a :class:`~rewrite.timing.MouthPlan` and the new audio in, an mp4 out.

:func:`render` picks the background (a stretch of the subject's footage, or the user's background
video), then for every output frame stitches the planned mouths (read from the subject's mouth
store, the footage's own pixels, and warped once into the output) into the background frame (:func:`rewrite.composite.blend.composite_frame`) and encodes the result with the
new audio. Frames whose background has no usable face pass through unchanged.

Memory stays bounded: background frames stream from the decoder when they are shown in order;
only a ping-pong background (audio longer than the stretch) is decoded once into a temporary
memory-mapped file, capped at :data:`PINGPONG_CACHE_BYTES`.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Collection, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rewrite.composite import background as bg
from rewrite.composite.blend import Composite, MouthPixels, composite_frame, landmarks_in_mouth, mouth_to_image
from rewrite.composite.color import GainSmoother
from rewrite.composite.debug import DebugOutputs, debug_paths
from rewrite.composite.warp import smooth_runs, smooth_transforms
from rewrite.errors import NoAudioStreamError, NoFaceError, NoVideoStreamError
from rewrite.face import FaceTrack, track_video
from rewrite.face.track import prefetch
from rewrite.face.reference import MOUTH_BOX
from rewrite.media import VideoReader, VideoWriter, probe
from rewrite.progress import ProgressFn, report

if TYPE_CHECKING:  # annotations only: the subject and timing stages need not load with compositing
    from rewrite.subject import Subject
    from rewrite.timing import MouthPlan

PINGPONG_CACHE_BYTES = 1 << 30
"""Largest ping-pong stretch, in decoded bytes (1080p: ~170 frames; 360x288: ~3400)."""

TRANSFORM_SMOOTHING_S = 0.04
"""Width (seconds) of the Gaussian that smooths the background's transforms and landmarks over time."""

MOUTH_SMOOTHING_FRAMES = 0.8
"""Width (output frames) of the Gaussian that smooths the planned mouth landmarks (mask, jaw warp)."""

GAIN_RATE = 0.5
"""Weight of the newest frame in the temporally smoothed illumination gain."""

_REFERENCE_CENTRE = ((MOUTH_BOX[0] + MOUTH_BOX[2]) / 2, (MOUTH_BOX[1] + MOUTH_BOX[3]) / 2)
_REFERENCE_WIDTH = float(MOUTH_BOX[2] - MOUTH_BOX[0])


@dataclass(frozen=True)
class Footage:
    """One video that can serve as background, with its face track (same frame rate)."""

    path: Path
    track: FaceTrack


@dataclass(frozen=True)
class MouthLibrary:
    """The subject's mouths that a plan shows, with their landmarks and poses.

    Attributes
    ----------
    crops : callable
        Global subject frames ``int[k]`` -> (the frames' stored mouth pixels, ``list`` of
        ``uint8[h, w, 3]``; ``float[k, 3, 3]`` maps from each source frame's pixels into its crop's),
        read on demand (:meth:`rewrite.subject.Subject.mouth_crops`), so a long plan costs no memory.
    frames : int64[M]
        The global frames the plan uses, sorted; rows of ``landmarks``, ``present`` and ``to_image``.
    landmarks : float32[M, 468, 2]
        Landmarks of those frames in mouth-image pixels.
    present : bool[M]
        Whether the frame had a usable face (its mouth is meaningful).
    to_image : float64[M, 3, 3]
        Mouth-image pixels -> the source frame's pixels (identity where there is no face).
    """

    crops: Callable[[np.ndarray], tuple[list[np.ndarray], np.ndarray]]
    frames: np.ndarray
    landmarks: np.ndarray
    present: np.ndarray
    to_image: np.ndarray

    def rows(self, frames: np.ndarray) -> np.ndarray:
        """Rows of global ``frames`` (each must be in :attr:`frames`)."""
        return np.searchsorted(self.frames, frames)


@dataclass(frozen=True)
class Background:
    """Which background frames the output shows.

    Attributes
    ----------
    footage : Footage
    frames : int64[N_out]
        Frame index into ``footage`` per output frame.
    """

    footage: Footage
    frames: np.ndarray


def library_from_tracks(crops: Callable[[np.ndarray], tuple[list[np.ndarray], np.ndarray]],
                        tracks: Sequence[FaceTrack], offsets: Sequence[int], frames: np.ndarray) -> MouthLibrary:
    """A :class:`MouthLibrary` of global ``frames``; video ``v``'s frames start at ``offsets[v]``."""
    frames = np.unique(np.asarray(frames, np.int64))
    video = np.searchsorted(np.asarray(offsets), frames, side="right") - 1
    landmarks = np.zeros((len(frames), *tracks[0].landmarks.shape[1:]), np.float32)
    present = np.zeros(len(frames), bool)
    to_image = np.tile(np.eye(3), (len(frames), 1, 1))
    for v in np.unique(video):
        rows = np.flatnonzero(video == v)
        local = frames[rows] - offsets[v]
        track = tracks[v]
        present[rows] = track.present[local]
        landmarks[rows] = _landmarks_in_mouth(track.to_reference[local], track.landmarks[local], present[rows])
        faces = rows[present[rows]]
        if len(faces):
            to_image[faces] = mouth_to_image(track.to_reference[frames[faces] - offsets[v]])
    return MouthLibrary(crops, frames, landmarks, present, to_image)


def _landmarks_in_mouth(to_reference: np.ndarray, landmarks: np.ndarray, present: np.ndarray) -> np.ndarray:
    """:func:`landmarks_in_mouth` of the frames with a face, zeros elsewhere."""
    out = np.zeros(landmarks.shape, np.float32)
    out[present] = landmarks_in_mouth(to_reference[present], landmarks[present])
    return out


def footage_fps(path: str | Path) -> float:
    """Frame rate of a background video: the rate a dub with ``--background`` is rendered at."""
    info = probe(path)
    if info.video is None:
        raise NoVideoStreamError(f"{path}: has no video stream, so it cannot be the background; "
                                 "give a video of the person")
    return float(info.video.fps)


def frames_needed(duration: float, fps: float) -> int:
    """Output frames for ``duration`` seconds at ``fps`` (at least one): duration within half a frame."""
    return max(1, int(round(duration * fps)))


def choose_background(footage: Sequence[Footage], n_out: int, out_fps: float) -> Background:
    """The best continuous stretch among ``footage``, scheduled (ping-pong) over ``n_out`` frames.

    See :mod:`rewrite.composite.background` for what "best" means.

    Raises
    ------
    NoFaceError
        When no video has a single frame with a usable face.
    """
    best: bg.Stretch | None = None
    for index, item in enumerate(footage):
        track = item.track
        centre, size = bg.face_centre_and_size(track.to_reference, _REFERENCE_CENTRE)
        cuts = bg.detect_cuts(track.present, centre, size, _REFERENCE_WIDTH)
        runs = bg.usable_runs(track.present, cuts)
        step = track.fps / out_fps
        n_needed = int(np.ceil(n_out * step))
        cap = _pingpong_cap(track)
        if n_needed > cap:  # ping-pong: the stretch must fit the decode cache
            runs = [(start, min(stop, start + cap)) for start, stop in runs]
        speed = bg.head_speed(centre, size, _REFERENCE_WIDTH, track.fps)
        openness = bg.eye_openness(track.landmarks)
        candidate = bg.best_stretch(runs, index, speed, openness, track.lip[:, 1], track.fps, n_needed)
        if candidate is not None and (best is None or candidate.score > best.score):
            best = candidate
    if best is None:
        raise NoFaceError("no frame of the footage shows a usable face, so there is no background to put the "
                          "mouth into; use footage where the face is visible, or pass --background VIDEO")
    chosen = footage[best.video]
    offsets = bg.pingpong(n_out, best.length, chosen.track.fps / out_fps)
    return Background(chosen, best.start + offsets)


def user_background(footage: Footage, n_out: int, out_fps: float) -> Background:
    """The user's background video from its start, ping-pong when shorter than the audio.

    Frames without a face are kept (they pass through unchanged).
    """
    length = min(len(footage.track.present), _pingpong_cap(footage.track))
    return Background(footage, bg.pingpong(n_out, length, footage.track.fps / out_fps))


def _pingpong_cap(track: FaceTrack) -> int:
    return max(2, PINGPONG_CACHE_BYTES // (track.width * track.height * 3))


def background_frames(path: Path, fps: float, indices: np.ndarray) -> Iterator[np.ndarray]:
    """Yield frame ``indices[i]`` of the video at ``path`` (read at ``fps``), one fresh array each.

    Streams when ``indices`` never go back; otherwise decodes the span once into a temporary
    memory map and indexes it (ping-pong).
    """
    first, last = int(indices.min()), int(indices.max())
    with VideoReader(path, start=first / fps, fps=fps) as reader:
        frames = iter(reader)
        if np.all(np.diff(indices) >= 0):
            position, frame = first, next(frames)
            shown = -1
            for index in indices:
                while position < index:
                    frame, position = next(frames), position + 1
                # a frame shown twice (slower output rate) is composited twice: give a copy
                yield frame.copy() if position == shown else frame
                shown = position
            return
        with tempfile.TemporaryDirectory(prefix="rewrite-background-") as tmp:
            cache = np.lib.format.open_memmap(Path(tmp) / "frames.npy", mode="w+", dtype=np.uint8,
                                              shape=(last - first + 1, reader.height, reader.width, 3))
            for offset, frame in zip(range(len(cache)), frames):
                cache[offset] = frame
            for index in indices:
                yield np.array(cache[index - first])
            del cache


@dataclass(frozen=True)
class _Prepared:
    """Per-output-frame arrays of :func:`render`, computed before the frame loop."""

    to_reference: np.ndarray       # float64[N, 3, 3] smoothed background transforms
    background_landmarks: np.ndarray  # float32[N, 468, 2] in mouth-image pixels
    usable: np.ndarray             # bool[N]: background has a face and the plan has a mouth
    mouth_landmarks: np.ndarray    # float32[N, 468, 2] blended planned landmarks


def _prepare(background: Background, library: MouthLibrary, sources: np.ndarray, weights: np.ndarray) -> _Prepared:
    track = background.footage.track
    frames = background.frames
    lo, hi = int(frames.min()), int(frames.max()) + 1
    present = track.present[lo:hi]
    sigma = TRANSFORM_SMOOTHING_S * track.fps
    transforms = smooth_transforms(track.to_reference[lo:hi], present, sigma)
    landmarks = smooth_runs(track.landmarks[lo:hi], present, sigma)
    in_mouth = _landmarks_in_mouth(transforms, landmarks, present)
    rows = library.rows(sources)
    weights = np.where(library.present[rows], weights, 0.0)
    total = weights.sum(axis=1)
    usable = present[frames - lo] & (total > 0)
    weights = weights / np.maximum(total, 1e-9)[:, None]
    mouth_landmarks = np.einsum("nk,nkpd->npd", weights, library.landmarks[rows]).astype(np.float32)
    mouth_landmarks = smooth_runs(mouth_landmarks, usable, MOUTH_SMOOTHING_FRAMES).astype(np.float32)
    return _Prepared(transforms[frames - lo], in_mouth[frames - lo], usable, mouth_landmarks)


def planned_mouths(library: MouthLibrary, sources: np.ndarray, weights: np.ndarray) -> list[MouthPixels]:
    """The mouths of one output frame: the plan's sources with a face, their weights renormalised."""
    rows = library.rows(sources)
    keep = library.present[rows] & (weights > 0)
    rows, weights = rows[keep], weights[keep] / weights[keep].sum()
    crops, to_crop = library.crops(library.frames[rows])
    return [MouthPixels(pixels, to_crop[i] @ library.to_image[row], float(weight))
            for i, (pixels, row, weight) in enumerate(zip(crops, rows, weights))]


def render_frames(background: Background, library: MouthLibrary, sources: np.ndarray, weights: np.ndarray,
                  *, match_light: bool = True, feathered: bool = True, keep_original: bool = True,
                  progress: ProgressFn | None = None) -> Iterator[tuple[np.ndarray | None, np.ndarray, Composite]]:
    """Yield ``(original, result, composite)`` per output frame (the compositing loop without I/O).

    ``match_light`` and ``feathered`` switch off illumination matching / the soft mask (the naive
    paste :mod:`bench.composite` compares against). ``original`` is a copy of the background frame,
    or None with ``keep_original=False`` (saves a full-frame copy when nobody looks at it).
    """
    prepared = _prepare(background, library, sources, weights)
    smoother = GainSmoother(GAIN_RATE)
    n_out = len(background.frames)
    path, fps = background.footage.path, background.footage.track.fps
    for n, frame in enumerate(prefetch(background_frames(path, fps, background.frames))):
        original = frame.copy() if keep_original else None
        if prepared.usable[n]:
            mouths = planned_mouths(library, sources[n], weights[n])
            composite = composite_frame(frame, prepared.to_reference[n], prepared.background_landmarks[n], mouths,
                                        prepared.mouth_landmarks[n], smoother,
                                        match_light=match_light, feathered=feathered)
        else:
            smoother.reset()
            composite = Composite(None, None)
        yield original, frame, composite
        if n % 16 == 0:
            report(progress, "render", (n + 1) / n_out)


def _audio_duration(audio: str | Path | tuple[np.ndarray, int]) -> float:
    if isinstance(audio, tuple):
        samples, rate = audio
        return len(samples) / float(rate)
    info = probe(audio)
    if not info.audio:
        raise NoAudioStreamError(f"{audio}: has no audio stream; give the new speech as an audio (or video) file")
    return float(info.duration)


def render(subject: Subject, plan: MouthPlan, audio: str | Path | tuple[np.ndarray, int], out_path: str | Path, *,
           background: str | Path | Footage | None = None, debug: Collection[str] = (),
           progress: ProgressFn | None = None) -> dict[str, Path]:
    """Stitch the planned mouths into background footage and write ``out_path`` (H.264 + AAC mp4).

    Parameters
    ----------
    subject : rewrite.subject.Subject
        Provides the mouth images, their face tracks and the footage to choose a background from.
    plan : rewrite.timing.MouthPlan
        Mouth images per output frame; its ``fps`` is the output frame rate.
    audio : path or (float32 array, rate)
        The new audio, muxed into the output; the output lasts as long (within one frame).
    out_path : path
        The ``.mp4`` to write (atomically: a failed render leaves no partial file).
    background : path or Footage, optional
        Use this video as background (tracked here) instead of choosing from the subject's footage.
    debug : collection of str
        Any of :data:`rewrite.composite.debug.KINDS`, written beside ``out_path``.
    progress : ProgressFn, optional
        Reports stage ``"render"``.

    Returns
    -------
    dict
        The debug outputs written, by name (``side_by_side.mp4``, ``mask_overlay.mp4``,
        ``contact_sheet.png``) -> path.
    """
    out_path = Path(out_path)
    paths = debug_paths(out_path, debug)
    fps = float(plan.fps)
    n_out = frames_needed(_audio_duration(audio), fps)
    sources, weights = _fit_plan(plan, n_out)
    tracks = [subject.track(v) for v in range(len(subject.videos))]
    library = subject_library(subject, tracks, sources)
    if background is None:
        chosen = choose_background(subject_footage(subject, tracks), n_out, fps)
    else:
        footage = background if isinstance(background, Footage) else track_background(Path(background), progress)
        chosen = user_background(footage, n_out, fps)
    width, height = chosen.footage.track.width, chosen.footage.track.height
    audio_input = audio if isinstance(audio, tuple) else Path(audio)
    report(progress, "render", 0.0)
    with (VideoWriter(out_path, fps, width, height, audio=audio_input) as writer,
          DebugOutputs(paths, fps, width, height, n_out, audio_input) as outputs):
        frames = render_frames(chosen, library, sources, weights, keep_original=bool(paths), progress=progress)
        for n, (original, result, composite) in enumerate(frames):
            writer.write(result)
            outputs.add(n, original, result, composite)
    report(progress, "render", 1.0)
    return {f"{kind}{path.suffix}": path for kind, path in paths.items()}


def _fit_plan(plan: MouthPlan, n_out: int) -> tuple[np.ndarray, np.ndarray]:
    """The plan's sources and weights for exactly ``n_out`` frames (its last row repeats if short)."""
    rows = np.minimum(np.arange(n_out), len(plan.sources) - 1)
    return np.asarray(plan.sources)[rows], np.asarray(plan.weights, np.float32)[rows]


def track_background(path: Path, progress: ProgressFn | None = None) -> Footage:
    """Track the user's background video (reported as part of stage ``"render"``)."""
    def tracking(stage: str, fraction: float) -> None:
        report(progress, "render", 0.5 * fraction)

    return Footage(path, track_video(path, progress=tracking if progress else None))


def subject_footage(subject: Subject, tracks: Sequence[FaceTrack]) -> list[Footage]:
    """The subject's source videos with their face tracks, as background candidates."""
    return [Footage(subject.footage(v), track) for v, track in enumerate(tracks)]


def subject_library(subject: Subject, tracks: Sequence[FaceTrack], frames: np.ndarray) -> MouthLibrary:
    """The subject's mouths, landmarks and poses of the global ``frames`` a plan shows."""
    return library_from_tracks(subject.mouth_crops, tracks, subject.video_offsets, frames)
