"""The resource groups of a :class:`~rewrite.client.Client` (``client.subjects``, ``.jobs``,
``.batches``): one method per API call, turning arguments into form fields and uploads and the
answers into :mod:`rewrite.client.records`."""

from __future__ import annotations

import os
import sys
import time
import uuid
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rewrite.client.errors import ClientError
from rewrite.client.records import Batch, Job, Page, Subject

if TYPE_CHECKING:
    from rewrite.client.session import Client

PathLike = str | os.PathLike[str]
# A transcript: the text itself (str), a file holding it (pathlib.Path), or None.
Transcript = str | Path | None

LONG_POLL_SECONDS = 25.0  # below the server's 30 s cap and typical proxy timeouts


def _transcript_text(transcript: Transcript) -> str:
    """The text of a transcript given as text, as a :class:`~pathlib.Path` to a file, or None."""
    if transcript is None:
        return ""
    if isinstance(transcript, Path):
        try:
            return transcript.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise ClientError(f"{transcript}: no such transcript file; check the path") from None
        except UnicodeDecodeError:
            raise ClientError(f"{transcript}: not UTF-8 text; save the transcript as plain UTF-8 text") from None
    return transcript


def _transcript_texts(transcripts: Sequence[Transcript], files: Sequence[PathLike], what: str) -> list[str]:
    """One transcript text per file, in order ('' where a file has none); the counts must match,
    or transcripts would be paired with the wrong files."""
    if len(transcripts) != len(files):
        raise ClientError(f"{len(transcripts)} transcripts for {len(files)} {what}; give one per file, in order")
    return [_transcript_text(t) for t in transcripts]


def _option_fields(options: Mapping[str, Any]) -> tuple[dict[str, Any], list[tuple[str, PathLike]]]:
    """Dub options as form fields; ``background`` and ``alignment`` are files, ``debug`` a list of names, ``at``
    and ``until`` a number or (batches) a list, one per audio (None in ``until``: the line's length)."""
    fields: dict[str, Any] = {}
    upload: list[tuple[str, PathLike]] = []
    for name, value in options.items():
        if value is None:
            continue
        if name in ("background", "alignment"):
            upload.append((name, value))
        elif name == "debug":
            fields["debug"] = ",".join([value] if isinstance(value, str) else list(value))
        elif name in ("at", "until") and isinstance(value, (list, tuple)):
            fields[name] = ["" if v is None else str(v) for v in value]
        else:
            fields[name] = str(value)
    return fields, upload


def _idempotency(key: str | None) -> dict[str, str]:
    """The Idempotency-Key header: the caller's key, or a fresh one so that retries of this call are safe."""
    return {"Idempotency-Key": key or uuid.uuid4().hex}


class _Resource:
    """What the resource groups (``client.subjects``, ``.jobs``, ``.batches``) share."""

    def __init__(self, client: Client) -> None:
        self._client = client

    def _wait_job(self, job_id: str, *, progress: bool, timeout: float | None) -> Job:
        """Long-poll a job until it ends, drawing a tqdm bar on a terminal if asked."""
        deadline = None if timeout is None else time.monotonic() + timeout
        bar = _progress_bar(job_id) if progress else None
        try:
            while True:
                wait = LONG_POLL_SECONDS if deadline is None else max(0.0, min(LONG_POLL_SECONDS,
                                                                                 deadline - time.monotonic()))
                job = Job.from_json(self._client.request("GET", f"/v1/jobs/{job_id}", params={"wait": wait}).json())
                if bar is not None:
                    bar.set_description_str(f"{job_id[:12]} {job.stage or job.state}")
                    bar.update(int(job.progress * 1000) - bar.n)
                if job.done:
                    return job
                if deadline is not None and time.monotonic() >= deadline:
                    raise TimeoutError(f"job {job_id} is still {job.state} after {timeout:g} s")
        finally:
            if bar is not None:
                bar.close()


def _progress_bar(job_id: str) -> Any:
    """A tqdm bar on stderr, or None when stderr is not a terminal (logs stay clean) or tqdm is missing."""
    if not sys.stderr.isatty():
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=1000, desc=job_id[:12], file=sys.stderr, bar_format="{desc:<32} {percentage:3.0f}%|{bar}| {elapsed}")


class Subjects(_Resource):
    """``client.subjects``: footage of a person, analysed once, used by many dubs."""

    def create(self, videos: Sequence[PathLike], transcripts: Sequence[Transcript] | None = None, *,
               alignments: Sequence[PathLike] | None = None, name: str | None = None, webhook_url: str | None = None,
               person: str | None = None, idempotency_key: str | None = None) -> Subject:
        """Upload footage of one person (one or more videos, each optionally with its transcript,
        or with its phone alignment file, ``.TextGrid``/``.json``, one per video, used instead of
        aligning) and start its analysis; ``person`` says whose face to follow where several are
        visible (``auto``, ``largest``, ``center``, a face index, or ``"x,y@t"``).

        Parameters
        ----------
        videos
            The footage, uploaded in order.
        transcripts
            One transcript per video (text, a :class:`~pathlib.Path` to a text file, or None).
        alignments
            One phone alignment file per video, used instead of aligning.
        name, webhook_url, person
            A label; where to POST when the analysis ends; whose face to follow.
        idempotency_key
            Makes a repeated call return the first call's subject (default: a fresh key per call).

        Returns
        -------
        Subject
            The new subject, ``state`` queued; :meth:`wait` for it to be ready.

        Raises
        ------
        ClientError
            Transcripts or alignments that do not pair one-to-one with the videos, or an unreadable
            transcript file.
        ApiError
            The service refused the upload (e.g. ``not_media``, ``too_large``).

        Examples
        --------
        >>> subject = client.subjects.create(["take1.mp4"], ["bin blue at f two now"])  # doctest: +SKIP
        >>> client.subjects.wait(subject.id).ready  # doctest: +SKIP
        True
        """
        data: dict[str, Any] = {"name": name or "", "webhook_url": webhook_url or "", "person": person or ""}
        if transcripts is not None:
            data["transcript"] = _transcript_texts(transcripts, videos, "videos")
        if alignments is not None and len(alignments) != len(videos):
            raise ClientError(f"{len(alignments)} alignments for {len(videos)} videos; give one per video, in order")
        upload = [("video", v) for v in videos] + [("alignment", a) for a in alignments or ()]
        response = self._client.request("POST", "/v1/subjects", data=data, upload=upload,
                                        headers=_idempotency(idempotency_key))
        return Subject.from_json(response.json())

    def get(self, subject_id: str) -> Subject:
        """One of your subjects, with its state and coverage report."""
        return Subject.from_json(self._client.request("GET", f"/v1/subjects/{subject_id}").json())

    def list(self, *, limit: int = 20, cursor: str | None = None) -> Page[Subject]:
        """Your subjects, newest first; pass ``next_cursor`` of a page as ``cursor`` for the next."""
        params = {"limit": limit} | ({"cursor": cursor} if cursor else {})
        data = self._client.request("GET", "/v1/subjects", params=params).json()
        return Page([Subject.from_json(s) for s in data["items"]], data.get("next_cursor"))

    def delete(self, subject_id: str) -> None:
        """Delete a subject and its footage (refused while jobs of it are queued or running)."""
        self._client.request("DELETE", f"/v1/subjects/{subject_id}")

    def wait(self, subject_id: str, *, progress: bool = False, timeout: float | None = None) -> Subject:
        """Wait until the subject's analysis has ended; check ``.ready`` / ``.job.error``."""
        subject = self.get(subject_id)
        self._wait_job(subject.job.id, progress=progress, timeout=timeout)
        return self.get(subject_id)


class Jobs(_Resource):
    """``client.jobs``: dub jobs (and the analysis jobs of subjects)."""

    def create(self, subject_id: str, audio: PathLike, transcript: Transcript = None, *,
               idempotency_key: str | None = None, **options: Any) -> Job:
        """Dub ``audio`` with a subject. Options: ``alpha`` (0..1), ``background`` (a video
        path), ``alignment`` (a ``.TextGrid``/``.json`` phone alignment of the audio, used instead
        of aligning it; not with a transcript), ``debug`` (names of debug outputs), ``webhook_url``;
        ``at`` and ``until`` (seconds: insert mode, the line put into the ``background`` edit),
        ``person`` (whose face: auto, largest, center, a face index, or ``"x,y@t"``),
        ``background_of`` (the id of an earlier job whose background to reuse, instead of
        uploading it again).

        Parameters
        ----------
        subject_id
            A ready subject.
        audio
            The new speech (any audio or video file).
        transcript
            What is said (text, a :class:`~pathlib.Path` to a text file, or None: recognised).
        idempotency_key
            Makes a repeated call return the first call's job (default: a fresh key per call).
        **options
            As listed above; None values are left out.

        Returns
        -------
        Job
            The queued job; :meth:`wait` for it, then :meth:`download`.

        Raises
        ------
        ClientError
            An unreadable transcript file.
        ApiError
            The service refused the job (unknown subject, bad option, ...).

        Examples
        --------
        >>> job = client.jobs.create(subject.id, "line.wav", "hello there", alpha=0.9)  # doctest: +SKIP
        >>> job.state  # doctest: +SKIP
        'queued'
        """
        fields, upload = _option_fields(options)
        data = {"subject_id": subject_id, "transcript": _transcript_text(transcript), **fields}
        response = self._client.request("POST", "/v1/jobs", data=data, upload=[("audio", audio), *upload],
                                        headers=_idempotency(idempotency_key))
        return Job.from_json(response.json())

    def get(self, job_id: str) -> Job:
        """One of your jobs, as it is now."""
        return Job.from_json(self._client.request("GET", f"/v1/jobs/{job_id}").json())

    def list(self, *, state: str | Sequence[str] | None = None, kind: str | None = None,
             subject_id: str | None = None, batch_id: str | None = None, limit: int = 20,
             cursor: str | None = None) -> Page[Job]:
        """Your jobs, newest first, filtered; pass ``next_cursor`` of a page as ``cursor`` for the next."""
        params = {"state": state if isinstance(state, str) or state is None else ",".join(state), "kind": kind,
                  "subject_id": subject_id, "batch_id": batch_id, "limit": limit, "cursor": cursor}
        data = self._client.request("GET", "/v1/jobs", params={k: v for k, v in params.items() if v}).json()
        return Page([Job.from_json(j) for j in data["items"]], data.get("next_cursor"))

    def iterate(self, **filters: Any) -> Iterator[Job]:
        """Every job matching the filters of :meth:`list`, following the pages."""
        cursor = None
        while True:
            page = self.list(cursor=cursor, **filters)
            yield from page.items
            if page.next_cursor is None:
                return
            cursor = page.next_cursor

    def wait(self, job_id: str, *, progress: bool = False, timeout: float | None = None) -> Job:
        """Wait until the job ends (long polling); check ``.state`` and ``.error``.

        Parameters
        ----------
        job_id
            The job.
        progress
            Draw a progress bar on a terminal's stderr.
        timeout
            Seconds to wait at most; None waits as long as it takes.

        Returns
        -------
        Job
            The ended job (succeeded, failed or canceled).

        Raises
        ------
        TimeoutError
            The job is still running after ``timeout`` seconds.

        Examples
        --------
        >>> client.jobs.wait(job.id, timeout=600).state  # doctest: +SKIP
        'succeeded'
        """
        return self._wait_job(job_id, progress=progress, timeout=timeout)

    def cancel(self, job_id: str) -> Job:
        """Cancel a job: a queued one is dropped, a running one stops at its next stage boundary."""
        return Job.from_json(self._client.request("POST", f"/v1/jobs/{job_id}/cancel").json())

    def download(self, job_id: str, path: PathLike) -> Path:
        """Save the dubbed mp4 of a succeeded job (resumable, see :meth:`Client.download`).

        Examples
        --------
        >>> client.jobs.download(job.id, "line.mp4")  # doctest: +SKIP
        PosixPath('line.mp4')
        """
        return self._client.download(f"/v1/jobs/{job_id}/result", path)

    def artifact(self, job_id: str, name: str, path: PathLike) -> Path:
        """Save a by-product such as ``alignment.TextGrid`` or ``selection.json``."""
        return self._client.download(f"/v1/jobs/{job_id}/artifacts/{name}", path)


class Batches(_Resource):
    """``client.batches``: many dub jobs of one subject in one request."""

    def create(self, subject_id: str, audios: Sequence[PathLike], transcripts: Sequence[Transcript] | None = None,
               *, idempotency_key: str | None = None, **options: Any) -> Batch:
        """Dub many audio files with one subject, one job each, sharing the options of
        :meth:`Jobs.create`. With ``at`` (a list, one time per audio; ``until`` likewise), every
        line goes into the ``background`` edit: one job, one output with all of them in place."""
        fields, upload = _option_fields(options)
        data: dict[str, Any] = {"subject_id": subject_id, **fields}
        if transcripts is not None:
            data["transcript"] = _transcript_texts(transcripts, audios, "audio files")
        response = self._client.request("POST", "/v1/batches", data=data,
                                        upload=[*(("audio", a) for a in audios), *upload],
                                        headers=_idempotency(idempotency_key))
        return Batch.from_json(response.json())

    def get(self, batch_id: str) -> Batch:
        """One of your batches with its jobs."""
        return Batch.from_json(self._client.request("GET", f"/v1/batches/{batch_id}").json())

    def wait(self, batch_id: str, *, progress: bool = False, timeout: float | None = None) -> Batch:
        """Wait until every job of the batch has ended (``timeout`` seconds for all of them)."""
        deadline = None if timeout is None else time.monotonic() + timeout
        for job in self.get(batch_id).jobs:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            self._wait_job(job.id, progress=progress, timeout=left)
        return self.get(batch_id)
