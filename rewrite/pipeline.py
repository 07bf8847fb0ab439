"""The stages chained: what the CLI and the HTTP service call (docs/ARCHITECTURE.md).

``build_subject`` turns footage into a subject directory; ``dub`` makes a built subject mouth new
audio: segment the audio, select clips, time-align them, render. Progress stages reported:
``segment``, ``track``, ``index`` (build) and ``segment``, ``select``, ``render`` (dub); a
progress callback raising :class:`rewrite.errors.Canceled` stops the work at the next boundary.

One module over 500 lines on purpose: it is the library's front door, and each public entry
point carries its numpydoc sections and Examples; the stages themselves live in their packages.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import tempfile
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rewrite.audio import speaker
from rewrite.audio.segmentation import Segmentation
from rewrite.composite import footage_fps, render
from rewrite.composite.render import audio_duration, frames_needed, pick_background, selection_pose
from rewrite.errors import SubjectError, UserError
from rewrite.face.track import Person
from rewrite.media import probe
from rewrite.outputs import atomic_output, check_output
from rewrite.progress import ProgressFn, report
from rewrite.select import DEFAULT_ALPHA, Selection, select
from rewrite.subject import Subject, build, load_or_upgrade
from rewrite.subject.clips import phone_timeline
from rewrite.timing import MouthPlan, plan


@dataclass(frozen=True)
class DubResult:
    """What :func:`dub` made: the video, and the side files (``artifacts``, by name); in insert
    mode ``insert`` is the report's ``insert`` part (windows, person, sound)."""

    video: Path
    artifacts: dict[str, Path] = field(default_factory=dict)
    selection: Selection | None = None
    plan: MouthPlan | None = None
    insert: dict | None = None
    """Insert mode: the report's ``insert`` part (windows, person, sound)."""
    passed_through: int = 0
    """Output frames shown unchanged because a pasted mouth would not look right there."""


@dataclass(frozen=True)
class LineRequest:
    """One line for :func:`dub_lines`: its audio, its transcript or alignment file, and where it goes
    in the edit (seconds)."""

    audio: str | Path
    at: float
    until: float | None = None
    transcript: str | None = None
    alignment: str | Path | None = None


def build_subject(videos: Sequence[str | Path], out_dir: str | Path, *, transcripts: Sequence[str | None] | None = None,
                  alignments: Sequence[str | Path | None] | None = None, append: bool = False,
                  person: Person = "auto", progress: ProgressFn | None = None) -> Subject:
    """Build (or with ``append`` extend) the subject directory ``out_dir`` from footage.

    The stages are those of :func:`rewrite.subject.build`: segment each video's speech, track its
    face, index the triphone clips.

    Parameters
    ----------
    videos
        The subject's footage (any video with sound).
    out_dir
        The subject directory to write (or extend).
    transcripts
        One plain-text transcript or None (recognise the phones) per video.
    alignments
        One alignment file (TextGrid/JSON) or None per video, used instead of aligning.
    append
        Add ``videos`` to the subject already in ``out_dir`` instead of building afresh.
    person
        Whose face to follow (:data:`rewrite.face.track.Person`).
    progress
        Stages ``segment``, ``track``, ``index``.

    Returns
    -------
    rewrite.subject.Subject
        The subject as stored in ``out_dir``.

    Raises
    ------
    rewrite.errors.MediaError
        A video is missing or unreadable.
    rewrite.errors.NoFaceError, rewrite.errors.NoSpeechError
        A video shows no usable face, or holds no speech.
    rewrite.errors.SubjectError
        ``out_dir`` holds something else, or (with ``append``) no subject.

    Examples
    --------
    >>> from rewrite.pipeline import build_subject
    >>> from rewrite.resources import sample_dir
    >>> videos = sorted((sample_dir() / "grid_s1" / "video").glob("*.mp4"))
    >>> subject = build_subject(videos, "subject/")  # doctest: +SKIP
    >>> len(subject.videos) == len(videos)  # doctest: +SKIP
    True
    """
    return build(videos, out_dir, transcripts=transcripts, alignments=alignments, append=append, progress=progress,
                 person=person)


def output_fps(subject: Subject) -> float:
    """The frame rate a dub is rendered at: that of most of the subject's footage (in frames).

    Parameters
    ----------
    subject
        A loaded subject.

    Returns
    -------
    float
        Frames per second.

    Examples
    --------
    >>> from rewrite.pipeline import output_fps
    >>> from rewrite.subject import Subject
    >>> output_fps(Subject.load("subject/"))  # doctest: +SKIP
    25.0
    """
    frames = Counter()
    for video in subject.videos:
        frames[video.fps] += video.frames
    return frames.most_common(1)[0][0]


def selection_report(subject: Subject, selection: Selection, segmentation: Segmentation,
                     rendered: dict | None = None, footage_warnings: Sequence[str] = ()) -> dict:
    """The ``--report`` document: every target triphone with its clip, its distances (D_p, D_s,
    D_t, D_c) and fallback flag, and their means; the audio's words with their confidence, and
    the alignment's warnings (``doubtful_alignment`` when there are any); with ``rendered`` (the
    renderer's report) also the per-frame plausibility of the paste and the frames passed through
    unchanged, counted in the warnings.

    Parameters
    ----------
    subject, selection
        A subject and what :func:`rewrite.select.select` chose from it for ``segmentation``.
    segmentation
        The new audio's phones and words.
    rendered
        The ``report_to`` of :func:`rewrite.composite.render`, or None (no render part).
    footage_warnings
        What the user should know about how the background footage was read (e.g. HDR
        tone-mapped: :attr:`rewrite.media.VideoInfo.warnings`), added to the warnings.

    Returns
    -------
    dict
        A JSON-serialisable document (what ``<stem>.selection.json`` holds).

    Examples
    --------
    >>> from rewrite.pipeline import selection_report
    >>> report = selection_report(subject, chosen, segmentation)  # doctest: +SKIP
    >>> report["triphones"] == len(chosen), sorted(report)[:3]  # doctest: +SKIP
    (True, ['alpha', 'beta', 'cost'])
    """
    rows = selection.rows(subject)
    warnings = [*segmentation.warnings, *footage_warnings]
    if rendered:
        check = rendered["plausibility"]
        if check["passed_through"]:
            reasons = ", ".join(f"{name} {count}" for name, count in check["passed_through_by_reason"].items() if count)
            warnings.append(f"{check['passed_through']} of {rendered['frames']} frames were passed through unchanged "
                            f"because a pasted mouth would not look right there ({reasons}); see 'render' "
                            "in this report")
    fallbacks = [r for r in rows if r["fallback"]]
    return {
        "subject": str(subject.root),
        "alpha": selection.alpha,
        "beta": selection.beta,
        "gamma": selection.gamma,
        "duration": segmentation.duration,
        "triphones": len(rows),
        "fallbacks": len(fallbacks),
        "forced_fallbacks": sum(not r["available"] for r in rows),
        "cost": round(selection.cost, 4),
        "mean_d_p": round(float(np.mean(selection.d_p)), 4),
        "mean_d_s": round(float(np.mean(selection.d_s)), 4),
        "mean_d_t": round(float(np.mean(selection.d_t)), 4),
        "mean_d_c": round(float(np.mean(selection.d_c)), 4),
        "fallback_triphones": sorted({r["triphone"] for r in fallbacks}),
        "guessed_words": segmentation.guessed_words,
        "warnings": warnings,
        "doubtful_alignment": bool(segmentation.warnings),
        "words": [{"word": w.label, "start": w.start, "end": w.end, "confidence": w.score} for w in segmentation.words],
        "acoustic_models": segmentation.acoustic_fits,
        "selection": rows,
        **({"render": rendered} if rendered else {}),
    }


def background_warnings(background: str | Path | None) -> list[str]:
    """What the dub's report should say about how a user's background video is read (a subject's
    own footage was reported when it was built)."""
    if background is None:
        return []
    video = probe(background).video
    return video.warnings if video is not None else []


def dub(subject_dir: str | Path, audio: str | Path, out_path: str | Path, *, transcript: str | None = None,
        alignment: str | Path | None = None, alpha: float | None = None, background: str | Path | None = None,
        debug: Sequence[str] = (), at: float | None = None, until: float | None = None, person: Person = "auto",
        progress: ProgressFn | None = None) -> DubResult:
    """Make the subject in ``subject_dir`` mouth ``audio``; writes ``out_path`` (mp4) and side files.

    Side files beside the video: ``<stem>.alignment.TextGrid`` (the audio's phones) and
    ``<stem>.selection.json`` (:func:`selection_report`), listed in ``DubResult.artifacts`` as
    ``alignment.TextGrid`` and ``selection.json``.

    Parameters
    ----------
    subject_dir
        A directory made by :func:`build_subject`.
    audio
        The new audio (any media file with sound).
    out_path
        The mp4 to write.
    transcript
        Plain text of what is said in ``audio`` (forced alignment); None recognises the phones.
    alignment
        A TextGrid/JSON phone alignment of ``audio`` made elsewhere, used instead of aligning
        (:func:`rewrite.audio.read_alignment`); not with ``transcript``.
    alpha
        Selection weight of D_p against D_s; None uses :data:`rewrite.select.DEFAULT_ALPHA`.
    background, debug
        Passed to the renderer (a background video to stitch into; debug outputs wanted).
    at, until
        Insert mode: the line replaces ``background`` (the edit) from ``at`` seconds for its
        duration, or until ``until`` (padded with the closed mouth and silence, or cut); the
        output is the whole edit (:func:`dub_lines` with one line).
    person
        Whose face to follow in ``background`` (:data:`rewrite.face.track.Person`).

    Raises
    ------
    rewrite.errors.SubjectError
        The subject directory is missing, of a newer version or unusable (one of an older
        version is upgraded in place first: :func:`rewrite.subject.load_or_upgrade`).
    rewrite.outputs.OutputError
        ``out_path`` cannot be written, or is the audio or background file itself.
    rewrite.errors.MediaError, rewrite.errors.NoSpeechError
        The audio is missing, unreadable, empty, or holds no speech.
    rewrite.audio.SegmentationError
        The alignment file is unreadable or does not fit the audio.
    rewrite.errors.UserError
        Both ``transcript`` and ``alignment``; ``until`` without ``at``; insert mode without a
        ``background`` or with ``debug``.

    Returns
    -------
    DubResult
        The video written, its side files, the selection and the mouth plan.

    Examples
    --------
    >>> from rewrite.pipeline import dub
    >>> result = dub("subject/", "new.wav", "dub.mp4", transcript="bin blue at f two now")  # doctest: +SKIP
    >>> sorted(result.artifacts)  # doctest: +SKIP
    ['alignment.TextGrid', 'selection.json']
    """
    from rewrite.audio import segment_or_read

    _check_one_timing(transcript, alignment)

    if at is not None or until is not None:
        if at is None or background is None:
            raise UserError("--until and --at need --at and --background EDIT: insert mode puts the line into "
                            "an edit at a time")
        if debug:
            raise UserError("--debug-output is not available in insert mode (--at); dub the line without --at "
                            "to look at its debug views")
        return dub_lines(subject_dir, background, [LineRequest(audio, at, until, transcript, alignment)], out_path,
                         alpha=alpha, person=person, progress=progress)
    subject = load_or_upgrade(subject_dir)  # a subject stored by an older release keeps working
    out_path = Path(out_path)
    check_output(out_path, what="the output video", inputs=(audio, background))
    # before the long work: a background that is not a video fails here, not after the alignment
    fps = footage_fps(background) if background is not None else output_fps(subject)
    segmentation = segment_or_read(audio, transcript, alignment, progress=progress,
                                   speaker=speaker.for_subject(subject.root, subject.generation))
    # the background first: selection prefers mouths seen as the background's face is
    shown = pick_background(subject, background, frames_needed(audio_duration(audio), fps), fps, progress,
                            stage="select", person=person)
    pose = selection_pose(subject, shown, phone_timeline(segmentation).bounds, fps)
    chosen = select(subject, segmentation, alpha=DEFAULT_ALPHA if alpha is None else alpha, pose=pose)
    mouth_plan = plan(subject, chosen, segmentation, fps)
    report(progress, "select", 1.0)

    stem = out_path.with_suffix("")
    artifacts = {"alignment.TextGrid": Path(f"{stem}.alignment.TextGrid"),
                 "selection.json": Path(f"{stem}.selection.json")}
    # the side files appear only with the video: a failed render leaves none of the three behind
    with (atomic_output(artifacts["alignment.TextGrid"]) as alignment,
          atomic_output(artifacts["selection.json"]) as selection):
        segmentation.write(alignment)
        rendered: dict = {}
        artifacts.update(render(subject, mouth_plan, audio, out_path, background=shown, debug=debug,
                                progress=progress, report_to=rendered))
        notes = background_warnings(background)
        selection.write_text(json.dumps(selection_report(subject, chosen, segmentation, rendered, notes), indent=1)
                             + "\n", encoding="utf-8")
    return DubResult(out_path, artifacts, chosen, mouth_plan,
                     passed_through=rendered["plausibility"]["passed_through"])


def dub_lines(subject_dir: str | Path, edit: str | Path, lines: Sequence[LineRequest], out_path: str | Path, *,
              alpha: float | None = None, person: Person = "auto", progress: ProgressFn | None = None) -> DubResult:
    """Insert mode: every line of ``lines`` put into ``edit`` at its time; one output, the edit's length.

    Outside the lines' windows, video and sound are the edit's (:mod:`rewrite.composite.insert`).
    Side files: ``<stem>.selection.json`` (the ``insert`` part: windows, lines placed, person
    followed; and per line its :func:`selection_report`) and the alignment of each line,
    ``<stem>.alignment.TextGrid`` for one line, ``<stem>.lineN.alignment.TextGrid`` for several.

    Parameters
    ----------
    subject_dir
        A directory made by :func:`build_subject`.
    edit
        The edit (a video with sound) the lines go into.
    lines
        The lines: audio, time in the edit (``at``, optional ``until``), transcript or alignment.
    out_path
        The mp4 to write.
    alpha
        Selection weight of D_p against D_s; None uses :data:`rewrite.select.DEFAULT_ALPHA`.
    person
        Whose face to follow in ``edit`` (:data:`rewrite.face.track.Person`).
    progress
        Stages ``segment`` and ``select`` (over all lines), then ``render``.

    Returns
    -------
    DubResult
        The edit with the lines in; ``selection`` and ``plan`` are the first line's, ``insert``
        the windows, the lines placed and the person followed.

    Raises
    ------
    rewrite.errors.UserError
        No lines, a line outside the edit, or two lines overlapping (checked before any alignment).
    rewrite.errors.SubjectError, rewrite.errors.MediaError, rewrite.outputs.OutputError
        As for :func:`dub`.

    Examples
    --------
    >>> from rewrite.pipeline import LineRequest, dub_lines
    >>> lines = [LineRequest("line1.wav", at=2.0), LineRequest("line2.wav", at=6.5, until=8.0)]
    >>> result = dub_lines("subject/", "edit.mp4", lines, "edited.mp4")  # doctest: +SKIP
    >>> sorted(result.artifacts)  # doctest: +SKIP
    ['line1.alignment.TextGrid', 'line2.alignment.TextGrid', 'selection.json']
    """
    from rewrite.audio import segment_or_read
    from rewrite.composite.insert import Line, edit_seconds, line_samples, place_lines, render_insert

    if not lines:
        raise UserError("no lines to insert; give at least one")
    for line in lines:
        _check_one_timing(line.transcript, line.alignment)
    subject = load_or_upgrade(subject_dir)
    out_path = Path(out_path)
    check_output(out_path, what="the output video", inputs=(edit, *(line.audio for line in lines)))
    duration, fps, video_start = edit_seconds(Path(edit))
    sounds = [line_samples(line.audio) for line in lines]  # decoded once, for the placing and the splice
    place_lines([(line.at, line.until, len(samples) / rate) for line, (samples, rate) in zip(lines, sounds)],
                duration, fps, video_start)  # before the long work
    stem = out_path.with_suffix("")
    names = (["alignment.TextGrid"] if len(lines) == 1
             else [f"line{n}.alignment.TextGrid" for n in range(1, len(lines) + 1)])
    artifacts = {name: Path(f"{stem}.{name}") for name in names}
    artifacts["selection.json"] = Path(f"{stem}.selection.json")
    placed, reports, selections = [], [], []
    voice = speaker.for_subject(subject.root, subject.generation)
    edit_notes = background_warnings(edit)
    for n, line in enumerate(lines):
        def line_progress(stage: str, fraction: float, n: int = n) -> None:
            report(progress, stage, (n + fraction) / len(lines))

        segmentation = segment_or_read(line.audio, line.transcript, line.alignment,
                                       progress=line_progress if progress else None, speaker=voice)
        chosen = select(subject, segmentation, alpha=DEFAULT_ALPHA if alpha is None else alpha)
        placed.append(Line(plan(subject, chosen, segmentation, fps), sounds[n], line.at, line.until))
        reports.append((segmentation, selection_report(subject, chosen, segmentation,
                                                       footage_warnings=edit_notes)))
        selections.append(chosen)
    report(progress, "select", 1.0)
    with contextlib.ExitStack() as outputs:
        for name, (segmentation, _) in zip(names, reports):
            segmentation.write(outputs.enter_context(atomic_output(artifacts[name])))
        result = render_insert(subject, edit, placed, out_path, person=person, progress=progress)
        insert = {"edit": str(edit), **result.as_dict()}
        for window, line in zip(insert["windows"], lines):
            window["audio"] = str(line.audio)
        document = {"insert": insert, "lines": [r for _, r in reports]}
        if len(lines) == 1:
            document = {**reports[0][1], "insert": insert}
        outputs.enter_context(atomic_output(artifacts["selection.json"])).write_text(
            json.dumps(document, indent=1) + "\n", encoding="utf-8")
    return DubResult(out_path, artifacts, selections[0], placed[0].plan, insert)


# ---------------------------------------------------------------------------- process warm-up

WARM_UP_CLIP = "bbaf2n"
"""The bundled sample clip :func:`warm_up` works on: 3 s of speech, its transcript, a frontal face."""


def warm_up() -> dict[str, float]:
    """Pay the one-off costs of a process's first job now, before a job waits for them.

    The first alignment in a process imports librosa, SciPy's signal package and hmmlearn (with
    scikit-learn, ~1 s of CPU, for the speech span; all loaded lazily), reads the acoustic models
    and CMUdict, and loads the numba-compiled Viterbi kernels (compiled on their first use ever,
    from numba's cache after that); the first tracking starts
    OpenCV's dnn runtime. A job worker calls this before it takes jobs (:mod:`app.worker`), so its
    first job costs what every later one does (docs/BENCHMARKS.md, "Service"). The work is real
    and small: a forced alignment and a free phone recognition of the bundled sample clip
    :data:`WARM_UP_CLIP`, and the tracking of its face; once warm, calling it again costs well
    under a second.

    Returns
    -------
    dict of str to float
        Seconds per part (``align``, ``recognise``, ``track``), for the caller's log.

    Examples
    --------
    >>> from rewrite.pipeline import warm_up
    >>> sorted(warm_up())  # doctest: +SKIP
    ['align', 'recognise', 'track']
    """
    import time

    from rewrite.audio import segment
    from rewrite.face import track_video
    from rewrite.media import load_audio
    from rewrite.resources import sample_dir

    sample = sample_dir() / "grid_s1"
    video = sample / "video" / f"{WARM_UP_CLIP}.mp4"
    transcript = (sample / "transcripts" / f"{WARM_UP_CLIP}.txt").read_text(encoding="utf-8")
    parts = {"align": lambda: segment(load_audio(video, sr=16000), transcript),
             "recognise": lambda: segment(load_audio(video, sr=16000)),
             "track": lambda: track_video(video)}
    seconds = {}
    for name, work in parts.items():
        start = time.perf_counter()
        work()
        seconds[name] = round(time.perf_counter() - start, 3)
    return seconds


# ---------------------------------------------------------------------------- one shot (rewrite run)

SUBJECT_CACHE_ENV = "REWRITE_CACHE_DIR"
"""Environment variable naming the directory of cached subjects (default: the user cache dir)."""

# What a subject build depends on besides its inputs: the code of the stages that build it.
_BUILD_PACKAGES = ("media", "audio", "face", "subject")


def run(videos: Sequence[str | Path], audio: str | Path, out_path: str | Path, *,
        video_transcripts: Sequence[str | None] | None = None, audio_transcript: str | None = None,
        video_alignments: Sequence[str | Path | None] | None = None, audio_alignment: str | Path | None = None,
        cache_dir: str | Path | None = None, progress: ProgressFn | None = None, **dub_options) -> DubResult:
    """One shot: build the subject of ``videos`` (or reuse the cached one), then :func:`dub` ``audio``.

    The subject is cached under ``cache_dir`` by a content hash of the videos and transcripts and
    of the code and models that build it (:func:`subject_cache_key`), so running again on the same
    footage skips straight to dubbing, while a changed file, transcript, model or build code
    builds afresh. A build that fails or is cancelled leaves nothing in the cache.

    Parameters
    ----------
    videos
        The footage of the subject.
    audio
        The new audio.
    out_path
        The mp4 to write.
    video_transcripts
        One plain-text transcript or None per video.
    audio_transcript
        Plain text of ``audio``.
    video_alignments, audio_alignment
        Alignment files (TextGrid/JSON) used instead of aligning each video or the audio.
    cache_dir
        Where subjects are cached; default ``$REWRITE_CACHE_DIR`` or ``~/.cache/video-rewrite/subjects``.
    progress
        Stages ``segment``, ``track``, ``index`` (only when building), then those of :func:`dub`.
    **dub_options
        ``alpha``, ``background``, ``debug``, ``at``, ``until``, ``person``: see :func:`dub`; the
        ``person`` is also the one the subject is built of.

    Returns
    -------
    DubResult
        As :func:`dub`.

    Raises
    ------
    rewrite.errors.UserError
        Both an alignment and a transcript of the audio, or a count of transcripts that does not
        match the videos; and whatever :func:`build_subject` and :func:`dub` raise.

    Examples
    --------
    >>> from rewrite.pipeline import run
    >>> from rewrite.resources import sample_dir
    >>> videos = sorted((sample_dir() / "grid_s1" / "video").glob("*.mp4"))
    >>> run(videos, "new.wav", "dub.mp4").video  # doctest: +SKIP
    PosixPath('dub.mp4')
    """
    _check_one_timing(audio_transcript, audio_alignment)   # before a long build
    person = dub_options.get("person", "auto")
    subject_dir = cached_subject(videos, video_transcripts, alignments=video_alignments, cache_dir=cache_dir,
                                 progress=progress, person=person)
    return dub(subject_dir, audio, out_path, transcript=audio_transcript, alignment=audio_alignment, progress=progress,
               **dub_options)


def _check_one_timing(transcript: str | None, alignment: str | Path | None) -> None:
    if alignment is not None and transcript is not None:
        raise UserError("both a transcript and an alignment of the audio were given; give one: the alignment's "
                        "timing is used as it is, the transcript is aligned here")


def default_cache_dir() -> Path:
    """``$REWRITE_CACHE_DIR``, else ``$XDG_CACHE_HOME/video-rewrite/subjects`` (``~/.cache`` by default).

    Returns
    -------
    pathlib.Path
        The directory :func:`cached_subject` keeps subjects in (not created here).

    Examples
    --------
    >>> import os
    >>> from rewrite.pipeline import SUBJECT_CACHE_ENV, default_cache_dir
    >>> saved = os.environ.pop(SUBJECT_CACHE_ENV, None)
    >>> os.environ["XDG_CACHE_HOME"], xdg = "/var/cache/me", os.environ.get("XDG_CACHE_HOME")
    >>> default_cache_dir().as_posix()
    '/var/cache/me/video-rewrite/subjects'
    >>> _ = os.environ.pop("XDG_CACHE_HOME") if xdg is None else os.environ.update(XDG_CACHE_HOME=xdg)
    >>> _ = saved is None or os.environ.update({SUBJECT_CACHE_ENV: saved})
    """
    if os.environ.get(SUBJECT_CACHE_ENV):
        return Path(os.environ[SUBJECT_CACHE_ENV])
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "video-rewrite" / "subjects"


def subject_cache_key(videos: Sequence[str | Path], transcripts: Sequence[str | None] | None,
                      alignments: Sequence[str | Path | None] | None = None, person: Person = "auto") -> str:
    """Hex digest naming the subject that ``videos`` with ``transcripts`` (or ``alignments``) build
    with this code and models.

    Covers each video's bytes and transcript (or alignment file's bytes) in order, the package version, the subject
    format version, every shipped model file and the source of the stages that build a subject, and
    the person followed (other than ``auto``).

    Parameters
    ----------
    videos
        The footage, in order.
    transcripts
        One transcript or None per video, or None.
    alignments
        One alignment file or None per video, or None.
    person
        Whose face the subject is built of.

    Returns
    -------
    str
        32 hex digits.

    Raises
    ------
    rewrite.errors.UserError
        A count of transcripts that does not match the videos.
    rewrite.errors.MediaError
        A video or alignment file that does not exist.

    Examples
    --------
    >>> from rewrite.pipeline import subject_cache_key
    >>> from rewrite.resources import sample_dir
    >>> video = sample_dir() / "grid_s1" / "video" / "bbaf2n.mp4"
    >>> key = subject_cache_key([video], ["bin blue at f two now"])
    >>> len(key), key == subject_cache_key([video], [None])
    (32, False)
    """
    from rewrite import __version__
    from rewrite.media._container import check_file
    from rewrite.resources import models_dir
    from rewrite.subject import FORMAT, VERSION

    if transcripts is not None and len(transcripts) != len(videos):
        raise UserError(f"{len(transcripts)} transcripts for {len(videos)} videos; give one per video (or none)")
    from rewrite.face.track import person_text

    digest = hashlib.sha256(f"{__version__}\0{FORMAT}\0{VERSION}\0".encode())
    if person != "auto":
        digest.update(f"person\0{person_text(person)}\0".encode())
    for i, video in enumerate(videos):
        _hash_file(digest, check_file(video))
        text = transcripts[i] if transcripts is not None else None
        digest.update(b"\0none\0" if text is None else b"\0text\0" + text.encode("utf-8") + b"\0")
        if alignments is not None and alignments[i] is not None:
            digest.update(b"\0alignment\0")
            _hash_file(digest, check_file(alignments[i]))
    package = Path(__file__).resolve().parent
    code = sorted(p for name in _BUILD_PACKAGES for p in (package / name).rglob("*.py"))
    for path in code + sorted(p for p in models_dir().rglob("*") if p.is_file()):
        digest.update(path.name.encode() + b"\0")
        _hash_file(digest, path)
    return digest.hexdigest()[:32]


def _hash_file(digest, path: Path) -> None:
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)


def cached_subject(videos: Sequence[str | Path], transcripts: Sequence[str | None] | None = None, *,
                   alignments: Sequence[str | Path | None] | None = None, cache_dir: str | Path | None = None,
                   progress: ProgressFn | None = None, person: Person = "auto") -> Path:
    """The cached subject directory of ``videos``, built first if it is not in the cache yet.

    Built in a private temporary directory beside the cache entry and renamed into place, so a
    failed build leaves nothing behind and two concurrent runs cannot see a half-built subject
    (the second to finish keeps the first's result).

    Parameters
    ----------
    videos, transcripts, alignments, person
        As for :func:`build_subject` (and the cache key, :func:`subject_cache_key`).
    cache_dir
        Where subjects are cached; None: :func:`default_cache_dir`.
    progress
        Stages of :func:`build_subject`, only when building.

    Returns
    -------
    pathlib.Path
        The subject directory, ``cache_dir / subject_cache_key(...)``.

    Raises
    ------
    rewrite.errors.UserError
        As for :func:`build_subject`.

    Examples
    --------
    >>> from rewrite.pipeline import cached_subject
    >>> from rewrite.resources import sample_dir
    >>> videos = sorted((sample_dir() / "grid_s1" / "video").glob("*.mp4"))
    >>> first = cached_subject(videos, cache_dir="/tmp/subjects")  # doctest: +SKIP
    >>> cached_subject(videos, cache_dir="/tmp/subjects") == first  # second time: no build  # doctest: +SKIP
    True
    """
    root = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    target = root / subject_cache_key(videos, transcripts, alignments, person)
    try:
        Subject.load(target)
        return target
    except SubjectError:
        if target.exists():  # damaged or from another format: rebuild it
            shutil.rmtree(target, ignore_errors=True)
    root.mkdir(parents=True, exist_ok=True)
    partial = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=root))
    try:
        build_subject(videos, partial / "subject", transcripts=transcripts, alignments=alignments, person=person,
                      progress=progress)
        try:
            os.rename(partial / "subject", target)
        except OSError:
            if not target.exists():
                raise
    finally:
        shutil.rmtree(partial, ignore_errors=True)
    return target
