"""Per-frame face track of a video: landmarks, head pose M, lip shape, and why frames are unusable.

One decoding pass follows one person: BlazeFace finds the faces at the start of each shot (or
when the track is lost), the face mesh runs every frame on a crop predicted from the previous
frames' landmarks, and the detector runs again only when the mesh's face-presence score drops.
The raw landmarks are then smoothed (:mod:`rewrite.face.smooth`, no lag), M is fitted to the
smoothed stable points and the lip shape measured in reference space. Mouth images are warped
during the pass with the raw M and moved onto the final M afterwards (:func:`write_mouth_images`).

Frames are never guessed: a frame without a usable face of the followed person gets a
:class:`Status` saying why, ``present`` False, zero landmarks and M, and no mouth image.

The result, :class:`~rewrite.face.facetrack.FaceTrack`, and its files are in
:mod:`rewrite.face.facetrack`; the rule of whose face to follow in :mod:`rewrite.face.person`.
"""

from __future__ import annotations

import itertools
import math
import queue
import tempfile
import threading
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import cv2
import numpy as np

from rewrite.errors import NoFaceError
from rewrite.face import reference, smooth
from rewrite.face.detect import Detection, FaceDetector
from rewrite.face.facetrack import FaceTrack, Status
from rewrite.face.lips import MOUTH_POINTS, lip_geometry, mouth_appearance
from rewrite.face.mesh import FaceMesh, Roi, roi_from_detection, roi_from_landmarks
from rewrite.face.person import Person, PersonAt, choose_person, parse_person, person_text
from rewrite.face.smooth import smooth_runs
from rewrite.media import VideoReader
from rewrite.progress import ProgressFn, report

PRESENCE_THRESHOLD = 0.5
"""Mesh face-presence probability below which the crop is considered lost (MediaPipe's value)."""
MAX_YAW_DEGREES = 35.0
"""Frames whose head is turned further than this are flagged :attr:`Status.PROFILE`."""
OCCLUDED_CONTRAST = 0.4
"""A frame whose lip/skin contrast is below this fraction of the video's median is OCCLUDED."""
CUT_THRESHOLD = 0.06
"""Mean absolute difference of consecutive frames' thumbnails that marks a shot cut."""


# -- per-frame geometry --------------------------------------------------------------------------

def eye_distance(landmarks: np.ndarray) -> np.ndarray:
    """Inter-ocular distance (between eye centres) in pixels, for (..., 468, 2) landmarks."""
    (r0, r1), (l0, l1) = reference.EYES
    right = (landmarks[..., r0, :] + landmarks[..., r1, :]) / 2
    left = (landmarks[..., l0, :] + landmarks[..., l1, :]) / 2
    return np.linalg.norm(left - right, axis=-1)


def yaw_degrees(landmarks: np.ndarray) -> float:
    """Head turn (yaw) estimated from where the nose tip sits between the outer eye corners.

    On the canonical face the nose tip is 4.3 cm in front of the eye corners, which are 4.45 cm
    either side of it; turning by ``yaw`` moves the nose towards one corner, and
    ``tan(yaw) = 1.03 (d_left - d_right) / (d_left + d_right)`` for the distances ``d`` from the
    nose tip to each outer corner along the eye line. Positive: the nose is nearer the image's
    right-hand eye corner.
    """
    a, b, nose = landmarks[33].astype(np.float64), landmarks[263].astype(np.float64), landmarks[1].astype(np.float64)
    axis = (b - a) / max(np.linalg.norm(b - a), 1e-9)
    d_left, d_right = float((nose - a) @ axis), float((b - nose) @ axis)
    return math.degrees(math.atan(1.0325 * (d_left - d_right) / max(d_left + d_right, 1e-9)))


class ShotCutDetector:
    """Flags a frame whose coarse picture differs sharply from the previous frame's.

    The picture is a 32x18 grey thumbnail; a cut is a mean absolute difference above
    ``threshold`` (fraction of full scale). Consecutive frames of a talking head differ by about
    0.002, two GRID clips of the same studio set by 0.01, a cut from a wide shot to a close-up by
    0.1. A fast pan can exceed the threshold too, which only costs a re-detection.
    """

    def __init__(self, threshold: float = CUT_THRESHOLD) -> None:
        self.threshold = threshold
        self._previous: np.ndarray | None = None

    def is_cut(self, frame_bgr: np.ndarray) -> bool:
        grey = cv2.cvtColor(cv2.resize(frame_bgr, (128, 72), interpolation=cv2.INTER_NEAREST), cv2.COLOR_BGR2GRAY)
        thumb = cv2.resize(grey, (32, 18), interpolation=cv2.INTER_AREA).astype(np.float32) / 255
        previous, self._previous = self._previous, thumb
        return previous is not None and float(np.abs(thumb - previous).mean()) > self.threshold




def check_person_at(track: FaceTrack, person: Person, start: float, path: str | Path) -> None:
    """Refuse a track whose face does not cover the :class:`PersonAt` point at its time.

    Tracks starting at ``start`` seconds; a point read outside the tracked span is not checked.
    """
    if not isinstance(person, PersonAt):
        return
    frame = round((person.t - start) * track.fps)
    if not 0 <= frame < len(track):
        return
    points = track.landmarks[frame]
    lo, hi = points.min(axis=0), points.max(axis=0)
    if not track.present[frame] or not (lo[0] <= person.x <= hi[0] and lo[1] <= person.y <= hi[1]):
        raise NoFaceError(f"{path}: at {person.t:g} s the face followed for --person {person_text(person)} does not "
                          "cover that point (or no usable face is there); give a point on the face (pixels of "
                          "that frame), or another time")


# -- the tracking pass -------------------------------------------------------------------------

@dataclass
class RawTrack:
    """Unsmoothed per-frame results of the tracking pass (``to_reference``: M of the raw landmarks)."""

    status: np.ndarray
    landmarks: np.ndarray
    score: np.ndarray
    teeth: np.ndarray
    contrast: np.ndarray
    to_reference: np.ndarray


class FaceFollower:
    """Follows one person through a sequence of frames (the tracking pass of :func:`track_video`).

    Parameters
    ----------
    person : Person
        Which face to follow at the start of each shot.
    forget_after : int
        Frames without the followed face after which any face may be chosen again by the
        ``person`` rule (as at a shot cut), instead of only one near where it was last seen.
    """

    def __init__(self, person: Person = "auto", *, forget_after: int = 25) -> None:
        self.detector = FaceDetector()
        self.mesh = FaceMesh()
        self.person = person
        self.cuts = ShotCutDetector()
        self._roi: Roi | None = None        # crop predicted for the next frame
        self._last_centre: np.ndarray | None = None
        self._last_size = 0.0
        self._forget_after = forget_after
        self._missing = 0

    def _find(self, frame: np.ndarray, new_shot: bool) -> tuple[Detection | None, bool]:
        """Detect and pick the followed face; second value: were other faces seen."""
        h, w = frame.shape[:2]
        faces = self.detector.detect(frame)
        if new_shot or self._last_centre is None:
            return choose_person(faces, self.person, w, h), bool(faces)
        near = [f for f in faces if np.linalg.norm(f.centre - self._last_centre) < 0.5 * self._last_size]
        return (min(near, key=lambda f: float(np.linalg.norm(f.centre - self._last_centre))) if near else None,
                bool(faces))

    @property
    def roi(self) -> Roi | None:
        """The crop predicted for the next frame (None: it starts with detection)."""
        return self._roi

    def step(self, frame: np.ndarray, guess: tuple[Roi, np.ndarray, float] | None = None
             ) -> tuple[Status, np.ndarray | None, float]:
        """Landmarks of the followed face in one frame, with the frame's status and mesh score.

        ``guess`` is the mesh already run on this frame with an earlier crop ``(roi, landmarks,
        presence)``; it is used if that crop is nearly the one predicted now (see :func:`follow`).
        """
        cut = self.cuts.is_cut(frame)
        if cut or self._missing >= self._forget_after:
            self._roi, self._last_centre, self._missing = None, None, 0
        landmarks, presence, others = None, 0.0, False
        if self._roi is not None:
            if guess is not None and similar_rois(guess[0], self._roi):
                landmarks, presence = guess[1], guess[2]
            else:
                landmarks, presence = self.mesh.run(frame, self._roi)
        if presence < PRESENCE_THRESHOLD:
            face, others = self._find(frame, new_shot=self._last_centre is None)
            landmarks, presence = self.mesh.run(frame, roi_from_detection(face)) if face is not None else (None, 0.0)
        if landmarks is None or presence < PRESENCE_THRESHOLD:
            self._roi = None
            self._missing += 1
            if landmarks is not None:
                status = Status.UNCERTAIN
            else:
                status = Status.OTHER_PERSON if others else Status.NO_FACE
            return (Status.SHOT_CUT if cut else status), None, presence
        self._roi = roi_from_landmarks(landmarks)
        self._last_centre = np.array([self._roi.cx, self._roi.cy])
        self._last_size = self._roi.size
        self._missing = 0
        if cut:
            return Status.SHOT_CUT, None, presence
        if abs(yaw_degrees(landmarks)) > MAX_YAW_DEGREES:
            return Status.PROFILE, None, presence
        return Status.OK, landmarks, presence


def similar_rois(a: Roi, b: Roi, tolerance: float = 0.05) -> bool:
    """Whether two crops differ by less than ``tolerance`` of their size (and 3 degrees)."""
    return (math.hypot(a.cx - b.cx, a.cy - b.cy) < tolerance * b.size and abs(a.size / b.size - 1) < tolerance
            and abs(a.angle - b.angle) < math.radians(3))


FrameSink = Callable[[np.ndarray, "np.ndarray | None"], None]
"""Called by the tracking pass with each decoded frame and its raw M (None without a face), in order."""


def follow(frames: Iterable[np.ndarray], fps: float, *, person: Person = "auto", frame_count: int = 0,
           mouth_sink: BinaryIO | None = None, frame_sink: FrameSink | None = None,
           progress: ProgressFn | None = None) -> RawTrack:
    """The tracking pass: raw landmarks, status, mesh score, teeth height, lip contrast and M.

    Frames go in pairs so the two CPU cores share the mesh: while this thread runs frame t, a
    helper thread runs frame t+1 on the crop predicted from frame t-1 (the mesh tolerates that:
    its crop is 1.5 times the face). Frame t+1 keeps that result when frame t predicts nearly the
    same crop, and is run again otherwise (after a cut, a re-detection, a fast move). The outcome
    depends only on the frames, not on thread timing.

    With ``mouth_sink``, each frame's mouth image under its raw M (zeros without a face) is
    written there as raw bytes, for :func:`write_mouth_images`; ``frame_sink`` gets each frame
    and its raw M (the subject build cuts its mouth store from them: one decode of the footage).
    """
    follower = FaceFollower(person, forget_after=max(1, round(fps)))
    helper = FaceMesh()
    statuses, landmark_rows, scores, teeth, contrast, matrices = [], [], [], [], [], []
    no_mouth = np.zeros((reference.MOUTH_SIZE[1], reference.MOUTH_SIZE[0], 3), np.uint8)

    def record(frame: np.ndarray, result: tuple[Status, np.ndarray | None, float]) -> None:
        status, landmarks, score = result
        statuses.append(status)
        scores.append(score)
        if landmarks is None:
            landmark_rows.append(np.zeros((468, 2), np.float32))
            matrices.append(np.zeros((3, 3)))
            teeth.append(0.0)
            contrast.append(0.0)
            mouth = no_mouth
        else:
            landmark_rows.append(landmarks)
            matrix = reference.fit_to_reference(landmarks)
            matrices.append(matrix)
            mouth = reference.mouth_image(frame, matrix)
            appearance = mouth_appearance(mouth, reference.apply(matrix, landmarks))
            teeth.append(appearance[0])
            contrast.append(appearance[1])
        if mouth_sink is not None:
            mouth_sink.write(mouth.tobytes())
        if frame_sink is not None:
            frame_sink(frame, None if landmarks is None else matrix)
        if frame_count and len(statuses) % 25 == 0:
            report(progress, "track", 0.95 * len(statuses) / frame_count)

    with ThreadPoolExecutor(max_workers=1) as pool:
        iterator = iter(frames)
        for frame in iterator:
            following = next(iterator, None)
            ahead = None
            if following is not None and follower.roi is not None:
                ahead = (follower.roi, pool.submit(helper.run, following, follower.roi))
            record(frame, follower.step(frame))
            if following is not None:
                guess = (ahead[0], *ahead[1].result()) if ahead is not None else None
                record(following, follower.step(following, guess))
    n = len(statuses)
    return RawTrack(status=np.array(statuses, np.uint8),
                    landmarks=np.array(landmark_rows, np.float32).reshape(n, 468, 2),
                    score=np.array(scores, np.float32), teeth=np.array(teeth, np.float64),
                    contrast=np.array(contrast, np.float64), to_reference=np.array(matrices).reshape(n, 3, 3))


def finish(raw: RawTrack, fps: float, width: int, height: int, *, head: smooth.OneEuro | None = smooth.HEAD,
           lips: smooth.OneEuro | None = smooth.MOUTH, zero_phase: bool = True) -> FaceTrack:
    """Smooth the raw track, fit M per frame and measure the lip shape.

    The head (every point but the lips) is smoothed in image pixels and M fitted to its stable
    points; the lips are mapped to reference space by that M, smoothed there with their own
    lighter setting, measured, and mapped back for the stored landmarks. Frames whose lips
    barely stand out from the skin around them (far less than usual in this video) are
    :attr:`Status.OCCLUDED`. ``head``, ``lips`` and ``zero_phase`` choose the smoothing
    (``None``: none), for measuring it (``python -m bench.face smoothing``).
    """
    status = raw.status.copy()
    found = status == Status.OK
    if found.any():
        status[found & (raw.contrast < OCCLUDED_CONTRAST * np.median(raw.contrast[found]))] = Status.OCCLUDED
    present = status == Status.OK
    n = len(present)
    scale = np.where(present, eye_distance(raw.landmarks), 1.0)
    landmarks = smooth_runs(raw.landmarks, present, fps, head, unit=scale, vector=True, zero_phase=zero_phase)
    matrices = np.zeros((n, 3, 3))
    mouth = np.zeros((n, len(MOUTH_POINTS), 2))
    for i in np.flatnonzero(present):
        matrices[i] = reference.fit_to_reference(landmarks[i])
        mouth[i] = reference.apply(matrices[i], raw.landmarks[i, MOUTH_POINTS])
    mouth = smooth_runs(mouth, present, fps, lips, unit=reference.REFERENCE_IOD, vector=True, zero_phase=zero_phase)
    teeth = smooth_runs(raw.teeth, present, fps, lips, zero_phase=zero_phase)
    lip = np.zeros((n, 4))
    points = np.zeros((468, 2))
    for i in np.flatnonzero(present):
        points[MOUTH_POINTS] = mouth[i]
        lip[i, :3] = lip_geometry(points)
        lip[i, 3] = teeth[i]
        landmarks[i, MOUTH_POINTS] = reference.apply(np.linalg.inv(matrices[i]), mouth[i])
    landmarks[~present] = 0
    return FaceTrack(fps=fps, width=width, height=height, present=present, status=status,
                     landmarks=landmarks.astype(np.float32), to_reference=matrices.astype(np.float32),
                     lip=lip.astype(np.float32), score=raw.score)


def write_mouth_images(raw_mouths: str | Path, raw: RawTrack, track: FaceTrack, path: str | Path) -> Path:
    """The final mouth images, ``.npy`` (N, H, W, 3) uint8, from those made under the raw M.

    The tracking pass warped each frame's mouth with M of its unsmoothed landmarks (it has the
    frame then; the smoothed M needs the whole video). Here each is moved by the small map from
    the raw to the final M (typically half a pixel) with bicubic interpolation, instead of decoding
    the video a second time: measured against warping the frame directly with the final M, 52 dB
    PSNR and 99.8 % of the sharpness on 720p GRID footage. The few border pixels the shift
    uncovers repeat their neighbours (they lie outside any compositing mask). Frames without a
    usable face are zeros.
    """
    width, height = reference.MOUTH_SIZE
    shape = (len(track), height, width, 3)
    source = np.memmap(raw_mouths, dtype=np.uint8, mode="r", shape=shape)
    out = np.lib.format.open_memmap(Path(path), mode="w+", dtype=np.uint8, shape=shape)  # zeros when new

    def move(frames: np.ndarray) -> None:
        for i in frames:
            final = reference.to_mouth(track.to_reference[i].astype(np.float64))
            shift = final @ np.linalg.inv(reference.to_mouth(raw.to_reference[i]))
            out[i] = cv2.warpAffine(source[i], shift[:2], (width, height), flags=cv2.INTER_CUBIC,
                                    borderMode=cv2.BORDER_REPLICATE)

    with ThreadPoolExecutor(max_workers=2) as pool:  # OpenCV's bicubic warp is slow; use both cores
        list(pool.map(move, np.array_split(np.flatnonzero(track.present), 8)))
    out.flush()  # both maps close when this frame ends (nothing else holds them)
    return Path(path)


def prefetch(frames: Iterable[np.ndarray], depth: int = 4) -> Iterator[np.ndarray]:
    """Iterate ``frames`` produced on a background thread, so decoding overlaps the face work.

    FFmpeg's decoder and OpenCV's networks release the GIL, so on two cores decoding the next
    frames runs beside the mesh of this one. Errors raised while decoding are re-raised here.
    """
    items: queue.Queue = queue.Queue(maxsize=depth)
    done = object()
    stop = threading.Event()

    def produce() -> None:
        try:
            for frame in frames:
                if stop.is_set():
                    return
                items.put(frame)
            items.put(done)
        except BaseException as error:  # handed to the consumer
            items.put(error)

    worker = threading.Thread(target=produce, daemon=True)
    worker.start()
    try:
        while True:
            item = items.get()
            if item is done:
                return
            if isinstance(item, BaseException):
                raise item
            yield item
    finally:
        stop.set()
        while worker.is_alive():
            try:
                items.get_nowait()
            except queue.Empty:
                worker.join(0.01)


@contextmanager
def single_threaded_opencv() -> Iterator[None]:
    """Run OpenCV on one thread inside the block (restored after).

    The small mesh network gains nothing from OpenCV's own threads (measured: slightly slower),
    while :func:`follow` and :func:`prefetch` already keep both cores busy with a second mesh
    and the decoder; OpenCV's worker threads would only compete with them. The setting is
    process-wide, so other threads' OpenCV calls run single-threaded meanwhile.
    """
    previous = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        yield
    finally:
        cv2.setNumThreads(previous)


def describe_ranges(ranges: list[tuple[int, int, Status]], limit: int = 6) -> str:
    """``"frames 0-74 (NO_FACE), 80 (PROFILE)"`` for the first ``limit`` ranges."""
    parts = [(f"{a}-{b}" if b > a else f"{a}") + f" ({s.name.lower().replace('_', ' ')})" for a, b, s in ranges[:limit]]
    more = f" and {len(ranges) - limit} more" if len(ranges) > limit else ""
    return "frames " + ", ".join(parts) + more


def track_video(path: str | Path, *, mouth_images: str | Path | None = None, person: Person = "auto",
                start: float = 0.0, frames: int | None = None, frame_sink: FrameSink | None = None,
                progress: ProgressFn | None = None) -> FaceTrack:
    """The face track of a video file.

    Parameters
    ----------
    path : str or Path
        The footage (any format :class:`rewrite.media.VideoReader` reads).
    mouth_images : str or Path, optional
        Where to write the pose-normalised mouth images of every frame, an ``.npy`` of shape
        ``(N, MOUTH_SIZE[1], MOUTH_SIZE[0], 3)`` uint8 (zeros where no face); memory-mappable.
    person : Person
        Which face to follow when several are visible.
    start, frames : float, int, optional
        Track only ``frames`` frames from ``start`` seconds (a window of a long edit); frame 0 of
        the track is the frame at ``start``.
    frame_sink : FrameSink, optional
        Called with every decoded frame and its raw (unsmoothed) M, or None without a face.
    progress : ProgressFn, optional
        Called with ``("track", fraction)``.

    Returns
    -------
    FaceTrack
        One entry per frame: landmarks, the head-pose fit M (``to_reference``), lip measures and a
        :class:`Status`; ``present`` marks the frames with a usable face.

    Raises
    ------
    NoFaceError
        No frame has a usable face (the message names the frames and why).
    rewrite.errors.MediaError
        The file cannot be read as video.

    Examples
    --------
    >>> from rewrite.face import track_video
    >>> from rewrite.resources import sample_dir
    >>> track = track_video(sample_dir() / "grid_s1" / "video" / "bbaf2n.mp4", frames=5)
    >>> len(track), track.summary(), track.to_reference.shape
    (5, {'OK': 5}, (5, 3, 3))
    """
    if isinstance(person, str):
        person = parse_person(person)
    report(progress, "track", 0.0)
    with single_threaded_opencv(), ExitStack() as scratch:
        sink = None
        if mouth_images is not None:
            folder = Path(mouth_images).resolve().parent
            folder.mkdir(parents=True, exist_ok=True)
            sink = scratch.enter_context(tempfile.NamedTemporaryFile(dir=folder, suffix=".mouths.tmp"))
        with VideoReader(path, start=start) as reader:
            count = reader.frame_count if frames is None else min(frames, reader.frame_count)
            raw = follow(prefetch(itertools.islice(reader, count)), reader.fps, person=person, frame_count=count,
                         mouth_sink=sink, frame_sink=frame_sink, progress=progress)
            fps, width, height = reader.fps, reader.width, reader.height
        track = finish(raw, fps, width, height)
        if not track.present.any():
            if isinstance(person, int) and np.any(track.status == Status.OTHER_PERSON):
                what_to_do = (f"faces were seen, but never a face number {person} (counted from the left, from 0): "
                              "choose a smaller index, or 'auto'")
            else:
                what_to_do = "give footage where the speaker's face is visible and roughly frontal"
            raise NoFaceError(f"{path}: no usable face in any of its {len(track)} frames "
                              f"({describe_ranges(track.unusable_ranges())}); {what_to_do}")
        check_person_at(track, person, start, path)
        if sink is not None:
            sink.flush()
            write_mouth_images(sink.name, raw, track, mouth_images)
    report(progress, "track", 1.0)
    return track
