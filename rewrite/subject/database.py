"""The subject database: a person's footage cut into triphone clips, on disk (docs/subject-format.md).

A subject directory holds copies of the source footage (the compositing stage needs their frames
as backgrounds), per video the segmentation and the face track, the pose-normalised mouth images
as ``.npy`` files that are memory-mapped rather than read, and one *index* file with the two tables
selection, time alignment and compositing work on:

* the frame table: per global frame (all videos' frames numbered one after another) its video,
  face presence, unusable-frame status, lip vector, transform to the reference face and mesh
  score; the frames' landmarks sit beside it in one memory-mapped ``.npy``, so a dub reads the
  face track of every frame it needs without opening a file per video;
* the clip table: per triphone clip its video, phone context, viseme classes, phone boundaries
  in frames, frame range, lip samples and whether every frame of it has a usable face.

``subject.json`` names the index and landmark files of the current generation; it is replaced last
and atomically, so a build or an append that stops half-way leaves the previous subject intact.
"""

from __future__ import annotations

import fcntl
import hashlib
import json
import os
import re
import shutil
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Self

import numpy as np

from rewrite import __version__
from rewrite.audio.segmentation import Segmentation
from rewrite.errors import NoVideoStreamError, SubjectError, UserError
from rewrite.outputs import atomic_output
from rewrite.progress import ProgressFn, report
from rewrite.subject.clips import SAMPLES_PER_PHONE, clip_bounds, clip_sample_lips, contexts, phone_timeline
from rewrite.subject.visemes import PHONES, VISEME_NUMBER

if TYPE_CHECKING:  # the face stage (mediapipe, cv2) loads only when a track is needed
    from rewrite.face import FaceTrack

FORMAT = "video-rewrite-subject"
VERSION = 2
"""Format version; :meth:`Subject.load` refuses any other (reindex or rebuild the subject).
Version 2 added the frames' transforms, scores and landmarks (version 1 kept them per video only)."""

MANIFEST = "subject.json"


@dataclass(frozen=True)
class SubjectVideo:
    """One source video of a subject. Paths are relative to the subject directory."""

    id: str
    source: str
    sha256: str
    fps: float
    width: int
    height: int
    frames: int
    offset: int
    duration: float
    transcript: str | None
    footage: str
    segmentation: str
    track: str
    mouths: str


@dataclass(frozen=True)
class _Table:
    """Columns of equal length, saved in the index as ``<prefix>_<column>`` arrays."""

    video: np.ndarray

    def __len__(self) -> int:
        return len(self.video)

    @classmethod
    def concat(cls, tables: Sequence[Self]) -> Self:
        """The tables one after the other (videos appended to a subject)."""
        return cls(**{n: np.concatenate([getattr(t, n) for t in tables]) for n in cls.__dataclass_fields__})

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], prefix: str) -> Self:
        """The table from the index's ``<prefix>_<column>`` arrays."""
        return cls(**{n: arrays[f"{prefix}_{n}"] for n in cls.__dataclass_fields__})

    def arrays(self, prefix: str) -> dict[str, np.ndarray]:
        """The columns as the index stores them, ``<prefix>_<column>``."""
        return {f"{prefix}_{n}": getattr(self, n) for n in self.__dataclass_fields__}


@dataclass(frozen=True)
class FrameTable(_Table):
    """Per global frame, the face track of the subject's footage (less the landmarks, which
    :attr:`Subject.landmarks` memory-maps).

    Attributes
    ----------
    video
        ``int32[N]`` index into ``Subject.videos``.
    present
        ``bool[N]``: the frame has a usable face.
    status
        ``uint8[N]``: :class:`rewrite.face.Status` (why a frame is unusable).
    lip
        ``float32[N, 4]`` lip vector (:attr:`rewrite.face.FaceTrack.lip`).
    to_reference
        ``float32[N, 3, 3]`` transform from image pixels to the reference face (zeros without a face).
    score
        ``float32[N]`` face-mesh confidence.
    """

    present: np.ndarray
    status: np.ndarray
    lip: np.ndarray
    to_reference: np.ndarray
    score: np.ndarray


@dataclass(frozen=True)
class ClipTable(_Table):
    """Per triphone clip (``C`` rows, ordered by video, then by phone).

    Attributes
    ----------
    video
        ``int32[C]`` index into ``Subject.videos``.
    position
        ``int32[C]`` index of the centre phone in its video's phone timeline.
    phones
        ``int8[C, 5]`` indices into :data:`rewrite.subject.visemes.PHONES`: the original context
        (left2, left, centre, right, right2), ``sil`` beyond the ends of the video.
    visemes
        ``int8[C, 5]`` viseme class numbers (1-26) of the same five phones.
    bounds
        ``float32[C, 4]`` start of the left phone, start and end of the centre phone, end of the
        right phone, in fractional frames of the clip's own video (``seconds * fps``).
    frames
        ``int64[C, 2]`` global frame range ``[first, stop)`` the clip spans.
    lip
        ``float32[C, 3, S, 4]`` lip vectors sampled ``S`` times in each of the three phones
        (what D_s compares; :func:`rewrite.subject.clips.clip_sample_lips`).
    usable
        ``bool[C]``: every frame of the clip has a usable face.
    """

    position: np.ndarray
    phones: np.ndarray
    visemes: np.ndarray
    bounds: np.ndarray
    frames: np.ndarray
    lip: np.ndarray
    usable: np.ndarray

    def name(self, clip: int) -> str:
        """The clip's triphone, ``"T-IY-P"`` style."""
        return "-".join(PHONES[p] for p in self.phones[clip, 1:4])

    def successors(self) -> np.ndarray:
        """``int64[C]``: the next clip of the same video (its natural continuation), or -1."""
        nxt = np.arange(1, len(self) + 1, dtype=np.int64)
        same = np.zeros(len(self), dtype=bool)
        same[:-1] = self.video[1:] == self.video[:-1]
        return np.where(same, nxt, -1)


def video_clips(segmentation: Segmentation, fps: float, present: np.ndarray, lip: np.ndarray,
                *, video: int, offset: int) -> ClipTable:
    """The clip table of one video: one clip per phone of its timeline.

    Parameters
    ----------
    segmentation
        The video's phones.
    fps
        The video's frame rate.
    present, lip
        The video's per-frame face presence ``bool[N]`` and lip vectors ``float[N, 4]``.
    video, offset
        The video's index in the subject and the global number of its first frame.
    """
    timeline = phone_timeline(segmentation)
    n_frames = len(present)
    bounds = clip_bounds(timeline.bounds) * fps
    first = np.clip(np.floor(bounds[:, 0]), 0, n_frames - 1).astype(np.int64)
    stop = np.clip(np.ceil(bounds[:, 3]), first + 1, n_frames).astype(np.int64)
    missing = np.concatenate([[0], np.cumsum(~present)])
    usable = (missing[stop] - missing[first]) == 0
    phones = contexts(timeline.labels)
    n = len(timeline)
    return ClipTable(
        video=np.full(n, video, dtype=np.int32),
        position=np.arange(n, dtype=np.int32),
        phones=phones,
        visemes=VISEME_NUMBER[phones],
        bounds=bounds.astype(np.float32),
        frames=np.stack([first, stop], axis=1) + offset,
        lip=clip_sample_lips(bounds, np.nan_to_num(lip)),
        usable=usable,
    )


@dataclass
class Subject:
    """A loaded subject directory (:meth:`load`); mouth images and landmarks are memory-mapped."""

    root: Path
    videos: list[SubjectVideo]
    frames: FrameTable
    clips: ClipTable
    mouth_shape: tuple[int, int, int]
    lip_scale: np.ndarray
    generation: int
    created_with: str
    landmarks_file: str
    warnings: list[str] = field(default_factory=list)
    _maps: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    # ------------------------------------------------------------------ reading

    @classmethod
    def load(cls, directory: str | Path) -> Subject:
        """Open a subject directory written by :func:`build`.

        Raises
        ------
        SubjectError
            When the directory or its manifest is missing, of another format or version, or damaged.
        """
        root = Path(directory)
        manifest = _read_manifest(root)
        try:
            with np.load(root / manifest["index"]) as data:
                arrays = {k: data[k] for k in data.files}
            frames = FrameTable.from_arrays(arrays, "frame")
            clips = ClipTable.from_arrays(arrays, "clip")
            videos = [SubjectVideo(**v) for v in manifest["videos"]]
        except (OSError, KeyError, TypeError, ValueError) as exc:
            raise SubjectError(f"{root}: the subject's index {manifest['index']} is damaged ({exc}); "
                               f"rebuild it with 'rewrite subject reindex {root}'") from None
        subject = cls(root=root, videos=videos, frames=frames, clips=clips,
                      mouth_shape=tuple(manifest["mouth_shape"]),
                      lip_scale=np.asarray(manifest["lip_scale"], dtype=np.float32),
                      generation=int(manifest["generation"]), created_with=manifest.get("created_with", "?"),
                      landmarks_file=manifest["landmarks"], warnings=list(manifest.get("warnings", [])))
        if subject.landmarks.shape[:1] != (len(frames),):  # mapped now: it outlives a later generation's clean-up
            raise SubjectError(f"{subject.path(subject.landmarks_file)}: has {len(subject.landmarks)} frames, the index "
                               f"{len(frames)}; rebuild it from the face tracks with 'rewrite subject reindex {root}'")
        return subject

    @cached_property
    def video_offsets(self) -> np.ndarray:
        """``int64[V]`` global number of each video's first frame."""
        return np.array([v.offset for v in self.videos], dtype=np.int64)

    @cached_property
    def video_fps(self) -> np.ndarray:
        """``float64[V]`` frame rate of each video."""
        return np.array([v.fps for v in self.videos], dtype=np.float64)

    @cached_property
    def video_frames(self) -> np.ndarray:
        """``int64[V]`` frames per video."""
        return np.array([v.frames for v in self.videos], dtype=np.int64)

    def path(self, relative: str) -> Path:
        return self.root / relative

    def _map(self, relative: str, remedy: str) -> np.ndarray:
        """The ``.npy`` file ``relative`` memory-mapped (once); ``remedy`` says how to repair it."""
        if relative not in self._maps:
            try:
                self._maps[relative] = np.load(self.path(relative), mmap_mode="r")
            except (OSError, ValueError) as exc:
                raise SubjectError(f"{self.path(relative)}: missing or damaged ({exc}); {remedy}") from None
        return self._maps[relative]

    @property
    def landmarks(self) -> np.ndarray:
        """``float32[N, 468, 2]`` face-mesh landmarks of every global frame in image pixels
        (memory-mapped, zeros without a face)."""
        return self._map(self.landmarks_file, f"rebuild it from the face tracks with 'rewrite subject reindex {self.root}'")

    def mouths(self, video: int) -> np.ndarray:
        """The mouth images of one video, ``uint8[N, H, W, 3]`` memory-mapped (read on access)."""
        return self._map(self.videos[video].mouths, "rebuild the subject from its footage with 'rewrite subject build'")

    def mouth_images(self, frames: np.ndarray) -> np.ndarray:
        """Mouth images of global frames ``int[...]``, as ``uint8[..., H, W, 3]`` (a copy)."""
        frames = np.asarray(frames, dtype=np.int64)
        flat = frames.ravel()
        out = np.empty((len(flat), *self.mouth_shape), dtype=np.uint8)
        videos = self.frames.video[flat]
        for v in np.unique(videos):
            rows = np.flatnonzero(videos == v)
            out[rows] = self.mouths(int(v))[flat[rows] - self.videos[v].offset]
        return out.reshape(*frames.shape, *self.mouth_shape)

    def track(self, video: int) -> FaceTrack:
        """The :class:`rewrite.face.FaceTrack` of one video, a view of the frame table (its
        landmarks stay memory-mapped), so asking for every video's track reads no file."""
        from rewrite.face import FaceTrack

        v = self.videos[video]
        rows = slice(v.offset, v.offset + v.frames)
        f = self.frames
        return FaceTrack(fps=v.fps, width=v.width, height=v.height, present=f.present[rows], status=f.status[rows],
                         landmarks=self.landmarks[rows], to_reference=f.to_reference[rows], lip=f.lip[rows],
                         score=f.score[rows])

    def segmentation(self, video: int) -> Segmentation:
        """The :class:`~rewrite.audio.segmentation.Segmentation` of one video."""
        from rewrite.audio.segmentation import read

        return read(self.path(self.videos[video].segmentation))

    def footage(self, video: int) -> Path:
        """The subject's copy of one source video."""
        return self.path(self.videos[video].footage)


# ---------------------------------------------------------------------------------- manifest

def _read_manifest(root: Path, *, check_version: bool = True) -> dict:
    """The manifest of ``root``, checked; ``check_version=False`` accepts any version's (for a
    re-index, which needs only the video records)."""
    if root.exists() and not root.is_dir():
        raise SubjectError(f"{root}: is a file, not a subject directory; give the directory that "
                           "'rewrite subject build VIDEO -o DIR' made")
    if not root.is_dir():
        raise SubjectError(f"{root}: no such subject directory; build one with 'rewrite subject build VIDEO -o {root}'")
    path = root / MANIFEST
    if not path.is_file():
        raise SubjectError(f"{root}: not a subject directory (no {MANIFEST}); build one with 'rewrite subject build VIDEO -o {root}'")
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SubjectError(f"{path}: unreadable ({exc}); rebuild the subject") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise SubjectError(f"{path}: not a video-rewrite subject manifest; build one with 'rewrite subject build'")
    version = manifest.get("version")
    if check_version and version != VERSION:
        raise SubjectError(f"{root}: subject format version {version} is not supported by this video-rewrite "
                           f"(it reads version {VERSION}); bring it up to date with 'rewrite subject reindex {root}' "
                           "(no tracking again), or rebuild it from its footage with 'rewrite subject build'")
    needed = ("index", "landmarks", "videos", "mouth_shape", "lip_scale", "generation") if check_version else ("videos", "generation")
    for key in needed:
        if key not in manifest:
            raise SubjectError(f"{path}: the manifest lacks {key!r}; rebuild the subject")
    return manifest


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _unique_id(stem: str, taken: set[str]) -> str:
    base = re.sub(r"[^A-Za-z0-9._-]+", "_", stem).strip("._") or "video"
    candidate, k = base, 2
    while candidate in taken:
        candidate, k = f"{base}-{k}", k + 1
    return candidate


# ---------------------------------------------------------------------------------- build

@dataclass
class _Pending:
    """A video being added: what the segment and track stages produce for it."""

    source: Path
    id: str
    sha256: str
    transcript: str | None
    segmentation: Segmentation | None = None
    track: FaceTrack | None = None
    alignment: Path | None = None   # a given alignment file, used instead of aligning

    def files(self, root: Path) -> dict[str, Path]:
        return {"segmentation": root / "segmentation" / f"{self.id}.json",
                "mouths": root / "mouths" / f"{self.id}.npy",
                "track": root / "tracks" / f"{self.id}.npz",
                "footage": root / "footage" / f"{self.id}{self.source.suffix.lower()}"}


def _segment_video(source: Path, transcript: str | None, alignment: Path | None, out: Path) -> Segmentation:
    """Stage ``segment`` for one video (a process-pool job): phones of its soundtrack (or its
    given alignment, checked against the soundtrack), saved."""
    from rewrite.audio import read_alignment, segment

    segmentation = read_alignment(alignment, source) if alignment is not None else segment(source, transcript)
    segmentation.write(out)
    return segmentation


def _track_video(source: Path, files: dict[str, Path]) -> FaceTrack:
    """Stage ``track`` for one video (a process-pool job): face track and mouth images, saved,
    and the footage copied."""
    from rewrite.face import track_video

    track = track_video(source, mouth_images=files["mouths"])
    track.save(files["track"])
    shutil.copyfile(source, files["footage"])
    return _stored_track(files["track"])


def _stored_track(path: Path) -> FaceTrack:
    """The face track as stored (landmarks to 0.01 px, lip vectors in float16): the index is
    made from it, so a build and a later re-index of the same files give the same subject."""
    from rewrite.face import FaceTrack

    try:
        return FaceTrack.load(path)
    except UserError as error:
        raise SubjectError(f"{path}: the subject's face track is missing or damaged ({error}); rebuild the subject "
                           "from its footage with 'rewrite subject build'") from None


def _init_worker() -> None:
    """One thread per worker process: the pool already uses every core."""
    import cv2

    cv2.setNumThreads(1)


def _run_stage(stage: str, job, items: list[_Pending], args: list[tuple], workers: int,
               progress: ProgressFn | None, warnings: list[str], failures: list[UserError]) -> list:
    """Run ``job(*args[i])`` for every item, in a process pool when ``workers > 1``.

    A :class:`UserError` of one video leaves that video out (noted in ``warnings``) instead of
    failing the whole build; its result is None. Anything else propagates.
    """
    results: list = [None] * len(items)

    def settle(i: int, call) -> None:
        try:
            results[i] = call()
        except UserError as error:
            failures.append(error)
            warnings.append(f"{items[i].source}: left out ({error})")

    report(progress, stage, 0.0)
    if workers <= 1 or len(items) <= 1:
        for i, a in enumerate(args):
            settle(i, lambda: job(*a))
            report(progress, stage, (i + 1) / len(items))
        return results
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    context = multiprocessing.get_context("forkserver")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_init_worker) as pool:
        futures = {pool.submit(job, *a): i for i, a in enumerate(args)}
        try:
            for done, future in enumerate(as_completed(futures), 1):
                settle(futures[future], future.result)
                report(progress, stage, done / len(items))
        except BaseException:
            for future in futures:
                future.cancel()
            raise
    return results


def default_workers() -> int:
    """Worker processes for a build: one per core (``REWRITE_WORKERS`` overrides)."""
    value = os.environ.get("REWRITE_WORKERS")
    return max(1, int(value)) if value and value.isdigit() else max(1, os.cpu_count() or 1)


def build(videos: Sequence[str | Path], out_dir: str | Path, *, transcripts: Sequence[str | None] | None = None,
          alignments: Sequence[str | Path | None] | None = None, append: bool = False, progress: ProgressFn | None = None, workers: int | None = None) -> Subject:
    """Build a subject directory from footage, or add footage to one (``append``).

    Stages reported to ``progress``: ``segment`` (phonemes of each video's audio, forced
    alignment when a transcript is given), ``track`` (face track and mouth images), ``index``
    (clip table, coverage report). Videos are processed in parallel worker processes.

    Parameters
    ----------
    videos
        Video files of the subject talking.
    out_dir
        The subject directory. It must not exist or be empty, unless ``append``.
    transcripts
        One plain-text transcript (or None) per video.
    alignments
        One alignment file (TextGrid/JSON, :func:`rewrite.audio.read_alignment`) or None per
        video: its timing is used instead of aligning the video's soundtrack.
    append
        Add the videos to the subject in ``out_dir`` (created when missing). A video already in
        the subject (same content) is skipped with a warning.
    workers
        Worker processes; None for :func:`default_workers`. They are started by multiprocessing's
        ``forkserver`` method (safe in a threaded program such as the service), which imports the
        main module again: a script calling this with ``workers > 1`` needs the usual
        ``if __name__ == "__main__":`` guard.

    Raises
    ------
    SubjectError
        When ``out_dir`` already holds something else, or none of the videos gives a usable clip.
    rewrite.errors.MediaError
        When a video cannot be read.
    rewrite.errors.UserError
        The first error of a video when every video failed (otherwise failed videos are left out
        and listed in the subject's warnings).
    """
    videos = [Path(v) for v in videos]
    if not videos:
        raise UserError("no videos given; name at least one video of the subject talking")
    if transcripts is None:
        transcripts = [None] * len(videos)
    if len(transcripts) != len(videos):
        raise UserError(f"{len(transcripts)} transcripts for {len(videos)} videos; give one (or None) per video")
    alignments = [None if a is None else Path(a) for a in (alignments or [None] * len(videos))]
    if len(alignments) != len(videos):
        raise UserError(f"{len(alignments)} alignments for {len(videos)} videos; give one (or None) per video")
    transcripts = list(zip(transcripts, alignments))
    root = Path(out_dir)
    if append and (root / MANIFEST).is_file():
        with _exclusive(root):  # a re-index, an upgrade or another append of this subject waits its turn
            return _build(videos, root, transcripts, append, progress, workers)
    return _build(videos, root, transcripts, append, progress, workers)


def _build(videos: list[Path], root: Path, transcripts: Sequence[tuple[str | None, Path | None]], append: bool,
           progress: ProgressFn | None, workers: int | None) -> Subject:
    """:func:`build` after its arguments are checked (an append: under the subject's lock)."""
    from rewrite.media import probe
    from rewrite.subject.report import write_report

    old = _existing(root, append)
    for path in videos:  # fail on unreadable media before any long work
        if probe(path).video is None:
            raise NoVideoStreamError(f"{path}: has no video stream; a subject needs footage of the face")

    warnings: list[str] = []
    known = {v.sha256: v.id for v in old.videos} if old else {}
    taken = set(known.values())
    pending: list[_Pending] = []
    for path, (text, alignment) in zip(videos, transcripts):
        digest = _sha256(path)
        if digest in known:
            warnings.append(f"{path}: already in the subject as {known[digest]!r}; skipped")
            continue
        vid = _unique_id(path.stem, taken)
        taken.add(vid)
        known[digest] = vid
        pending.append(_Pending(path, vid, digest, text.strip() if text and text.strip() else None, alignment=alignment))
    if not pending:
        if old is None:
            raise UserError("every video given is a duplicate of another; nothing to build")
        report(progress, "index", 1.0)
        old.warnings = warnings
        return old

    workers = default_workers() if workers is None else max(1, workers)
    created_dirs = [d for d in (root, *(root / sub for sub in ("footage", "segmentation", "tracks", "mouths")))
                    if not d.exists()]
    for d in created_dirs:
        d.mkdir(parents=True)
    failures: list[UserError] = []
    try:
        segmentations = _run_stage("segment", _segment_video, pending,
                                   [(p.source, p.transcript, p.alignment, p.files(root)["segmentation"]) for p in pending],
                                   workers, progress, warnings, failures)
        for item, segmentation in zip(pending, segmentations):
            item.segmentation = segmentation
        pending = [p for p in pending if p.segmentation is not None]
        tracks = _run_stage("track", _track_video, pending, [(p.source, p.files(root)) for p in pending],
                            workers, progress, warnings, failures)
        for item, track in zip(pending, tracks):
            item.track = track
            if track is None:
                _remove(item.files(root).values())
        pending = [p for p in pending if p.track is not None]
        if not pending:
            raise failures[0]
        report(progress, "index", 0.0)
        subject = _write_index(root, old, pending, warnings)
        write_report(subject)
        report(progress, "index", 1.0)
        return subject
    except BaseException:
        for item in pending:
            _remove(item.files(root).values())
        for d in reversed(created_dirs):
            if d.is_dir() and not any(d.iterdir()):
                d.rmdir()
        raise


def _remove(paths) -> None:
    for path in paths:
        path.unlink(missing_ok=True)


def reindex(directory: str | Path, *, resegment: bool = False, workers: int | None = None,
            progress: ProgressFn | None = None) -> Subject:
    """Rebuild a subject's index (and report) from the files it keeps, without tracking again.

    For a subject made by an older version, of any format version (its index and landmark file
    are rebuilt from the stored segmentations and face tracks: this is how a version-1 subject
    becomes the current version) or, with ``resegment``, to segment the footage copies again
    with the current acoustic models (their stored transcripts are used). Stages ``segment``
    (only with ``resegment``) and ``index``.

    Raises
    ------
    SubjectError
        When the directory is not a readable subject, or a face track it keeps is missing.
    """
    root = Path(directory)
    _read_manifest(root, check_version=False)  # a clear error before the lock file is made
    with _exclusive(root):
        return _reindex(root, resegment=resegment, workers=workers, progress=progress)


@contextmanager
def _exclusive(root: Path) -> Iterator[None]:
    """Hold the subject's re-index lock (``flock`` on ``root/.upgrade.lock``), so that processes
    writing a new generation of the same subject (a re-index, an automatic upgrade, an append) take turns:
    at the same time they would write the same temporary files."""
    try:
        lock = open(root / ".upgrade.lock", "a")
    except OSError as exc:
        raise SubjectError(f"{root}: the subject cannot be written here ({exc.strerror or exc}); copy it to a "
                           "writable place and work on the copy (a subject of an older format version: "
                           "run 'rewrite subject reindex COPY' first)") from None
    with lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
        yield


def _reindex(root: Path, *, resegment: bool, workers: int | None, progress: ProgressFn | None) -> Subject:
    """:func:`reindex` under the lock."""
    from rewrite.subject.report import write_report

    manifest = _read_manifest(root, check_version=False)
    videos = [SubjectVideo(**v) for v in manifest["videos"]]
    items = [_Pending(Path(v.source), v.id, v.sha256, v.transcript) for v in videos]
    warnings: list[str] = []
    if resegment:
        failures: list[UserError] = []
        fresh = _run_stage("segment", _segment_video, items,
                           [(root / v.footage, v.transcript, None, item.files(root)["segmentation"].with_suffix(".new.json"))
                            for v, item in zip(videos, items)],
                           default_workers() if workers is None else max(1, workers), progress, warnings, failures)
    else:
        fresh = [None] * len(items)
    from rewrite.audio.segmentation import read

    for video, item, segmentation in zip(videos, items, fresh):
        stored = root / video.segmentation
        if segmentation is not None:
            item.files(root)["segmentation"].with_suffix(".new.json").replace(stored)
        item.segmentation = segmentation or read(stored)
        item.track = _stored_track(root / video.track)
    report(progress, "index", 0.0)
    subject = _write_index(root, None, items, warnings, replaces=int(manifest["generation"]))
    write_report(subject)
    report(progress, "index", 1.0)
    return subject


def load_or_upgrade(directory: str | Path) -> Subject:
    """:meth:`Subject.load`, first re-indexing a subject of an older format version in place.

    For callers whose users cannot run ``rewrite subject reindex`` themselves (the service's
    stored subjects) or should not have to (``rewrite dub``): the upgrade keeps every file the
    subject holds and takes seconds (no tracking again). Several processes dubbing the same old
    subject at once upgrade it once, one after the other under an exclusive lock on the
    directory; a subject of a *newer* version is left alone (``Subject.load`` says why).

    Raises
    ------
    SubjectError
        When the directory is not a readable subject, or an old one cannot be upgraded (a face
        track it needs is missing, or the directory is read-only).
    """
    root = Path(directory)
    version = _read_manifest(root, check_version=False).get("version")
    if isinstance(version, int) and version < VERSION:
        with _exclusive(root):
            if _read_manifest(root, check_version=False).get("version") != VERSION:  # not done meanwhile
                try:
                    _reindex(root, resegment=False, workers=None, progress=None)
                except SubjectError as exc:  # a file the upgrade needs is missing: say what was being done
                    raise SubjectError(f"upgrading the subject from format version {version} to {VERSION}: {exc}") from None
                except OSError as exc:  # e.g. the disk is full: the old generation is still in place
                    raise SubjectError(f"{root}: upgrading the subject from format version {version} to {VERSION} "
                                       f"failed ({exc}); free the space or fix the cause, then run "
                                       f"'rewrite subject reindex {root}'") from None
    return Subject.load(root)


def _existing(root: Path, append: bool) -> Subject | None:
    """The subject already in ``root`` when appending to it; checks ``root`` may be written."""
    if root.exists() and not root.is_dir():
        raise SubjectError(f"{root}: exists and is not a directory; choose another output directory")
    has_manifest = (root / MANIFEST).is_file()
    if append and has_manifest:
        return Subject.load(root)
    if has_manifest:
        raise SubjectError(f"{root}: already holds a subject; pass --append to add footage to it, "
                           "or choose a new directory")
    if root.is_dir() and any(root.iterdir()):
        raise SubjectError(f"{root}: exists and is not empty (and is not a subject); choose a new or empty directory")
    return None


def _write_index(root: Path, old: Subject | None, pending: list[_Pending], warnings: list[str], *,
                 replaces: int | None = None) -> Subject:
    """Write the next generation's index, landmarks and manifest; returns the loaded subject.

    ``old`` is kept and ``pending`` appended to it; with ``old=None`` the index holds ``pending``
    only, replacing generation ``replaces`` (a re-index) when given.
    """
    videos = list(old.videos) if old else []
    frame_tables = [old.frames] if old else []
    clip_tables = [old.clips] if old else []
    landmark_parts = [old.landmarks] if old else []
    offset = len(old.frames) if old else 0
    mouth_shape = tuple(old.mouth_shape) if old else None
    for item in pending:
        track = item.track
        try:
            mouths = np.load(root / "mouths" / f"{item.id}.npy", mmap_mode="r")
        except (OSError, ValueError) as exc:
            raise SubjectError(f"{root / 'mouths' / f'{item.id}.npy'}: the subject's mouth images are missing or "
                               f"damaged ({exc}); rebuild the subject from its footage") from None
        if mouth_shape is None:
            mouth_shape = tuple(mouths.shape[1:])
        elif tuple(mouths.shape[1:]) != mouth_shape:
            raise SubjectError(f"{item.source}: its mouth images are {mouths.shape[1:]}, the subject's {mouth_shape}; "
                               "the subject was built by another version: rebuild it from all its footage")
        n = len(track.present)
        index = len(videos)
        present = np.asarray(track.present, dtype=bool)
        lip = np.asarray(track.lip, dtype=np.float32)
        videos.append(SubjectVideo(
            id=item.id, source=str(item.source), sha256=item.sha256, fps=float(track.fps),
            width=int(track.width), height=int(track.height), frames=n, offset=offset,
            duration=float(item.segmentation.duration), transcript=item.transcript,
            footage=f"footage/{item.id}{item.source.suffix.lower()}", segmentation=f"segmentation/{item.id}.json",
            track=f"tracks/{item.id}.npz", mouths=f"mouths/{item.id}.npy"))
        frame_tables.append(FrameTable(video=np.full(n, index, dtype=np.int32), present=present,
                                       status=np.asarray(track.status, dtype=np.uint8), lip=lip,
                                       to_reference=np.asarray(track.to_reference, dtype=np.float32),
                                       score=np.asarray(track.score, dtype=np.float32)))
        clip_tables.append(video_clips(item.segmentation, float(track.fps), present, lip, video=index, offset=offset))
        landmark_parts.append(track.landmarks)
        offset += n
    frames = FrameTable.concat(frame_tables)
    clips = ClipTable.concat(clip_tables)
    if not clips.usable.any():
        raise SubjectError("no clip of this footage has a usable face in every frame; use footage where the "
                           "face is visible and frontal")
    lip_scale = _lip_scale(frames)
    previous = old.generation if old else replaces
    generation = previous + 1 if previous else 1
    index_name, landmarks_name = f"index-{generation:04d}.npz", f"landmarks-{generation:04d}.npy"
    written = [root / landmarks_name, root / index_name]
    try:
        _write_landmarks(written[0], landmark_parts)
        with atomic_output(written[1]) as tmp, open(tmp, "wb") as f:
            np.savez(f, **frames.arrays("frame"), **clips.arrays("clip"))
    except BaseException:  # a failed write (a full disk) leaves the old generation and no half-made files
        _remove(written)
        raise
    manifest = {
        "format": FORMAT, "version": VERSION, "generation": generation, "index": index_name,
        "landmarks": landmarks_name, "created_with": f"video-rewrite {__version__}",
        "samples_per_phone": SAMPLES_PER_PHONE, "phones": list(PHONES), "mouth_shape": list(mouth_shape),
        "lip_scale": [float(x) for x in lip_scale], "videos": [asdict(v) for v in videos], "warnings": warnings,
    }
    with atomic_output(root / MANIFEST) as tmp:
        tmp.write_text(json.dumps(manifest, indent=1) + "\n", encoding="utf-8")
    if previous:
        _remove([root / f"index-{previous:04d}.npz", root / f"landmarks-{previous:04d}.npy"])
    return Subject.load(root)


def _write_landmarks(path: Path, parts: list[np.ndarray]) -> None:
    """Concatenate per-video landmark arrays into one ``.npy`` (atomically), part by part, so
    an append copies the old generation's memory map without holding it in memory."""
    with atomic_output(path) as tmp:
        out = np.lib.format.open_memmap(tmp, mode="w+", dtype=np.float32,
                                        shape=(sum(len(p) for p in parts), *parts[0].shape[1:]))
        row = 0
        for part in parts:
            out[row:row + len(part)] = part
            row += len(part)
        out.flush()
        del out


def _lip_scale(frames: FrameTable) -> np.ndarray:
    """Per-component spread of the lip vectors over frames with a face (1 where there is none)."""
    lip = frames.lip[frames.present]
    scale = lip.std(axis=0) if len(lip) > 1 else np.ones(4)
    return np.where(scale > 1e-6, scale, 1.0).astype(np.float32)
