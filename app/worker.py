"""Worker processes: take jobs from the queue and run them through :mod:`rewrite.pipeline`.

One process runs one job at a time (the pipeline is CPU-bound; run more processes for more
cores). Besides huey's consumer it runs two threads:

- *heartbeat*: records that the process is alive and renews the lease of the running job every
  ``min(lease_seconds, worker_timeout_seconds) / 4``, and notices a cancel request or a lost lease;
  a killed process's job is taken over once its heartbeat has been silent for
  ``worker_timeout_seconds``, long before its lease would run out;
- *housekeeping*: every ``sweep_seconds``, re-queues jobs whose worker died (expired lease) and
  jobs whose queue message was lost, removes abandoned uploads; and sends due webhooks.

A run writes into ``jobs/<id>/work-<n>`` and publishes by renaming it to ``out-<n>``, then
records it with a write fenced to run ``n``; leftovers of dead runs are removed when the next
run starts, so each job ends with exactly one output directory.

The pipeline runs in the job's directory on paths relative to it (``input/audio.wav``,
``work-1/result.mp4``, ``../<subject's job>/out-1/subject``): the library cites the paths it is
given, so its error messages and reports never name the data dir.

While the job store or the queue is unreachable (:mod:`app.outages`) a worker takes no new job
(its claim waits for the store), skips progress writes, and retries recording a job's end until
the store is back, so an outage delays jobs but fails none.
"""

from __future__ import annotations

import contextlib
import errno
import importlib
import json
import logging
import os
import re
import secrets
import shutil
import signal
import socket
import threading
import time
from pathlib import Path
from typing import Any

import httpx

from app import files, webhooks
from app.auth import KeyRing
from app.outages import Unavailable, down_dependency, retrying
from app.queue import JobQueue
from app.runs import LeaseLost, Run
from app.settings import ConfigError, Settings
from app.supervisor import PARENT_ENV
from app.store import CANCELED, FAILED, QUEUED, SUBJECT_JOB, SUCCEEDED, Store
from rewrite.errors import Canceled, UserError

log = logging.getLogger("rewrite.worker")

_STALE_UPLOAD_SECONDS = 3600.0
_EXPIRE_BATCH = 200  # jobs and idempotency records per sweep


class Worker:
    """One worker process: huey's consumer running one job at a time, plus the heartbeat and
    housekeeping threads (see the module docstring)."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        settings.data_dir.mkdir(parents=True, exist_ok=True)
        self.store = Store(settings.store_url)
        self.queue = JobQueue(settings, handler=self.run_job)
        self.keys: KeyRing | None = None  # for the per-key quota of running jobs, read when needed
        self._keys_error: str | None = None  # why the keys could not be read, as last logged
        self.id = f"{socket.gethostname()}:{os.getpid()}:{secrets.token_hex(3)}"
        self.started_at = time.time()
        self.current: Run | None = None
        self.stopping = threading.Event()
        self.webhooks_due = threading.Event()
        self._store_ok_since: float | None = None  # monotonic time of the first heartbeat since an outage

    # --- running a job -------------------------------------------------------------------------

    def run_job(self, job_id: str) -> None:
        """The queue's task: claim job ``job_id`` and run it, unless the store says it is not ours to run."""
        # waits while the store is down: this process takes no other job meanwhile
        row = retrying(lambda: self.store.claim(job_id, self.id, self.settings.lease_seconds,
                                                running_limit=self._running_limit),
                       f"job {job_id}: claim", log, stop=self.stopping)
        if row is None:
            return  # canceled, finished, or taken by another worker: a stale or duplicate message
        run = Run(self.store, self.settings, row)
        self.current = run
        try:
            self._execute(run)
        finally:
            self.current = None
            self.webhooks_due.set()

    def _running_limit(self, owner: str) -> int | None:
        """The owner's quota of running jobs: from the keys (file), else the service default."""
        try:
            if self.keys is None:
                self.keys = KeyRing(self.settings)
            running = self.keys.quota(owner).running
        except ConfigError as error:  # e.g. the keys file is only on the API hosts
            if str(error) != self._keys_error:  # once until it changes or is fixed, not on every claim
                log.warning("per-key quotas unknown here (%s); using REWRITE_QUOTA_RUNNING", error)
                self._keys_error = str(error)
            return self.settings.quota_running or None
        self._keys_error = None
        return running

    def _execute(self, run: Run) -> None:
        """Run the pipeline into a fresh ``work-<n>`` and record the outcome; never raises for a job's failure."""
        data = self.settings.data_dir
        work = files.work_dir(data, run.job_id, run.attempt)
        kind = run.row.kind
        log.info("job %s: run %d (%s) started", run.job_id, run.attempt, kind)
        try:
            files.remove_runs(data, run.job_id)
            work.mkdir(parents=True)
            with contextlib.chdir(files.job_dir(data, run.job_id)):
                relative_work = Path(work.name)
                outcome = (self._build_subject if kind == SUBJECT_JOB else self._dub)(run, relative_work)
        except LeaseLost:
            log.warning("job %s: run %d lost its lease; dropping its work", run.job_id, run.attempt)
            shutil.rmtree(work, ignore_errors=True)
            return
        except Canceled:
            shutil.rmtree(work, ignore_errors=True)
            self._end(run, CANCELED)
            return
        except UserError as error:
            shutil.rmtree(work, ignore_errors=True)
            if _disk_full(error):
                self._disk_full_end(run)
            else:
                self._end(run, FAILED, error_code=error.code,
                          error_message=files.with_client_names(str(error), run.row.inputs or {}))
            return
        except Unavailable:  # stopping during an outage: the sweep re-runs the job
            shutil.rmtree(work, ignore_errors=True)
            return
        except Exception as error:  # a bug or a broken environment: record it, keep the worker alive
            shutil.rmtree(work, ignore_errors=True)
            if _disk_full(error):
                self._disk_full_end(run)
                return
            log.exception("job %s: run %d crashed", run.job_id, run.attempt)
            self._end(run, FAILED, error_code="internal",
                      error_message=f"internal error in stage {run._stage or 'start'} ({type(error).__name__}); "
                                    "the operators have the details in the worker log")
            return
        out = files.out_dir(data, run.job_id, run.attempt)
        os.rename(work, out)
        artifacts, subject_path, report = outcome
        subject = None
        if subject_path is not None:
            subject = {"path": files.relative(data, out / subject_path), "report": report}
        if self._end(run, SUCCEEDED, subject=subject, output_dir=files.relative(data, out), artifacts=artifacts,
                     stage=None, progress=1.0, result_bytes=files.stored_bytes([out])):
            files.remove_runs(data, run.job_id, keep=out)
        else:
            shutil.rmtree(out, ignore_errors=True)

    def _disk_full_end(self, run: Run) -> None:
        """Fail a run that found the data dir full (its work dir is already removed)."""
        log.error("job %s: run %d: no space left in the data dir", run.job_id, run.attempt)
        self._end(run, FAILED, error_code="disk_full",
                  error_message="the service ran out of disk space while making this job's output; nothing was "
                                "kept; submit it again later (the operators see it in the worker log)")

    def _end(self, run: Run, state: str, *, subject: dict[str, Any] | None = None, **values: Any) -> bool:
        """Record the run's final state, fenced to this run; False if the run had lost the job meanwhile."""
        values.setdefault("stages", run.stages)
        ended = retrying(lambda: self.store.finish(run.job_id, run.attempt, state, subject=subject, **values),
                         f"job {run.job_id}: recording its end", log, stop=self.stopping)
        if not ended:
            log.warning("job %s: run %d ended (%s) after losing its lease; discarded", run.job_id, run.attempt, state)
            return False
        log.info("job %s: run %d %s", run.job_id, run.attempt, state)
        if run.row.kind == SUBJECT_JOB:
            retrying(lambda: self._subject_ended(run.row.subject_id, state, values.get("error_message")),
                     f"job {run.job_id}: releasing the subject's waiting jobs", log, stop=self.stopping)
        return True

    def _subject_ended(self, subject_id: str, state: str, message: str | None) -> None:
        """Release (or fail) the dub jobs that were waiting for this subject."""
        if state == SUCCEEDED:
            waiting = self.store.waiting_for_subject(subject_id)
            if waiting:
                self.store.mark_enqueued(waiting)
                for job_id in waiting:
                    self.queue.enqueue(job_id)
        else:
            why = f"the subject's analysis {state}" + (f": {message}" if message else "")
            self.store.fail_waiting(subject_id, "subject_failed", f"{why}; create a new subject")

    def _build_subject(self, run: Run, work: Path) -> tuple[dict[str, str], str, Any]:
        """A subject job: build the subject in ``work``; returns (artifacts, subject dir, its report).
        Runs in the job's directory (see the module docstring)."""
        from rewrite import pipeline
        from rewrite.face.track import parse_person

        folder = Path(files.INPUT)
        count = len(run.row.inputs["videos"])
        videos = [_one(folder, f"video-{i}") for i in range(count)]
        transcripts = [_text(folder / f"transcript-{i}.txt") for i in range(count)]
        alignments = [next(folder.glob(f"alignment-{i}.*"), None) for i in range(count)]
        person = parse_person((run.row.options or {}).get("person", "auto"))
        pipeline.build_subject(videos, work / "subject", transcripts=transcripts, alignments=alignments,
                               person=person, progress=run.progress)
        report_file = work / "subject" / "report.json"
        if not report_file.exists():
            return {}, "subject", None
        shutil.copyfile(report_file, work / "report.json")
        return {"report.json": "report.json"}, "subject", json.loads(report_file.read_text(encoding="utf-8"))

    def _dub(self, run: Run, work: Path) -> tuple[dict[str, str], None, None]:
        """A dub job: dub into ``work/result.mp4`` and gather the side files as artifacts (in ``work``).
        Runs in the job's directory (see the module docstring)."""
        from rewrite import pipeline
        from rewrite.face.track import parse_person

        subject = retrying(lambda: self.store.get_subject(None, run.row.subject_id), f"job {run.job_id}: subject",
                           log, stop=self.stopping)
        if subject is None or subject.path is None:
            raise SubjectGone(f"subject {run.row.subject_id!r} was deleted before this job ran; "
                              "create the subject again")
        folder = Path(files.INPUT)
        options = run.row.options or {}
        background = next(folder.glob("background.*"), None)
        out_path = work / "result.mp4"
        person = parse_person(options.get("person", "auto"))
        subject_dir = Path(os.path.relpath(self.settings.data_dir / subject.path,
                                           files.job_dir(self.settings.data_dir, run.job_id)))
        if "lines" in options:  # a batch of lines into one edit
            lines = [pipeline.LineRequest(_one(folder, f"line-{n}"), t["at"], t["until"],
                                          _text(folder / f"transcript-{n}.txt"))
                     for n, t in enumerate(options["lines"])]
            result = pipeline.dub_lines(subject_dir, background, lines, out_path, alpha=options.get("alpha"),
                                        person=person, progress=run.progress)
        else:
            result = pipeline.dub(subject_dir, _one(folder, "audio"), out_path,
                                  transcript=_text(folder / "transcript.txt"),
                                  alignment=next(folder.glob("alignment.*"), None), alpha=options.get("alpha"),
                                  background=background, debug=tuple(options.get("debug", ())),
                                  at=options.get("at"), until=options.get("until"), person=person,
                                  progress=run.progress)
        if Path(result.video) != out_path:
            os.replace(result.video, out_path)
        artifacts = {}
        for name, path in result.artifacts.items():
            name = re.sub(r"[^A-Za-z0-9._-]", "_", name)
            path = Path(path)
            if not path.resolve().is_relative_to(work.resolve()):
                (work / "artifacts").mkdir(exist_ok=True)
                path = Path(shutil.move(path, work / "artifacts" / name))
            artifacts[name] = os.path.relpath(path, work)
        return artifacts, None, None

    def _heartbeat_loop(self) -> None:
        """Record that this process is alive and renew the running job's lease, four times per
        timeout, so that a live worker keeps its job and a dead one loses it within the timeout."""
        outage = False
        while True:
            try:
                self._check_in(self.current)
                if self._store_ok_since is None:
                    self._store_ok_since = time.monotonic()
                if outage:
                    log.warning("heartbeat: the job store is back")
                outage = False
            except Exception as error:  # keep trying; the lease and the timeout decide
                self._store_ok_since = None
                if down_dependency(error) is None:
                    log.exception("heartbeat failed")
                elif not outage:
                    log.warning("heartbeat: the job store is unreachable (%s); retrying", type(error).__name__)
                outage = True
            if self.stopping.wait(self.settings.checkin_seconds):
                return

    def _check_in(self, run: Run | None = None) -> None:
        """The process heartbeat (``workers.seen_at``, which ``/readyz`` and takeovers read) and,
        in the same write, the renewal of the running job's lease; notes a cancel request or a
        lost lease for :meth:`Run.progress`."""
        answer = self.store.worker_seen(self.id, socket.gethostname(), os.getpid(), self.started_at,
                                        run=(run.job_id, run.attempt) if run is not None else None,
                                        lease_seconds=self.settings.lease_seconds)
        if run is not None:
            run.note_lease(answer)

    def _housekeeping_loop(self) -> None:
        """Check in, sweep, deliver due webhooks; stop if the supervising ``rewrite serve`` is gone."""
        next_sweep = 0.0
        supervisor = os.environ.get(PARENT_ENV)
        with httpx.Client() as client:
            while not self.stopping.is_set():
                if supervisor is not None and os.getppid() != int(supervisor):
                    log.warning("rewrite serve (pid %s) is gone; stopping", supervisor)
                    os.kill(os.getpid(), signal.SIGTERM)  # the consumer's own graceful path
                    return
                try:
                    now = time.monotonic()
                    if now >= next_sweep:
                        self.sweep()
                        next_sweep = now + self.settings.sweep_seconds
                    for row in self.store.due_webhooks():
                        webhooks.deliver(self.settings, self.store, row, client)
                except Exception as error:
                    if down_dependency(error) is None:
                        log.exception("housekeeping failed; retrying")
                    else:  # the heartbeat logs the outage once
                        log.debug("housekeeping: the %s is unreachable", down_dependency(error))
                self.webhooks_due.wait(1.0)
                self.webhooks_due.clear()

    def sweep(self) -> None:
        """Recover what crashes lose: runs whose worker died, queue messages that vanished.

        A run is taken over when its lease expired or, once this process has reached the store
        for a whole timeout (after an outage every worker's last check-in looks old), when its
        worker process has been silent for ``worker_timeout_seconds``.
        """
        timeout = self.settings.worker_timeout_seconds
        ok_since = self._store_ok_since
        silent_since = time.time() - timeout if ok_since is not None and time.monotonic() - ok_since > timeout else None
        for run in self.store.expired_runs(silent_since):
            state = self.store.recover(run["id"], run["attempt"], self.settings.max_attempts, silent_since)
            if state is None:
                continue
            why = "its lease expired" if run["lease_until"] < time.time() else "its worker's heartbeat stopped"
            log.warning("job %s: run %d taken over (%s); job now %s", run["id"], run["attempt"], why, state)
            if state == QUEUED:
                self.queue.enqueue(run["id"])
            elif run["kind"] == SUBJECT_JOB:
                self._subject_ended(run["subject_id"], state, None)
        stale = self.store.stale_queued(time.time() - self.settings.sweep_seconds)
        if stale:
            pending = self.queue.pending_job_ids()
            lost = [job["id"] for job in stale if job["id"] not in pending]
            if lost:
                log.warning("re-queueing %d job(s) whose queue message was lost", len(lost))
                self.store.mark_enqueued(lost)
                for job_id in lost:
                    self.queue.enqueue(job_id)
        files.remove_stale_uploads(self.settings.data_dir, _STALE_UPLOAD_SECONDS)
        self.expire()

    def expire(self) -> None:
        """Retention: delete the files of dub jobs that ended ``REWRITE_RETENTION`` ago, and old
        idempotency records, in bounded batches (a backlog is worked off over several sweeps)."""
        before = time.time() - self.settings.retention_seconds
        expired = self.store.expire_jobs(before, _EXPIRE_BATCH)
        for job_id in expired:
            shutil.rmtree(files.job_dir(self.settings.data_dir, job_id), ignore_errors=True)
        forgotten = self.store.expire_idempotency(before, _EXPIRE_BATCH)
        if expired or forgotten:
            log.info("retention: %d job(s) expired, %d idempotency record(s) forgotten", len(expired), forgotten)

    # --- process -------------------------------------------------------------------------------

    def serve(self) -> None:
        """Run until SIGINT/SIGTERM; a job still running then goes back to the queue.

        The pipeline is imported (a broken install fails here, not in a job) and warmed up before
        the worker first checks in, so ``/readyz`` counts only workers whose next job runs at full
        speed; a SIGTERM meanwhile just ends the process, which holds no job yet.
        """
        importlib.import_module("rewrite.pipeline")
        self.store.create_schema()
        self.sweep()
        if self.settings.warm_up:
            _warm_up()
        self._check_in()  # before the first claim, so no sweep mistakes this worker's runs for a dead one's
        threads = [threading.Thread(target=self._heartbeat_loop, name="heartbeat", daemon=True),
                   threading.Thread(target=self._housekeeping_loop, name="housekeeping", daemon=True)]
        for thread in threads:
            thread.start()
        consumer = self.queue.huey.create_consumer(
            workers=1, worker_type="thread", periodic=False, initial_delay=0.05, backoff=1.5,
            max_delay=0.5, check_worker_health=True)
        log.info("worker %s ready (queue %s, store %s)", self.id,
                 "redis" if self.queue.blocking else "sqlite", self.store.url.split(":")[0])
        try:
            consumer.run()
        finally:
            self.stopping.set()
            run = self.current
            if run is not None and self.store.release(run.job_id, run.attempt):
                self.queue.enqueue(run.job_id)
                log.warning("job %s handed back to the queue (worker stopping)", run.job_id)
            self.store.worker_gone(self.id)


class SubjectGone(UserError):
    """The dub's subject was deleted between the job's creation and its run."""

    code = "subject_missing"


def _disk_full(error: BaseException) -> bool:
    """Whether ``error`` (or what caused it) is a write that found no space left on the device."""
    seen: BaseException | None = error
    while seen is not None:
        if isinstance(seen, OSError) and seen.errno in (errno.ENOSPC, errno.EDQUOT):
            return True
        seen = seen.__cause__ or seen.__context__
    return False


def _one(folder: Path, stem: str) -> Path:
    """The input file ``stem.<ext>`` (its extension comes from probing)."""
    matches = sorted(folder.glob(f"{stem}.*"))
    if len(matches) != 1:
        raise FileNotFoundError(f"{folder}/{stem}.*: expected one input file, found {len(matches)}")
    return matches[0]


def _warm_up() -> None:
    """:func:`rewrite.pipeline.warm_up`, logged; a failure is only logged, since a job that hits
    the same problem records it for its client, while a worker that exits is restarted in a loop."""
    from rewrite.pipeline import warm_up

    start = time.perf_counter()
    try:
        parts = warm_up()
    except Exception:
        log.exception("warm-up failed; taking jobs anyway (the first one pays the one-off costs)")
        return
    log.info("warmed up in %.1f s (%s)", time.perf_counter() - start,
             ", ".join(f"{name} {seconds:.1f} s" for name, seconds in parts.items()))


def _text(path: Path) -> str | None:
    """An input transcript's text, or None when the job has none."""
    return path.read_text(encoding="utf-8").strip() if path.exists() else None


def main() -> None:
    """Entry point of a worker process (``rewrite worker``; ``rewrite serve`` starts several)."""
    settings = Settings()
    logging.basicConfig(level=settings.log_level.upper(),
                        format="%(asctime)s %(levelname)s %(name)s[%(process)d]: %(message)s")
    os.nice(settings.worker_nice)
    Worker(settings).serve()
    # Everything is in the store and the data dir by now; skip the interpreter's finalisation of
    # the numeric libraries, which takes seconds and would delay a restart or a scale-down.
    logging.shutdown()
    os._exit(0)


if __name__ == "__main__":
    main()
