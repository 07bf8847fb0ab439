"""Intake: what a POST that creates work does between receiving its form and recording it, with
no HTTP in it. A *plan* checks an uploaded form and says which records to insert and where each
staged upload goes (:class:`Creation`); :meth:`Creation.install` puts the files in place;
:func:`replay` answers a retry with the same idempotency key. Problems raise
:class:`app.errors.ApiError`, which the app answers as ``{"error": {"code", "message"}}``.
"""

from __future__ import annotations

import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from app import files, insert, quotas, validate
from app.dependencies import Service, job_of, subject_rows
from app.errors import ApiError
from app.records import Batch, Job, Subject
from app.store import CANCELED, DUB_JOB, FAILED, QUEUED, SUBJECT_JOB, SUCCEEDED, new_id
from app.uploads import Form, UploadedFile


@dataclass
class Creation:
    """Rows to insert for one POST, and the input files to put in place first."""

    data_dir: Path
    resource: str
    jobs: list[Job]
    subject: Subject | None = None
    batch: Batch | None = None
    moves: list[tuple[Path, Path]] = field(default_factory=list)  # staged upload -> input file
    texts: list[tuple[Path, str | None]] = field(default_factory=list)  # transcript files
    links: list[tuple[Path, Path]] = field(default_factory=list)  # an earlier job's input -> input file

    def install(self) -> None:
        """Move the uploads into the jobs' input dirs (an upload used by several jobs, such as a
        batch's background, is hard-linked)."""
        for job in self.jobs:
            files.input_dir(self.data_dir, job.id).mkdir(parents=True)
        moved: dict[Path, Path] = {}
        for source, target in self.moves:
            if source in moved:
                os.link(moved[source], target)
            else:
                os.replace(source, target)
                moved[source] = target
        for source, target in self.links:
            os.link(source, target)
        for path, text in self.texts:
            validate.write_text(path, text)
        seen: set[tuple[int, int]] = set()  # an upload hard-linked into several jobs is stored once
        for job in self.jobs:
            job.stored_bytes = files.stored_bytes([files.input_dir(self.data_dir, job.id)], seen)

    def remove(self) -> None:
        """Undo :meth:`install` when the rows could not be inserted: no input files without a job."""
        for job in self.jobs:
            shutil.rmtree(files.job_dir(self.data_dir, job.id), ignore_errors=True)


def new_job(owner: str, kind: str, subject_id: str, now: float, *, inputs: dict[str, Any],
            options: dict[str, Any] | None = None, batch_id: str | None = None,
             webhook_url: str | None = None, runnable: bool = True) -> Job:
    """A new queued job; not ``runnable`` means it waits for its subject's analysis (not enqueued)."""
    return Job(id=new_id("job"), owner=owner, kind=kind, subject_id=subject_id, batch_id=batch_id, state=QUEUED,
               stage=None if runnable else "waiting_for_subject", created_at=now,
               enqueued_at=now if runnable else None, updated_at=now, options=options or {}, inputs=inputs,
               webhook_url=webhook_url)


def plan_subject(service: Service, owner: str, form: Form) -> Creation:
    """``POST /v1/subjects``: one analysis job over the uploaded videos (with their transcripts
    or alignments) and the subject it builds."""
    videos = form.files_named("video")
    if not videos:
        raise ApiError(422, "bad_option", "send at least one 'video' file of the person talking")
    transcripts = validate.transcripts_for(videos, form.values("transcript"), "video")
    alignments = validate.alignments_for(videos, form.files_named("alignment"), "video")
    now = time.time()
    subject_id = new_id("sub")
    webhook_url = validate.parse_webhook_url(form.value("webhook_url"), service.settings.webhook_allow_private)
    person = insert.person_option(form)
    job = new_job(owner, SUBJECT_JOB, subject_id, now, inputs={}, options={"person": person} if person else None,
                  webhook_url=webhook_url)
    creation = Creation(service.settings.data_dir, subject_id, [job])
    folder = files.input_dir(service.settings.data_dir, job.id)
    described_videos = []
    for index, (upload, transcript, alignment) in enumerate(zip(videos, transcripts, alignments)):
        info, described = validate.check_media(upload, validate.FOOTAGE, service.limits)
        validate.check_transcript(transcript, info.duration, upload.filename)
        creation.moves.append((upload.path, folder / validate.stored_name(f"video-{index}", info)))
        creation.texts.append((folder / f"transcript-{index}.txt", transcript))
        described_videos.append(dict(described, transcript=transcript is not None))
        if alignment is not None:
            suffix, described_videos[-1]["alignment"] = validate.check_alignment(alignment, info.duration, upload.filename)
            creation.moves.append((alignment.path, folder / f"alignment-{index}{suffix}"))
    job.inputs = {"videos": described_videos}
    creation.subject = Subject(id=subject_id, owner=owner, job_id=job.id, created_at=now,
                               name=validate.parse_name(form.value("name"), videos[0].filename),
                               videos=described_videos)
    return creation


def plan_job(service: Service, owner: str, form: Form) -> Creation:
    """``POST /v1/jobs``: one dub job of one audio file (optionally into a background edit)."""
    subject, ready, audios, options, webhook_url = _dub_form(service, owner, form, single=True)
    background = _any_background(service, owner, form)
    times = _insert_options(form, options, audios, service, background)
    if times is not None:
        options.update(times[0])
    job = new_job(owner, DUB_JOB, subject.id, time.time(), inputs={}, options=options,
                  webhook_url=webhook_url, runnable=ready)
    creation = Creation(service.settings.data_dir, job.id, [job])
    alignment = validate.alignments_for(audios, form.files_named("alignment"), "audio")[0]
    job.inputs = _dub_inputs(service, form, job.id, audios[0], form.value("transcript"),
                                background, creation, alignment)
    return creation


def plan_batch(service: Service, owner: str, form: Form) -> Creation:
    """``POST /v1/batches``: one dub job per audio file, or (with ``at``) one job placing every
    line into the one edit."""
    subject, ready, audios, options, webhook_url = _dub_form(service, owner, form, single=False)
    transcripts = validate.transcripts_for(audios, form.values("transcript"), "audio")
    alignments = validate.alignments_for(audios, form.files_named("alignment"), "audio")
    background = _any_background(service, owner, form)
    now = time.time()
    batch_id = new_id("bat")
    creation = Creation(service.settings.data_dir, batch_id, [],
                        batch=Batch(id=batch_id, owner=owner, subject_id=subject.id, created_at=now))
    times = _insert_options(form, options, audios, service, background)
    if times is not None:  # every line into the one edit: one job, one output
        if any(alignment is not None for alignment in alignments):
            raise ApiError(422, "bad_option", "alignment files are not taken with 'at' (lines put into one "
                                              "edit) yet: send transcripts, or send each line as its own job")
        job = new_job(owner, DUB_JOB, subject.id, now, inputs={}, options={**options, "lines": times},
                      batch_id=batch_id, webhook_url=webhook_url, runnable=ready)
        creation.jobs.append(job)
        job.inputs = _lines_inputs(service, job.id, audios, transcripts, background, creation)
        return creation
    for audio, transcript, alignment in zip(audios, transcripts, alignments):
        job = new_job(owner, DUB_JOB, subject.id, now, inputs={}, options=options, batch_id=batch_id,
                      webhook_url=webhook_url, runnable=ready)
        creation.jobs.append(job)
        job.inputs = _dub_inputs(service, form, job.id, audio, transcript, background, creation, alignment)
    return creation


def _ready_subject(service: Service, owner: str, subject_id: str | None) -> tuple[Subject, bool]:
    """The subject a dub is for, and whether it is built; 404 unknown, 409 if it never will be."""
    if subject_id is None:
        raise ApiError(422, "bad_option", "subject_id is required: create a subject with POST /v1/subjects first")
    row, job = subject_rows(service, owner, subject_id)
    if job.state in (FAILED, CANCELED):
        reason = f": {job.error_message}" if job.error_message else ""
        what = "failed" if job.state == FAILED else "was canceled"
        raise ApiError(409, "subject_failed", f"the analysis of subject {subject_id!r} {what}{reason}; "
                                              "create a new subject")
    return row, job.state == SUCCEEDED


def _dub_inputs(service: Service, form: Form, job_id: str, audio: UploadedFile, transcript: str | None,
                background: tuple[UploadedFile, Any, dict[str, Any]] | None,
                creation: Creation, alignment: UploadedFile | None = None) -> dict[str, Any]:
    """Probe one audio upload and plan where its files go; returns the job's ``inputs``."""
    info, described = validate.check_media(audio, validate.AUDIO, service.limits)
    validate.check_transcript(transcript, info.duration, audio.filename)
    folder = files.input_dir(service.settings.data_dir, job_id)
    creation.moves.append((audio.path, folder / validate.stored_name("audio", info)))
    creation.texts.append((folder / "transcript.txt", transcript))
    inputs: dict[str, Any] = {"audio": described, "transcript": transcript is not None}
    if alignment is not None:
        if transcript is not None:
            raise ApiError(422, "bad_option", "send a transcript or an alignment of the audio, not both: the alignment's "
                                              "timing is used as it is, the transcript is aligned by the service")
        suffix, inputs["alignment"] = validate.check_alignment(alignment, info.duration, audio.filename)
        creation.moves.append((alignment.path, folder / f"alignment{suffix}"))
    if background is not None:
        inputs["background"] = _place_background(creation, background, folder)
    return inputs


def _place_background(creation: Creation, background: tuple[UploadedFile | Path, Any, dict[str, Any]],
                      folder: Path) -> dict[str, Any]:
    """Plan the background into the job's inputs: an upload is moved there, an earlier job's
    background (``background_of``) hard-linked; returns its description."""
    source, info, described = background
    target = folder / validate.stored_name("background", info)
    if isinstance(source, Path):
        creation.links.append((source, target))
    else:
        creation.moves.append((source.path, target))
    return described


def _dub_form(service: Service, owner: str, form: Form, *, single: bool
              ) -> tuple[Subject, bool, list[UploadedFile], dict[str, Any], str | None]:
    """What ``POST /v1/jobs`` (``single``: exactly one audio) and ``POST /v1/batches`` (one or
    more) share, checked in this order: the subject and whether it is built, the audio files,
    the options and the webhook URL."""
    subject, ready = _ready_subject(service, owner, form.value("subject_id"))
    audios = form.files_named("audio")
    if single and len(audios) != 1:
        raise ApiError(422, "bad_option", f"send exactly one 'audio' file (got {len(audios)}); "
                                          "POST /v1/batches takes many")
    if not audios:
        raise ApiError(422, "bad_option", "send one or more 'audio' files")
    webhook_url = validate.parse_webhook_url(form.value("webhook_url"), service.settings.webhook_allow_private)
    return subject, ready, audios, _dub_options(service, form), webhook_url


def _dub_options(service: Service, form: Form) -> dict[str, Any]:
    """The validated ``alpha`` and ``debug`` fields of a dub form, as the job's ``options``."""
    options: dict[str, Any] = {}
    alpha = validate.parse_alpha(form.value("alpha"))
    if alpha is not None:
        options["alpha"] = alpha
    debug = form.values("debug")
    if any(value.strip() for value in debug):
        options["debug"] = validate.parse_debug(debug, service.debug_outputs)
    person = insert.person_option(form)
    if person is not None:
        options["person"] = person
    return options


def _insert_options(form: Form, options: dict[str, Any], audios: list[UploadedFile], service: Service,
                    background: tuple[UploadedFile, Any, dict[str, Any]] | None) -> list[dict[str, Any]] | None:
    """The lines' ``at``/``until`` of a dub form, checked against the edit (422), or None (no insert)."""
    times = insert.insert_times(form, len(audios), background is not None)
    if times is None:
        return None
    seconds = [validate.check_media(audio, validate.AUDIO, service.limits)[0].duration for audio in audios]
    insert.check_windows(times, seconds, background[1])
    if options.get("debug"):
        raise ApiError(422, "bad_option", "debug outputs are not available in insert mode (at)")
    return times


def _lines_inputs(service: Service, job_id: str, audios: list[UploadedFile], transcripts: list[str | None],
                  background: tuple[UploadedFile, Any, dict[str, Any]], creation: Creation) -> dict[str, Any]:
    """Inputs of a job putting several lines into one edit: ``line-N.*``, ``transcript-N.txt``, the background."""
    folder = files.input_dir(service.settings.data_dir, job_id)
    lines = []
    for n, (audio, transcript) in enumerate(zip(audios, transcripts)):
        info, described = validate.check_media(audio, validate.AUDIO, service.limits)
        validate.check_transcript(transcript, info.duration, audio.filename)
        creation.moves.append((audio.path, folder / validate.stored_name(f"line-{n}", info)))
        creation.texts.append((folder / f"transcript-{n}.txt", transcript))
        lines.append({"audio": described, "transcript": transcript is not None})
    return {"lines": lines, "background": _place_background(creation, background, folder)}


def _background(service: Service, form: Form) -> tuple[UploadedFile, Any, dict[str, Any]] | None:
    """The optional background video of a dub form, probed once (a batch shares it): (upload,
    probe, description), or None."""
    uploads = form.files_named("background")
    if len(uploads) > 1:
        raise ApiError(422, "bad_option", "send at most one background video")
    if not uploads:
        return None
    info, described = validate.check_media(uploads[0], validate.BACKGROUND, service.limits)
    return uploads[0], info, described


def _any_background(service: Service, owner: str, form: Form) -> tuple[UploadedFile | Path, Any, dict[str, Any]] | None:
    """The dub's background: an upload, or (``background_of``: a job id) that earlier job's, so a
    long edit is uploaded once and reused by every later job."""
    uploaded = _background(service, form)
    earlier = form.value("background_of")
    if earlier is None or not earlier.strip():
        return uploaded
    if uploaded is not None:
        raise ApiError(422, "bad_option", "send a background video or background_of, not both")
    row = job_of(service, owner, earlier.strip())
    stored = sorted(files.input_dir(service.settings.data_dir, row.id).glob("background.*"))
    if not (row.inputs or {}).get("background"):
        raise ApiError(422, "bad_option", f"job {row.id!r} has no background video to reuse; upload it")
    if not stored:
        raise ApiError(409, "background_gone", f"the background of job {row.id!r} is no longer stored; "
                                               "upload it again")
    from rewrite.media import probe

    return stored[0], probe(stored[0]), row.inputs["background"]


def check_queued(service: Service, owner: str, creation: Creation) -> None:
    """429 if the new jobs would put the owner over its quota of waiting jobs."""
    quota = service.keys.quota(owner)
    if quota.queued is not None:
        quotas.check_queued(owner, quota, service.store.count_jobs(owner, QUEUED), len(creation.jobs))


def check_stored(service: Service, owner: str, adding: int) -> None:
    """413 if keeping ``adding`` more bytes would put the owner over its quota of stored bytes."""
    quota = service.keys.quota(owner)
    if quota.stored_mb is not None:
        quotas.check_stored(owner, quota, service.store.stored_bytes(owner), adding)


def replay(service: Service, owner: str, key: str, request_hash: str) -> str | None:
    """The resource id an earlier request with this idempotency key created, or None if none did;
    409 if that request had another body (a reused key must not silently return something else)."""
    found = service.store.find_idempotent(owner, key)
    if found is None:
        return None
    if found["request_hash"] != request_hash:
        raise ApiError(409, "idempotency_conflict", f"Idempotency-Key {key!r} was already used for a different "
                                                    "request; use a new key for a new request")
    return found["resource"]


def enqueue_runnable(service: Service, new_jobs: list[Job]) -> None:
    """Queue the jobs that can run now. Dub jobs wait for their subject; the worker that finishes
    the subject queues them, and re-checking here closes the race with that worker."""
    runnable = [job.id for job in new_jobs if job.enqueued_at is not None]
    waiting = [job for job in new_jobs if job.enqueued_at is None]
    if waiting:
        subject = service.store.get_subject(None, waiting[0].subject_id)
        if subject is not None and subject.path is not None:
            runnable += [job.id for job in waiting]
            service.store.mark_enqueued([job.id for job in waiting])
    for job_id in runnable:
        service.queue.enqueue(job_id)

