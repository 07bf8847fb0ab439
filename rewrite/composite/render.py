"""The compositing stage: a :class:`~rewrite.timing.MouthPlan` and the new audio in, an mp4 out.

:func:`render` picks the background (a stretch of the subject's footage, or the user's background
video), then for every output frame stitches the planned mouths (read from the subject's mouth
store, the footage's own pixels, and warped once into the output) into the background frame
(:func:`rewrite.composite.blend.composite_frame`) and encodes the result with the new audio.
Frames whose background has no usable face, or where the paste would not be plausible
(:mod:`rewrite.composite.plausible`: a turned head, a pose far from the mouth's, a distorting
warp, an unsure mesh), pass through unchanged; :func:`render` reports them.

Memory stays bounded: background frames stream from the decoder when they are shown in order;
only a ping-pong background (audio longer than the stretch) is decoded once into a temporary
memory-mapped file, capped at :data:`PINGPONG_CACHE_BYTES`.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Collection, Iterable, Iterator, Sequence
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

import av
import cv2
import numpy as np

from rewrite.composite import background as bg
from rewrite.composite import plausible
from rewrite.composite.blend import (Composite, MouthPixels, PreparedMouth, composite_frame, landmarks_in_mouth,
                                     mouth_to_image, prepare_mouth)
from rewrite.composite.mask import JAW_LINE, jaw_follow_weights, jaw_width
from rewrite.composite.color import GainSmoother
from rewrite.composite.debug import DebugOutputs, debug_paths
from rewrite.composite.warp import morph_field, region_of_interest, smooth_runs, smoothed_pose
from rewrite.errors import NoAudioStreamError, NoFaceError, NoVideoStreamError
from rewrite.face import FaceTrack, track_video
from rewrite.face.track import Person, prefetch, single_threaded_opencv
from rewrite.face.lips import MOUTH_POINTS
from rewrite.face.reference import MOUTH_BOX, MOUTH_SIZE
from rewrite.media import VideoReader, VideoWriter, probe
from rewrite.media.writer import TEXTURE_X264_PARAMS
from rewrite.progress import ProgressFn, report

if TYPE_CHECKING:  # annotations only: the subject and timing stages need not load with compositing
    from rewrite.select import Pose
    from rewrite.subject import Subject
    from rewrite.timing import MouthPlan

PINGPONG_CACHE_BYTES = 1 << 30
"""Largest ping-pong stretch, in decoded bytes (1080p: ~170 frames; 360x288: ~3400)."""

MOUTH_SMOOTHING_FRAMES = 0.8
"""Width (output frames) of the Gaussian that smooths the planned mouth landmarks (mask, jaw warp)."""

MORPH_POINTS = tuple(MOUTH_POINTS) + tuple(JAW_LINE)
"""Landmarks a cross-faded mouth image is morphed by: the lips and the jaw line (the chin moves
with the mouth)."""

PIPELINE_DEPTH = 4
"""Items each thread of the render loop (background decoding, planned mouths, compositing) may run
ahead of its consumer: enough to ride over a slow frame, few enough to keep memory small (four
1080p frames are 25 MB)."""

GAIN_RATE = 0.5
"""Weight of the newest frame in the temporally smoothed illumination gain."""

OUTPUT_CRF = 14
"""x264 quality of the dub: at the writer's default (18) the encoder alone keeps ~0.5 of grained HD
footage's fine detail in the mouth region, at 14 ~0.94, for ~2x the file size (docs/BENCHMARKS.md,
"Mouth sharpness")."""

OUTPUT_X264_PARAMS = TEXTURE_X264_PARAMS
"""The dub keeps fine texture (`rewrite.media.writer.TEXTURE_X264_PARAMS`): with x264's default
deadzone a re-encode at CRF 14 keeps only ~0.7 of grained HD footage's mouth detail (regression
of the Laplacian), with this ~0.9 (docs/decisions/bench-2026-12-17-hd-texture-encoding.md)."""

_REFERENCE_CENTRE = ((MOUTH_BOX[0] + MOUTH_BOX[2]) / 2, (MOUTH_BOX[1] + MOUTH_BOX[3]) / 2)
_REFERENCE_WIDTH = float(MOUTH_BOX[2] - MOUTH_BOX[0])

T = TypeVar("T")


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
        The global frames the plan uses, sorted; rows of the other arrays.
    landmarks : float32[M, 468, 2]
        Landmarks of those frames in mouth-image pixels.
    present : bool[M]
        Whether the frame had a usable face (its mouth is meaningful).
    to_reference : float32[M, 3, 3]
        Their transforms M (image -> reference; identity where there is no face).
    yaw, pitch : float64[M]
        Their head pose (:func:`rewrite.composite.plausible.yaw`, ``pitch_index``), to compare with
        the background's.
    """

    crops: Callable[[np.ndarray], tuple[list[np.ndarray], np.ndarray]]
    frames: np.ndarray
    landmarks: np.ndarray
    present: np.ndarray
    to_reference: np.ndarray
    yaw: np.ndarray
    pitch: np.ndarray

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
    """A :class:`MouthLibrary` of global ``frames``; video ``v``'s frames start at ``offsets[v]``.

    The mouths' transforms are smoothed over time as the background's are (:func:`prepare`), so a
    source frame's tracking noise does not jitter its mouth in the output either, and a mouth shown
    on its own frame (or on a frame smoothed alike) maps onto it exactly: no sub-pixel shift, which
    would cost fine detail through the one resampling (docs/compositing.md, step 2)."""
    frames = np.unique(np.asarray(frames, np.int64))
    video = np.searchsorted(np.asarray(offsets), frames, side="right") - 1
    landmarks = np.zeros((len(frames), *tracks[0].landmarks.shape[1:]), np.float32)
    present = np.zeros(len(frames), bool)
    to_reference = np.tile(np.eye(3, dtype=np.float32), (len(frames), 1, 1))
    yaw, pitch = np.zeros(len(frames)), np.zeros(len(frames))
    for v in np.unique(video):
        rows = np.flatnonzero(video == v)
        local = frames[rows] - offsets[v]
        track = tracks[v]
        present[rows] = track.present[local]
        smoothed = smoothed_pose(track, 0, len(track.present), landmarks=False)[0][local]
        landmarks[rows] = _landmarks_in_mouth(smoothed, track.landmarks[local], present[rows])
        shown = rows[present[rows]]
        image_landmarks = track.landmarks[frames[shown] - offsets[v]]
        to_reference[shown] = smoothed[present[rows]]
        yaw[shown], pitch[shown] = plausible.yaw(image_landmarks), plausible.pitch_index(image_landmarks)
    return MouthLibrary(crops, frames, landmarks, present, to_reference, yaw, pitch)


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
        # frames the warp cannot serve (turned or nodded head, unsure mesh) break the stretches too
        servable = plausible.servable(track.landmarks, track.score, track.present)
        runs = bg.usable_runs(servable, cuts)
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
            # a frame shown twice (slower output rate) is composited twice: give a copy
            yield from _picked(frames, first, indices, np.ndarray.copy)
            return
        with tempfile.TemporaryDirectory(prefix="rewrite-background-") as tmp:
            cache = np.lib.format.open_memmap(Path(tmp) / "frames.npy", mode="w+", dtype=np.uint8,
                                              shape=(last - first + 1, reader.height, reader.width, 3))
            for offset, frame in zip(range(len(cache)), frames):
                cache[offset] = frame
            for index in indices:
                yield np.array(cache[index - first])
            del cache


def _picked(frames: Iterator[T], first: int, indices: np.ndarray, again: Callable[[T], T]) -> Iterator[T]:
    """Frame ``indices[i]`` of ``frames`` (which starts at frame ``first``; ``indices`` never go
    back); a frame shown again comes through ``again``."""
    position, frame = first, next(frames)
    shown = -1
    for index in indices:
        while position < index:
            frame, position = next(frames), position + 1
        yield again(frame) if position == shown else frame
        shown = position


def decoded_background(background: Background) -> Iterator[av.VideoFrame] | None:
    """The background's frames as the decoder's yuv420p frames, or None when they cannot be
    edited in place of BGR ones (:func:`write_rendered`): a ping-pong background, an odd size, or
    footage that is not plain BT.601 video-range 4:2:0 at its stored geometry
    (:attr:`rewrite.media.VideoReader.plain_yuv420p`)."""
    indices = background.frames
    if np.any(np.diff(indices) < 0):
        return None
    path, fps, first = background.footage.path, background.footage.track.fps, int(indices.min())
    # one reader both answers and decodes: opening one probes the file and decodes its first
    # frame (~100 CPU ms at 1080p: half a millisecond a frame of an 8 s render), so no second open
    reader = VideoReader(path, start=first / fps, fps=fps)
    if not (reader.plain_yuv420p and reader.width % 2 == 0 and reader.height % 2 == 0):
        reader.close()
        return None

    def frames() -> Iterator[av.VideoFrame]:
        with reader:
            # a repeated frame is never edited in place (_paste_yuv copies): no copy
            yield from _picked(iter(reader.decoded()), first, indices, lambda frame: frame)
    return frames()


@dataclass(frozen=True)
class _Prepared:
    """Per-output-frame arrays of :func:`render`, computed before the frame loop."""

    to_reference: np.ndarray       # float64[N, 3, 3] smoothed background transforms
    background_landmarks: np.ndarray  # float32[N, 468, 2] in mouth-image pixels
    usable: np.ndarray             # bool[N]: background has a face and the plan has a mouth
    mouth_landmarks: np.ndarray    # float32[N, 468, 2] blended planned landmarks
    plausibility: plausible.Plausibility  # per output frame

    @property
    def pasted(self) -> np.ndarray:
        """``bool[N]``: the frames that get a new mouth (usable and plausible)."""
        return self.usable & self.plausibility.ok

    def report(self) -> dict:
        """The render's part of the dub's report: per-frame plausibility and what passed through."""
        return {"frames": int(len(self.usable)), "without_face": int(np.count_nonzero(~self.usable)),
                "plausibility": self.plausibility.report(self.usable)}


def prepare(background: Background, library: MouthLibrary, sources: np.ndarray, weights: np.ndarray) -> _Prepared:
    """Everything :func:`render_frames` needs per output frame before decoding: smoothed
    transforms and landmarks, the blended planned landmarks, and the plausibility of each paste."""
    track = background.footage.track
    frames = background.frames
    lo, hi = int(frames.min()), int(frames.max()) + 1
    present = track.present[lo:hi]
    transforms, landmarks = smoothed_pose(track, lo, hi)
    in_mouth = _landmarks_in_mouth(transforms, landmarks, present)
    rows = library.rows(sources)
    weights = np.where(library.present[rows], weights, 0.0)
    total = weights.sum(axis=1)
    usable = present[frames - lo] & (total > 0)
    weights = weights / np.maximum(total, 1e-9)[:, None]
    mouth_landmarks = np.einsum("nk,nkpd->npd", weights, library.landmarks[rows]).astype(np.float32)
    mouth_landmarks = smooth_runs(mouth_landmarks, usable, MOUTH_SMOOTHING_FRAMES).astype(np.float32)
    shown = frames - lo
    main = library.rows(sources[np.arange(len(sources)), np.argmax(weights, axis=1)])
    jaw = list(JAW_LINE)
    follow = jaw_follow_weights(len(jaw))[None, :, None]
    shift = np.linalg.norm(follow * (in_mouth[shown][:, jaw] - mouth_landmarks[:, jaw]), axis=-1).max(axis=1)
    widths = np.array([jaw_width(m) for m in mouth_landmarks])
    background_landmarks = landmarks[shown]
    safe = np.where(usable[:, None, None], background_landmarks, 1.0)  # no face: any finite values
    check = plausible.measure(plausible.yaw(safe), plausible.pitch_index(safe), track.score[frames],
                              np.where(usable[:, None, None], transforms[shown], np.eye(3)),
                              library.yaw[main], library.pitch[main],
                              np.where(usable[:, None, None], library.to_reference[main], np.eye(3)),
                              shift / np.maximum(widths, 1e-6))
    return _Prepared(transforms[shown], in_mouth[shown], usable, mouth_landmarks, check)


def planned_mouths(library: MouthLibrary, sources: np.ndarray, weights: np.ndarray) -> list[MouthPixels]:
    """The mouths of one output frame: the plan's sources with a face, their weights renormalised.

    The plan's columns come in pairs, a clip's two consecutive frames around the source time
    (:class:`rewrite.timing.MouthPlan`): of each pair only the nearer frame's pixels are shown,
    morphed onto the in-between landmarks, since averaging two frames' pixels halves their fine
    detail (skin texture, grain: docs/BENCHMARKS.md, "Mouth sharpness"). The two clips of a
    cross-fade are blended, each registered first: the morph
    (:func:`rewrite.composite.warp.morph_field`) lands its lips and jaw line on the blend's
    mean landmarks, so the cross-fade shows one mouth in between, not two overlaid (the plan only
    cross-fades mouths close enough for that: :func:`rewrite.timing.registered_weights`). The morph
    is composed into each mouth's sampling map, so it costs no resampling of the pixels, and the
    coverage test (:func:`rewrite.composite.warp.inside`) follows it.
    """
    rows = library.rows(sources)
    weights = np.where(library.present[rows], weights, 0.0)
    shown = weights > 0
    target = np.einsum("k,kpd->pd", weights[shown] / weights[shown].sum(), library.landmarks[rows[shown]])
    if len(rows) % 2 == 0:  # a clip's two frames: the heavier one, with the pair's weight
        pairs = weights.reshape(-1, 2)
        rows = rows.reshape(-1, 2)[np.arange(len(pairs)), np.argmax(pairs, axis=1)]
        weights = pairs.sum(axis=1)
    rows, inverse = np.unique(rows[weights > 0], return_inverse=True)
    weights = np.bincount(inverse, weights[weights > 0], minlength=len(rows))
    weights = weights / weights.sum()
    crops, to_crop = library.crops(library.frames[rows])
    width = jaw_width(target)
    morphs = [morph_field((MOUTH_SIZE[1], MOUTH_SIZE[0]), library.landmarks[row], target, MORPH_POINTS, width)
              for row in rows]
    return [MouthPixels(pixels, to_crop[i] @ mouth_to_image(library.to_reference[row]), float(weight), morphs[i])
            for i, (pixels, row, weight) in enumerate(zip(crops, rows, weights))]


def render_frames(background: Background, library: MouthLibrary, sources: np.ndarray, weights: np.ndarray,
                  *, match_light: bool = True, feathered: bool = True, keep_original: bool = True,
                  frames: Iterable[np.ndarray] | None = None, prepared: _Prepared | None = None,
                  progress: ProgressFn | None = None) -> Iterator[tuple[np.ndarray | None, np.ndarray, Composite]]:
    """Yield ``(original, result, composite)`` per output frame (the compositing loop without I/O).

    ``frames`` are the background frames when the caller decodes them (insert mode streams the
    whole edit and hands over a window's frames); by default they are read from the footage.

    ``match_light`` and ``feathered`` switch off illumination matching / the soft mask (the naive
    paste :mod:`bench.composite` compares against). ``original`` is a copy of the background frame,
    or None with ``keep_original=False`` (saves a full-frame copy when nobody looks at it).
    ``prepared`` is :func:`prepare` of the same arguments, when the caller wants its report too.
    Frames that are not :attr:`_Prepared.pasted` pass through unchanged.

    The compositing runs on a thread of its own, up to :data:`PIPELINE_DEPTH` frames ahead of the
    caller, so that the caller's encoding of one frame overlaps the compositing of the next ones
    (x264, FFmpeg's decoder and OpenCV release the GIL): on two cores the whole process's frame
    rate is set by its total CPU, not by the sum of the stages' latencies. OpenCV runs
    single-threaded meanwhile (process-wide; restored after): its thread pool split every small
    remap and resize of the mouth region over both cores and spent about as much CPU again in
    handing the work over (docs/decisions/2026-12-17-render-speed.md), while these threads keep
    both cores busy already.
    """
    prepared = prepared if prepared is not None else prepare(background, library, sources, weights)
    n_out = len(background.frames)
    composited = _composited(background, library, sources, weights, prepared, frames,
                             match_light=match_light, feathered=feathered, keep_original=keep_original)
    with closing(composited), single_threaded_opencv(), closing(prefetch(composited, PIPELINE_DEPTH)) as results:
        for n, item in enumerate(results):
            yield item
            if n % 16 == 0:
                report(progress, "render", (n + 1) / n_out)


def _composited(background: Background, library: MouthLibrary, sources: np.ndarray, weights: np.ndarray,
                prepared: _Prepared, frames: Iterable[np.ndarray] | None, *, match_light: bool, feathered: bool,
                keep_original: bool) -> Iterator[tuple[np.ndarray | None, np.ndarray, Composite]]:
    """:func:`render_frames`' loop, fed by two threads running ahead of it: the background's
    decoding (the reader's own thread, or one for the caller's ``frames``), and the planned mouths
    (:func:`_with_mouths`)."""
    smoother = GainSmoother(GAIN_RATE)
    path, fps = background.footage.path, background.footage.track.fps
    decoded = (background_frames(path, fps, background.frames) if frames is None
               else prefetch(frames, PIPELINE_DEPTH))
    for n, (frame, planned) in enumerate(_with_mouths(decoded, library, sources, weights, prepared,
                                                      match_light=match_light, feathered=feathered)):
        original = frame.copy() if keep_original else None
        if planned is not None:
            composite = composite_frame(frame, prepared.to_reference[n], prepared.background_landmarks[n],
                                        planned.mouths, prepared.mouth_landmarks[n], smoother,
                                        match_light=match_light, feathered=feathered, prepared=planned.prepared)
        else:
            smoother.reset()
            composite = Composite(None, None)
        yield original, frame, composite


@dataclass(frozen=True)
class _Planned:
    """What the planned mouths' thread makes for one pasted frame."""

    mouths: list[MouthPixels]
    prepared: PreparedMouth


def _with_mouths(decoded: Iterator[T], library: MouthLibrary, sources: np.ndarray, weights: np.ndarray,
                 prepared: _Prepared, *, match_light: bool = True,
                 feathered: bool = True) -> Iterator[tuple[T, _Planned | None]]:
    """Each background frame with its planned mouths and what of the composite needs no pixels of
    the frame (None: it passes through), made on a thread of their own (:func:`planned_mouths`:
    crops decoded from the mouth store, morph fields; :func:`rewrite.composite.blend.prepare_mouth`:
    mask, jaw warp, the mouths sampled for the illumination match), since they need nothing from
    the frames before them: that leaves the compositing thread only the work on the frame."""
    pasted = prepared.pasted

    def planned(n: int) -> _Planned:
        mouths = planned_mouths(library, sources[n], weights[n])
        return _Planned(mouths, prepare_mouth(prepared.background_landmarks[n], mouths, prepared.mouth_landmarks[n],
                                              match_light=match_light, feathered=feathered))

    ahead = (planned(n) if pasted[n] else None for n in range(len(pasted)))
    with closing(decoded) as images, closing(prefetch(ahead, PIPELINE_DEPTH)) as mouths:
        yield from zip(images, mouths)


def write_rendered(writer: VideoWriter, background: Background, library: MouthLibrary, sources: np.ndarray,
                   weights: np.ndarray, *, prepared: _Prepared | None = None,
                   progress: ProgressFn | None = None) -> None:
    """Render every output frame into ``writer`` (:func:`render_frames`' frames, encoded).

    When the background allows it (:func:`decoded_background`) the frames stay in the decoder's
    YUV 4:2:0 from decoding to encoding: only the mouth's region of a pasted frame goes to BGR
    and back (:func:`_paste_yuv`), and a frame without a paste reaches x264 untouched. That saves
    two full-frame colour conversions and a copy (11-12 % of the render's CPU at 360x288 and 720p,
    docs/decisions/2026-12-17-video-io-speed.md), and the rest of the frame keeps its decoded
    values instead of a round trip through BGR. Otherwise the BGR frames of
    :func:`render_frames` are written. The stages run on threads as there.
    """
    prepared = prepared if prepared is not None else prepare(background, library, sources, weights)
    decoded = decoded_background(background)
    if decoded is None:
        for _, result, _ in render_frames(background, library, sources, weights, keep_original=False,
                                          prepared=prepared, progress=progress):
            writer.write(result)
        return
    n_out = len(background.frames)

    def pasted() -> Iterator[av.VideoFrame]:
        smoother = GainSmoother(GAIN_RATE)
        for n, (frame, planned) in enumerate(_with_mouths(decoded, library, sources, weights, prepared)):
            if planned is None:
                smoother.reset()
                yield frame
            else:
                yield _paste_yuv(frame, prepared.to_reference[n], prepared.background_landmarks[n], planned,
                                 prepared.mouth_landmarks[n], smoother)

    frames = pasted()
    with closing(frames), single_threaded_opencv(), closing(prefetch(frames, PIPELINE_DEPTH)) as results:
        for n, frame in enumerate(results):
            writer.write_decoded(frame)
            if n % 16 == 0:
                report(progress, "render", (n + 1) / n_out)


def _paste_yuv(frame: av.VideoFrame, to_reference: np.ndarray, background_landmarks: np.ndarray,
               planned: _Planned, mouth_landmarks: np.ndarray, smoother: GainSmoother) -> av.VideoFrame:
    """:func:`composite_frame` on a yuv420p frame: a copy of ``frame`` with the mouths pasted.

    The mouth box's footprint, widened to even coordinates, goes to BGR (OpenCV's BT.601 I420
    conversion, the writer's), is composited there as in a BGR frame (its transform shifted to
    the patch's origin), and goes back; only the pixels the mask touches (chroma: the 2x2 blocks
    holding one) are written, so the rest of the frame keeps its decoded values exactly.
    """
    height, width = frame.height, frame.width
    roi = region_of_interest(mouth_to_image(to_reference), MOUTH_SIZE, (height, width))
    if roi is None:
        return frame
    x0, y0 = roi[0] - roi[0] % 2, roi[1] - roi[1] % 2
    x1, y1 = roi[2] + roi[2] % 2, roi[3] + roi[3] % 2
    out = av.VideoFrame(width, height, "yuv420p")
    planes = [_plane(p) for p in out.planes]
    for target, source in zip(planes, frame.planes):
        target[:] = _plane(source)
    y = planes[0][y0:y1, x0:x1]
    u, v = (plane[y0 // 2:y1 // 2, x0 // 2:x1 // 2] for plane in planes[1:])
    patch = cv2.cvtColor(np.concatenate([y.ravel(), u.ravel(), v.ravel()]).reshape(-1, x1 - x0), cv2.COLOR_YUV2BGR_I420)
    shift = np.array([[1.0, 0.0, x0], [0.0, 1.0, y0], [0.0, 0.0, 1.0]])
    composite = composite_frame(patch, to_reference @ shift, background_landmarks, planned.mouths, mouth_landmarks,
                                smoother, prepared=planned.prepared)
    if composite.roi is None:
        return frame
    # the pixels the mask touches (255) and the 2x2 chroma blocks holding one (an exact halving by
    # area averaging is > 0 wherever one of its four is): OpenCV calls, which leave Python's lock free
    touched = np.zeros(y.shape, np.uint8)
    cx0, cy0, cx1, cy1 = composite.roi
    touched[cy0:cy1, cx0:cx1] = cv2.compare(composite.alpha, 0.0, cv2.CMP_GT)
    blocks = cv2.resize(touched, (u.shape[1], u.shape[0]), interpolation=cv2.INTER_AREA)
    yuv = cv2.cvtColor(patch, cv2.COLOR_BGR2YUV_I420).ravel()
    chroma = u.size
    cv2.copyTo(yuv[:y.size].reshape(y.shape), touched, y)  # in place: the planes' views
    cv2.copyTo(yuv[y.size:y.size + chroma].reshape(u.shape), blocks, u)
    cv2.copyTo(yuv[y.size + chroma:].reshape(v.shape), blocks, v)
    return out


def _plane(plane: av.video.plane.VideoPlane) -> np.ndarray:
    """A frame's plane as a writable ``uint8[height, width]`` view (its rows padded to ``line_size``)."""
    return np.frombuffer(plane, np.uint8).reshape(-1, plane.line_size)[:plane.height, :plane.width]


def audio_duration(audio: str | Path | tuple[np.ndarray, int]) -> float:
    if isinstance(audio, tuple):
        samples, rate = audio
        return len(samples) / float(rate)
    info = probe(audio)
    if not info.audio:
        raise NoAudioStreamError(f"{audio}: has no audio stream; give the new speech as an audio (or video) file")
    return float(info.duration)


def render(subject: Subject, plan: MouthPlan, audio: str | Path | tuple[np.ndarray, int], out_path: str | Path, *,
           background: str | Path | Footage | Background | None = None, debug: Collection[str] = (),
           person: Person = "auto", progress: ProgressFn | None = None, report_to: dict | None = None
           ) -> dict[str, Path]:
    """Stitch the planned mouths into background footage and write ``out_path`` (H.264 + AAC mp4).

    Parameters
    ----------
    subject : rewrite.subject.Subject
        Provides the mouths (its mouth store), their face tracks and the footage to choose a background from.
    plan : rewrite.timing.MouthPlan
        Mouths per output frame; its ``fps`` is the output frame rate.
    audio : path or (float32 array, rate)
        The new audio, muxed into the output; the output lasts as long (within one frame).
    out_path : path
        The ``.mp4`` to write (atomically: a failed render leaves no partial file).
    background : path, Footage or Background, optional
        Use this video as background (tracked here) instead of choosing from the subject's footage;
        a :class:`Background` (:func:`pick_background`) is used as it is.
    debug : collection of str
        Any of :data:`rewrite.composite.debug.KINDS`, written beside ``out_path``.
    person : Person
        Whose face to follow in a ``background`` path (:data:`rewrite.face.track.Person`).
    progress : ProgressFn, optional
        Reports stage ``"render"``.
    report_to : dict, optional
        Filled with the render's report (:meth:`_Prepared.report`: frames passed through and the
        per-frame plausibility), for the dub's ``selection.json``.

    Returns
    -------
    dict
        The debug outputs written, by name (``side_by_side.mp4``, ``mask_overlay.mp4``,
        ``contact_sheet.png``) -> path.

    Raises
    ------
    rewrite.errors.MediaError
        The audio or the background cannot be read, or has no audio (video) stream.
    rewrite.errors.NoFaceError
        No usable face in the background footage.
    rewrite.errors.UserError
        An unknown ``debug`` kind.

    Examples
    --------
    After :func:`rewrite.timing.plan` (``subject``, ``mouths`` as there):

    >>> from rewrite.composite import render
    >>> render(subject, mouths, "new.wav", "dub.mp4")  # doctest: +SKIP
    {}
    >>> render(subject, mouths, "new.wav", "dub.mp4", debug=["side_by_side"])  # doctest: +SKIP
    {'side_by_side.mp4': PosixPath('dub.side_by_side.mp4')}
    """
    out_path = Path(out_path)
    paths = debug_paths(out_path, debug)
    fps = float(plan.fps)
    n_out = frames_needed(audio_duration(audio), fps)
    sources, weights = _fit_plan(plan, n_out)
    tracks = [subject.track(v) for v in range(len(subject.videos))]
    library = subject_library(subject, tracks, sources)
    chosen = background if isinstance(background, Background) else pick_background(subject, background, n_out, fps,
                                                                                   progress, person=person)
    width, height = chosen.footage.track.width, chosen.footage.track.height
    audio_input = audio if isinstance(audio, tuple) else Path(audio)
    report(progress, "render", 0.0)
    with (VideoWriter(out_path, fps, width, height, audio=audio_input, crf=OUTPUT_CRF,
                      x264_params=OUTPUT_X264_PARAMS) as writer,
          DebugOutputs(paths, fps, width, height, n_out, audio_input) as outputs):
        prepared = prepare(chosen, library, sources, weights)
        if report_to is not None:
            report_to.update(prepared.report())
        if paths:  # the debug views need the BGR frames
            frames = render_frames(chosen, library, sources, weights, prepared=prepared, progress=progress)
            for n, (original, result, composite) in enumerate(frames):
                writer.write(result)
                outputs.add(n, original, result, composite)
        else:
            write_rendered(writer, chosen, library, sources, weights, prepared=prepared, progress=progress)
    report(progress, "render", 1.0)
    return {f"{kind}{path.suffix}": path for kind, path in paths.items()}


def pick_background(subject: Subject, background: str | Path | Footage | None, n_out: int, fps: float,
                    progress: ProgressFn | None = None, stage: str = "render", person: Person = "auto") -> Background:
    """The background frames of ``n_out`` output frames at ``fps``: the user's video (tracked,
    following ``person``, reported under ``stage``), or the best stretch of the subject's footage."""
    if background is None:
        return choose_background(subject_footage(subject, [subject.track(v) for v in range(len(subject.videos))]),
                                 n_out, fps)
    footage = (background if isinstance(background, Footage)
               else track_background(Path(background), progress, stage, person))
    return user_background(footage, n_out, fps)


def selection_pose(subject: Subject, background: Background, bounds: np.ndarray, fps: float) -> Pose:
    """What :func:`rewrite.select.select` needs to prefer clips seen as the background is.

    ``bounds`` are the target phone timeline's boundaries (seconds). At each of
    ``rewrite.select.POSE_SAMPLES`` relative positions of a target phone, the yaw of the
    background frame shown then (NaN without a face) and of every clip's frame at the same
    relative position of its centre phone (the nearer of the two the time alignment shows there:
    ``rewrite.timing``), so that the pose term sees a head that turns during a long position.
    """
    from rewrite.select import POSE_SAMPLES, Pose  # noqa: PLC0415  (selection need not load with compositing)
    from rewrite.subject.clips import sample_positions  # noqa: PLC0415
    from rewrite.timing import CENTRE, shown_frames  # noqa: PLC0415

    u = sample_positions(POSE_SAMPLES)
    track = background.footage.track
    shown = background.frames
    present = track.present[shown]
    yaw = np.full(len(shown), np.nan)
    yaw[present] = plausible.yaw(track.landmarks[shown[present]])
    bounds = np.asarray(bounds, np.float64)
    times = bounds[:-1, None] + u * np.diff(bounds)[:, None]
    target = yaw[np.clip(np.floor(times * fps).astype(np.int64), 0, len(shown) - 1)]
    every_clip = np.arange(len(subject.clips.video))[:, None]
    first, second, weight = shown_frames(subject, subject.frames.shots(), every_clip, CENTRE, u)
    nearer = np.where(weight < 0.5, first, second)
    frames, inverse = np.unique(nearer, return_inverse=True)
    frame_yaw = np.where(subject.frames.present[frames], plausible.yaw(np.asarray(subject.landmarks[frames])), 0.0)
    return Pose(target, frame_yaw[inverse.reshape(nearer.shape)])


def _fit_plan(plan: MouthPlan, n_out: int) -> tuple[np.ndarray, np.ndarray]:
    """The plan's sources and weights for exactly ``n_out`` frames (its last row repeats if short)."""
    rows = np.minimum(np.arange(n_out), len(plan.sources) - 1)
    return np.asarray(plan.sources)[rows], np.asarray(plan.weights, np.float32)[rows]


def track_background(path: Path, progress: ProgressFn | None = None, stage: str = "render",
                     person: Person = "auto") -> Footage:
    """Track the user's background video, following ``person`` (reported as the first half of ``stage``)."""
    def tracking(_: str, fraction: float) -> None:
        report(progress, stage, 0.5 * fraction)

    return Footage(path, track_video(path, person=person, progress=tracking if progress else None))


def subject_footage(subject: Subject, tracks: Sequence[FaceTrack]) -> list[Footage]:
    """The subject's source videos with their face tracks, as background candidates."""
    return [Footage(subject.footage(v), track) for v, track in enumerate(tracks)]


def subject_library(subject: Subject, tracks: Sequence[FaceTrack], frames: np.ndarray) -> MouthLibrary:
    """The subject's mouths, landmarks and poses of the global ``frames`` a plan shows."""
    return library_from_tracks(subject.mouth_crops, tracks, subject.video_offsets, frames)
