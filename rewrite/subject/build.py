"""Building a subject: the parallel segment and track stages, then the index (docs/subject-format.md).

:func:`build` makes a subject directory from footage or appends footage to one; :func:`reindex`
rebuilds a subject's index (and report) from the files it keeps, and :func:`load_or_upgrade`
re-indexes a subject of an older format version before opening it. Videos are segmented and
tracked in worker processes, both stages at once (:func:`_run_stages`); a video that fails is left
out with a warning.
The tables come from :mod:`rewrite.subject.tables`, the files are written by
:mod:`rewrite.subject.storage`. One module of a little over 500 lines on purpose: the build, the
re-index and the upgrade share the stages and the index writer below, which nothing else uses.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from rewrite.audio import speaker
from rewrite.audio.segmentation import Segmentation
from rewrite.errors import NoVideoStreamError, SubjectError, UserError
from rewrite.progress import ProgressFn, report
from rewrite.subject.mouths import CropGeometry, CropRecorder, write_store
from rewrite.subject.storage import (MANIFEST, VERSION, Subject, exclusive, read_manifest, remove_files,
                                     write_generation)
from rewrite.subject.tables import ClipTable, FrameTable, SubjectVideo, video_clips

if TYPE_CHECKING:  # the face stage (mediapipe, cv2) loads only when a track is needed
    from rewrite.face import FaceTrack
    from rewrite.face.track import Person


def build(videos: Sequence[str | Path], out_dir: str | Path, *, transcripts: Sequence[str | None] | None = None,
          alignments: Sequence[str | Path | None] | None = None, append: bool = False, progress: ProgressFn | None = None,
          workers: int | None = None, person: Person = "auto") -> Subject:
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
    person
        Whose face to follow where several are visible (:data:`rewrite.face.track.Person`).

    Returns
    -------
    Subject
        The subject as written (:meth:`Subject.load` of ``out_dir``); ``warnings`` lists the
        videos skipped or left out.

    Raises
    ------
    SubjectError
        When ``out_dir`` already holds something else, or none of the videos gives a usable clip.
    rewrite.errors.MediaError
        When a video cannot be read.
    rewrite.errors.UserError
        The first error of a video when every video failed (otherwise failed videos are left out
        and listed in the subject's warnings).

    Examples
    --------
    A subject from one bundled GRID clip and its transcript:

    >>> import tempfile
    >>> from pathlib import Path
    >>> from rewrite.resources import sample_dir
    >>> from rewrite.subject import build
    >>> clip = sample_dir() / "grid_s1" / "video" / "bgwb7a.mp4"
    >>> out = Path(tempfile.mkdtemp()) / "subject"
    >>> subject = build([clip], out, transcripts=["bin green with b seven again"], workers=1)
    >>> len(subject.videos), len(subject.frames)
    (1, 75)
    >>> subject.clips.name(1)
    'sil-B-IH'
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
        with exclusive(root):  # a re-index, an upgrade or another append of this subject waits its turn
            return _build(videos, root, transcripts, append, progress, workers, person)
    return _build(videos, root, transcripts, append, progress, workers, person)


def _build(videos: list[Path], root: Path, transcripts: Sequence[tuple[str | None, Path | None]], append: bool,
           progress: ProgressFn | None, workers: int | None, person: Person = "auto") -> Subject:
    """:func:`build` after its arguments are checked (an append: under the subject's lock)."""
    from rewrite.subject.report import write_report

    old = _existing(root, append)
    _check_footage(videos)
    warnings: list[str] = []
    pending = _new_videos(videos, transcripts, old, warnings)
    if not pending:
        if old is None:
            raise UserError("every video given is a duplicate of another; nothing to build")
        report(progress, "index", 1.0)
        old.warnings = warnings
        return old
    workers = default_workers() if workers is None else max(1, workers)
    created_dirs = _make_dirs(root)
    try:
        pending = _segment_and_track(root, pending, workers, progress, warnings, person)
        report(progress, "index", 0.0)
        subject = _write_index(root, old, pending, warnings)
        speaker.write_for_subject(subject)   # the speaker model of all the footage, this generation's
        write_report(subject)
        report(progress, "index", 1.0)
        return subject
    except BaseException:
        _undo(root, pending, created_dirs)
        raise


def _check_footage(videos: list[Path]) -> None:
    """Fail on unreadable media, or a file without a picture, before any long work."""
    from rewrite.media import probe

    for path in videos:
        if probe(path).video is None:
            raise NoVideoStreamError(f"{path}: has no video stream; a subject needs footage of the face")


def _new_videos(videos: list[Path], transcripts: Sequence[tuple[str | None, Path | None]], old: Subject | None,
                warnings: list[str]) -> list[_Pending]:
    """The videos to add, each with a unique id: a video whose content is already in the subject
    (or given twice) is skipped with a warning."""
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
    return pending


_SUBDIRECTORIES = ("footage", "segmentation", "tracks", "mouths")


def _make_dirs(root: Path) -> list[Path]:
    """Create the subject directory and its sub-directories that are missing; returns those made."""
    created = [d for d in (root, *(root / sub for sub in _SUBDIRECTORIES)) if not d.exists()]
    for d in created:
        d.mkdir(parents=True)
    return created


def _segment_and_track(root: Path, pending: list[_Pending], workers: int, progress: ProgressFn | None,
                       warnings: list[str], person: Person) -> list[_Pending]:
    """Stages ``segment`` and ``track``: the videos that passed both, their results set. A video
    that fails either is left out (noted in ``warnings``, the segmentation's error first); when
    every one fails, the first error is raised.

    The two stages run at the same time (tracking does not need the phones): one long video's
    audio is segmented on one core while its face is tracked on the other.
    """
    failures: list[UserError] = []
    segmentations, tracks = _run_stages(
        [("segment", _segment_video,
          [(p.source, p.transcript, p.alignment, p.files(root)["segmentation"]) for p in pending]),
         ("track", _track_video, [(p.source, p.files(root), person) for p in pending])],
        pending, workers, progress, warnings, failures)
    for item, segmentation, track in zip(pending, segmentations, tracks):
        item.segmentation, item.track = segmentation, track
        if segmentation is None or track is None:
            remove_files(item.files(root).values())
    pending = [p for p in pending if p.segmentation is not None and p.track is not None]
    if not pending:
        raise failures[0]
    return pending


def _undo(root: Path, pending: list[_Pending], created_dirs: list[Path]) -> None:
    """After a failed build: remove the files made for ``pending`` and the directories made empty."""
    for item in pending:
        remove_files(item.files(root).values())
    for d in reversed(created_dirs):
        if d.is_dir() and not any(d.iterdir()):
            d.rmdir()



def reindex(directory: str | Path, *, resegment: bool = False, workers: int | None = None,
            progress: ProgressFn | None = None) -> Subject:
    """Rebuild a subject's index (and report) from the files it keeps, without tracking again.

    For a subject made by an older version, of any format version (its index and landmark file
    are rebuilt from the stored segmentations and face tracks: this is how a version-1 subject
    becomes the current version) or, with ``resegment``, to segment the footage copies again
    with the current acoustic models (their stored transcripts are used). A video without a mouth
    store (format version 2 or older) gets one from its footage copy. Stages ``segment``
    (only with ``resegment``) and ``index``.

    Raises
    ------
    SubjectError
        When the directory is not a readable subject, or a face track it keeps is missing.
    """
    root = Path(directory)
    read_manifest(root, check_version=False)  # a clear error before the lock file is made
    with exclusive(root):
        return _reindex(root, resegment=resegment, workers=workers, progress=progress)


def _reindex(root: Path, *, resegment: bool, workers: int | None, progress: ProgressFn | None) -> Subject:
    """:func:`reindex` under the lock."""
    from rewrite.subject.report import write_report

    manifest = read_manifest(root, check_version=False)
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
    made = _missing_mouth_stores(root, videos, items, progress)
    try:
        subject = _write_index(root, None, items, warnings, replaces=int(manifest["generation"]))
    except BaseException:
        remove_files(made)
        raise
    speaker.write_for_subject(subject)   # a new generation: its speaker model
    remove_files(root / "mouths" / f"{v.id}.npy" for v in videos)  # version 2's mouth images, now in the store
    write_report(subject)
    report(progress, "index", 1.0)
    return subject


def _missing_mouth_stores(root: Path, videos: list[SubjectVideo], items: list[_Pending],
                          progress: ProgressFn | None) -> list[Path]:
    """Write the mouth store of every video that lacks one (a subject of format version 2 or
    older) from its footage copy and face track; returns the files written."""
    made: list[Path] = []
    lacking = [(v, item) for v, item in zip(videos, items) if not item.files(root)["mouth_crops"].is_file()]
    try:
        for done, (video, item) in enumerate(lacking, 1):
            files = item.files(root)
            made += [files["mouths"], files["mouth_crops"]]
            footage = root / video.footage
            if not footage.is_file():
                raise SubjectError(f"{footage}: the subject's footage copy is missing, so its mouth store cannot be "
                                   "made; rebuild the subject from its footage with 'rewrite subject build'")
            _store_mouths(footage, item.track, files)
            report(progress, "index", 0.9 * done / len(lacking))
    except BaseException:
        remove_files(made)
        raise
    return made


def load_or_upgrade(directory: str | Path) -> Subject:
    """:meth:`Subject.load`, first re-indexing a subject of an older format version in place.

    For callers whose users cannot run ``rewrite subject reindex`` themselves (the service's
    stored subjects) or should not have to (``rewrite dub``): the upgrade keeps every file the
    subject holds (a version-2 subject's 176x112 mouth images give way to the mouth store, made
    from its footage copies in one decoding pass) and never tracks again. Several processes dubbing the same old
    subject at once upgrade it once, one after the other under an exclusive lock on the
    directory; a subject of a *newer* version is left alone (``Subject.load`` says why).

    Raises
    ------
    SubjectError
        When the directory is not a readable subject, or an old one cannot be upgraded (a face
        track it needs is missing, or the directory is read-only).
    """
    root = Path(directory)
    version = read_manifest(root, check_version=False).get("version")
    if isinstance(version, int) and version < VERSION:
        with exclusive(root):
            if read_manifest(root, check_version=False).get("version") != VERSION:  # not done meanwhile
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
    landmarks = [old.landmarks] if old else []
    offset = len(old.frames) if old else 0
    for item in pending:
        _check_mouth_store(item.files(root), len(item.track.present))
        video, frames, clips = _video_tables(item, index=len(videos), offset=offset)
        videos.append(video)
        frame_tables.append(frames)
        clip_tables.append(clips)
        landmarks.append(item.track.landmarks)
        offset += video.frames
    frames = FrameTable.concat(frame_tables)
    clips = ClipTable.concat(clip_tables)
    if not clips.usable.any():
        raise SubjectError("no clip of this footage has a usable face in every frame; use footage where the "
                           "face is visible and frontal")
    return write_generation(root, videos, frames, clips, landmarks, warnings,
                            previous=old.generation if old else replaces)


def _check_mouth_store(files: dict[str, Path], n_frames: int) -> None:
    """The video's mouth store must exist and cover its face track's ``n_frames``."""
    if not files["mouths"].is_file() or len(CropGeometry.load(files["mouth_crops"]).origin) != n_frames:
        raise SubjectError(f"{files['mouths']}: the subject's mouth store is missing or does not match its face "
                           "track; rebuild the subject from its footage with 'rewrite subject build'")


def _video_tables(item: _Pending, *, index: int, offset: int) -> tuple[SubjectVideo, FrameTable, ClipTable]:
    """The manifest record, frame rows and clips of a segmented and tracked video, the subject's
    ``index``-th, whose first frame is global frame ``offset``."""
    track = item.track
    frames = FrameTable.of_track(track, index)
    video = SubjectVideo(
        id=item.id, source=str(item.source), sha256=item.sha256, fps=float(track.fps),
        width=int(track.width), height=int(track.height), frames=len(frames), offset=offset,
        duration=float(item.segmentation.duration), transcript=item.transcript,
        footage=f"footage/{item.id}{item.source.suffix.lower()}", segmentation=f"segmentation/{item.id}.json",
        track=f"tracks/{item.id}.npz", mouths=f"mouths/{item.id}.mp4")
    clips = video_clips(item.segmentation, video.fps, frames.present, frames.status, frames.lip,
                        video=index, offset=offset)
    return video, frames, clips



# ---------------------------------------------------------------------------------- stages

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
                "mouths": root / "mouths" / f"{self.id}.mp4",
                "mouth_crops": root / "mouths" / f"{self.id}.npz",
                "track": root / "tracks" / f"{self.id}.npz",
                "footage": root / "footage" / f"{self.id}{self.source.suffix.lower()}"}


def _segment_video(source: Path, transcript: str | None, alignment: Path | None, out: Path) -> Segmentation:
    """Stage ``segment`` for one video (a process-pool job): phones of its soundtrack (or its
    given alignment, checked against the soundtrack), saved."""
    from rewrite.audio import segment_or_read

    segmentation = segment_or_read(source, transcript, alignment)
    segmentation.write(out)
    return segmentation


def _track_video(source: Path, files: dict[str, Path], person: Person = "auto") -> FaceTrack:
    """Stage ``track`` for one video (a process-pool job): face track of the ``person`` followed
    and mouth store, saved, and the footage copied. HD footage's store is cut from the frames the
    tracking decodes (:class:`CropRecorder`), others' (or when the recorder's crops do not serve
    the final track) from a second decode."""
    from rewrite.face import track_video
    from rewrite.media import probe
    from rewrite.media.reader import exact_rate

    recorder = CropRecorder(files["mouths"], float(exact_rate(probe(source).video.fps)))
    try:
        track_video(source, person=person, frame_sink=recorder).save(files["track"])
    except BaseException:
        recorder.abort()
        raise
    shutil.copyfile(source, files["footage"])
    track = _stored_track(files["track"])
    if recorder.finish(track.to_reference, track.present, files["mouth_crops"]) is None:
        _store_mouths(files["footage"], track, files)
    return track


def _store_mouths(footage: Path, track: FaceTrack, files: dict[str, Path]) -> None:
    """The video's mouth store, from its footage copy and its face track as stored (the index's)."""
    write_store(footage, track.to_reference, track.present, track.fps, files["mouths"], files["mouth_crops"])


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
    """Run ``job(*args[i])`` for every item (:func:`_run_stages` of one stage)."""
    return _run_stages([(stage, job, args)], items, workers, progress, warnings, failures)[0]


def _run_stages(stages: list[tuple[str, Callable, list[tuple]]], items: list[_Pending], workers: int,
                progress: ProgressFn | None, warnings: list[str], failures: list[UserError]) -> list[list]:
    """Run every stage's ``job(*args[i])`` for every item, all in one process pool when ``workers > 1``.

    The stages' jobs are independent, so the pool takes them all at once (in stage order), and a
    later stage's jobs start while an earlier one's still run; without a pool (``workers`` 1, or a
    single job) a stage runs only for the items every earlier stage passed. Progress is still
    reported stage after stage (a later stage's completions are counted once the earlier stages
    are done), so a job's overall figure never goes back.

    A :class:`UserError` of one video leaves that video out (noted in ``warnings``, only its first
    stage's error) instead of failing the whole build; its results are None. Anything else
    propagates.
    """
    outcomes: list[list] = [[None] * len(items) for _ in stages]
    done = [0] * len(stages)

    def tell() -> None:
        """Report the stages' progress in order, a stage only once every earlier one is done."""
        for k, (stage, _, _) in enumerate(stages):
            report(progress, stage, done[k] / max(1, len(items)))
            if done[k] < len(items):
                return

    def run(k: int, i: int, call) -> None:
        try:
            outcomes[k][i] = call()
        except UserError as error:
            outcomes[k][i] = error
        done[k] += 1

    report(progress, stages[0][0], 0.0)
    if workers <= 1 or len(items) * len(stages) <= 1:
        for k, (_, job, args) in enumerate(stages):
            for i, a in enumerate(args):
                if all(not isinstance(outcomes[j][i], UserError) for j in range(k)):
                    run(k, i, lambda: job(*a))
                else:
                    done[k] += 1
                tell()
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        context = multiprocessing.get_context("forkserver")
        with ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_init_worker) as pool:
            futures = {pool.submit(job, *a): (k, i)
                       for k, (_, job, args) in enumerate(stages) for i, a in enumerate(args)}
            try:
                for future in as_completed(futures):
                    run(*futures[future], future.result)
                    tell()
            except BaseException:
                for future in futures:
                    future.cancel()
                raise
    results: list[list] = [[None] * len(items) for _ in stages]
    for i, item in enumerate(items):
        for k in range(len(stages)):
            outcome = outcomes[k][i]
            if isinstance(outcome, UserError):
                failures.append(outcome)
                warnings.append(f"{item.source}: left out ({outcome})")
                break
            results[k][i] = outcome
    return results


def default_workers() -> int:
    """Worker processes for a build: one per core (``REWRITE_WORKERS`` overrides)."""
    value = os.environ.get("REWRITE_WORKERS")
    return max(1, int(value)) if value and value.isdigit() else max(1, os.cpu_count() or 1)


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
