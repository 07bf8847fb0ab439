"""Worker processes: take jobs from the queue and run them through :mod:`rewrite.pipeline`.

One process runs one job at a time (the pipeline is CPU-bound; run more processes for more
cores). Besides huey's consumer it runs two threads:

- *heartbeat*: renews the lease of the running job every ``lease_seconds / 4`` and notices a
  cancel request or a lost lease;
- *housekeeping*: every ``sweep_seconds``, re-queues jobs whose worker died (expired lease) and
  jobs whose queue message was lost, removes abandoned uploads; and sends due webhooks.

A run writes into ``jobs/<id>/work-<n>`` and publishes by renaming it to ``out-<n>``, then
records it with a write fenced to run ``n``; leftovers of dead runs are removed when the next
run starts, so each job ends with exactly one output directory.
"""

from __future__ import annotations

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
from app.queue import JobQueue
from app.settings import Settings
from app.supervisor import PARENT_ENV
from app.store import CANCELED, DUB_JOB, FAILED, QUEUED, SUBJECT_JOB, SUCCEEDED, Row, Store
from rewrite.errors import Canceled, UserError

log = logging.getLogger("rewrite.worker")

# Share of a job's total work per pipeline stage, for the overall progress figure.
STAGE_WEIGHTS = {SUBJECT_JOB: {"segment": 0.15, "track": 0.75, "index": 0.10},
                 DUB_JOB: {"segment": 0.2, "select": 0.1, "render": 0.7}}
_PROGRESS_WRITE_SECONDS = 0.5  # at most this often per job (stage changes are written at once)
_STALE_UPLOAD_SECONDS = 3600.0


class LeaseLost(Exception):
    """This run no longer owns its job (its lease expired and the job was re-queued or ended)."""


class Run:
    """One run of one job in this process: the progress callback the pipeline calls, and the
    lease/cancel state the heartbeat thread keeps up to date."""

    def __init__(self, store: Store, settings: Settings, row: Row) -> None:
        self.store = store
        self.settings = settings
        self.row = row
        self.job_id: str = row["id"]
        self.attempt: int = row["attempt"]
        self.weights = STAGE_WEIGHTS[row["kind"]]
        self.canceled = threading.Event()
        self.lost = threading.Event()
        self.stages: dict[str, float] = {}
        self._stage: str | None = None
        self._stage_start = 0.0
        self._last_write = 0.0

    def progress(self, stage: str, fraction: float) -> None:
        """The :class:`rewrite.progress.ProgressFn` given to the pipeline."""
        now = time.monotonic()
        changed = stage != self._stage
        if changed:
            self._stage, self._stage_start = stage, now
        self.stages[stage] = round(now - self._stage_start, 3)
        if changed or now - self._last_write >= _PROGRESS_WRITE_SECONDS:
            self._last_write = now
            self._apply(self.store.report_progress(
                self.job_id, self.attempt, lease_seconds=self.settings.lease_seconds, stage=stage,
                progress=self.overall(stage, fraction), stages=self.stages))
        if self.lost.is_set():
            raise LeaseLost(self.job_id)
        if self.canceled.is_set():
            raise Canceled(f"job {self.job_id} was canceled")

    def overall(self, stage: str, fraction: float) -> float:
        """Progress over the whole job: the stages before ``stage`` by their weights, plus ``fraction`` of it."""
        done = 0.0
        for name, weight in self.weights.items():
            if name == stage:
                return round(min(1.0, done + weight * fraction), 4)
            done += weight
        return round(self.row["progress"] or 0.0, 4)

    def heartbeat(self) -> None:
        """Renew the lease (heartbeat thread); notes a cancel request or a lost lease for :meth:`progress`."""
        self._apply(self.store.report_progress(self.job_id, self.attempt, lease_seconds=self.settings.lease_seconds))

    def _apply(self, cancel_requested: bool | None) -> None:
        """Act on the store's answer to a lease renewal: None = the lease is lost."""
        if cancel_requested is None:
            self.lost.set()
        elif cancel_requested:
            self.canceled.set()


class Worker:
    """One worker process: huey's consumer running one job at a time, plus the heartbeat and
    housekeeping threads (see the module docstring)."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        settings.data_dir.mkdir(parents=True, exist_ok=True)
        self.store = Store(settings.store_url)
        self.queue = JobQueue(settings, handler=self.run_job)
        self.id = f"{socket.gethostname()}:{os.getpid()}:{secrets.token_hex(3)}"
        self.started_at = time.time()
        self.current: Run | None = None
        self.stopping = threading.Event()
        self.webhooks_due = threading.Event()

    # --- running a job -------------------------------------------------------------------------

    def run_job(self, job_id: str) -> None:
        """The queue's task: claim job ``job_id`` and run it, unless the store says it is not ours to run."""
        row = self.store.claim(job_id, self.id, self.settings.lease_seconds)
        if row is None:
            return  # canceled, finished, or taken by another worker: a stale or duplicate message
        run = Run(self.store, self.settings, row)
        self.current = run
        try:
            self._execute(run)
        finally:
            self.current = None
            self.webhooks_due.set()

    def _execute(self, run: Run) -> None:
        """Run the pipeline into a fresh ``work-<n>`` and record the outcome; never raises for a job's failure."""
        data = self.settings.data_dir
        files.remove_runs(data, run.job_id)
        work = files.work_dir(data, run.job_id, run.attempt)
        work.mkdir(parents=True)
        kind = run.row["kind"]
        log.info("job %s: run %d (%s) started", run.job_id, run.attempt, kind)
        try:
            if kind == SUBJECT_JOB:
                outcome = self._build_subject(run, work)
            else:
                outcome = self._dub(run, work)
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
            self._end(run, FAILED, error_code=error.code, error_message=self._public(run, str(error)))
            return
        except Exception as error:  # a bug or a broken environment: record it, keep the worker alive
            log.exception("job %s: run %d crashed", run.job_id, run.attempt)
            shutil.rmtree(work, ignore_errors=True)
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
                     stage=None, progress=1.0):
            files.remove_runs(data, run.job_id, keep=out)
        else:
            shutil.rmtree(out, ignore_errors=True)

    def _end(self, run: Run, state: str, *, subject: dict[str, Any] | None = None, **values: Any) -> bool:
        """Record the run's final state, fenced to this run; False if the run had lost the job meanwhile."""
        values.setdefault("stages", run.stages)
        ended = self.store.finish(run.job_id, run.attempt, state, subject=subject, **values)
        if not ended:
            log.warning("job %s: run %d ended (%s) after losing its lease; discarded", run.job_id, run.attempt, state)
            return False
        log.info("job %s: run %d %s", run.job_id, run.attempt, state)
        if run.row["kind"] == SUBJECT_JOB:
            self._subject_ended(run.row["subject_id"], state, values.get("error_message"))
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
        """A subject job: build the subject in ``work``; returns (artifacts, subject dir, its report)."""
        from rewrite import pipeline

        folder = files.input_dir(self.settings.data_dir, run.job_id)
        count = len(run.row["inputs"]["videos"])
        videos = [_one(folder, f"video-{i}") for i in range(count)]
        transcripts = [_text(folder / f"transcript-{i}.txt") for i in range(count)]
        alignments = [next(folder.glob(f"alignment-{i}.*"), None) for i in range(count)]
        pipeline.build_subject(videos, work / "subject", transcripts=transcripts, alignments=alignments,
                               progress=run.progress)
        report_file = work / "subject" / "report.json"
        if not report_file.exists():
            return {}, "subject", None
        # The client's copy names the client's files, not ours (warnings cite the footage).
        report = self._public_json(run, json.loads(report_file.read_text(encoding="utf-8")))
        (work / "report.json").write_text(json.dumps(report, indent=1) + "\n", encoding="utf-8")
        return {"report.json": "report.json"}, "subject", report

    def _dub(self, run: Run, work: Path) -> tuple[dict[str, str], None, None]:
        """A dub job: dub into ``work/result.mp4`` and gather the side files as artifacts (in ``work``)."""
        from rewrite import pipeline

        subject = self.store.get_subject(None, run.row["subject_id"])
        if subject is None or subject["path"] is None:
            raise SubjectGone(f"subject {run.row['subject_id']!r} was deleted before this job ran; "
                              "create the subject again")
        folder = files.input_dir(self.settings.data_dir, run.job_id)
        options = run.row["options"] or {}
        background = folder.glob("background.*")
        out_path = work / "result.mp4"
        result = pipeline.dub(self.settings.data_dir / subject["path"], _one(folder, "audio"), out_path,
                              transcript=_text(folder / "transcript.txt"), alignment=next(folder.glob("alignment.*"), None),
                              alpha=options.get("alpha"),
                              background=next(background, None), debug=tuple(options.get("debug", ())),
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
            if path.suffix == ".json":  # reports may cite our paths (e.g. the subject directory)
                report = self._public_json(run, json.loads(path.read_text(encoding="utf-8")))
                path.write_text(json.dumps(report, indent=1) + "\n", encoding="utf-8")
            artifacts[name] = os.path.relpath(path, work)
        return artifacts, None, None

    def _public(self, run: Run, message: str) -> str:
        """An error message fit for the client: our file paths replaced by the client's names."""
        data = str(self.settings.data_dir)
        inputs = run.row["inputs"] or {}
        named = {f"video-{i}": video["filename"] for i, video in enumerate(inputs.get("videos", []))}
        for key in ("audio", "background"):
            if isinstance(inputs.get(key), dict):
                named[key] = inputs[key]["filename"]

        def rename(match: re.Match[str]) -> str:
            stem = Path(match.group(0)).stem
            return repr(named[stem]) if stem in named else Path(match.group(0)).name

        return re.sub(re.escape(data) + r"/[^\s:'\"]*", rename, message)

    def _public_json(self, run: Run, value: Any) -> Any:
        """:meth:`_public` applied to every string of a JSON document."""
        if isinstance(value, str):
            return self._public(run, value)
        if isinstance(value, list):
            return [self._public_json(run, item) for item in value]
        if isinstance(value, dict):
            return {key: self._public_json(run, item) for key, item in value.items()}
        return value

    # --- background threads --------------------------------------------------------------------

    def _heartbeat_loop(self) -> None:
        """Renew the running job's lease four times per lease period, so that a live worker keeps it."""
        while not self.stopping.wait(self.settings.lease_seconds / 4):
            run = self.current
            if run is not None:
                try:
                    run.heartbeat()
                except Exception:  # the store is unreachable: keep trying; the lease decides
                    log.exception("heartbeat failed")

    def _housekeeping_loop(self) -> None:
        """Check in, sweep, deliver due webhooks; stop if the supervising ``rewrite serve`` is gone."""
        next_sweep = 0.0
        next_seen = 0.0
        supervisor = os.environ.get(PARENT_ENV)
        with httpx.Client() as client:
            while not self.stopping.is_set():
                if supervisor is not None and os.getppid() != int(supervisor):
                    log.warning("rewrite serve (pid %s) is gone; stopping", supervisor)
                    os.kill(os.getpid(), signal.SIGTERM)  # the consumer's own graceful path
                    return
                try:
                    now = time.monotonic()
                    if now >= next_seen:
                        self.store.worker_seen(self.id, socket.gethostname(), os.getpid(), self.started_at)
                        next_seen = now + self.settings.checkin_seconds
                    if now >= next_sweep:
                        self.sweep()
                        next_sweep = now + self.settings.sweep_seconds
                    for row in self.store.due_webhooks():
                        webhooks.deliver(self.settings, self.store, row, client)
                except Exception:
                    log.exception("housekeeping failed; retrying")
                self.webhooks_due.wait(1.0)
                self.webhooks_due.clear()

    def sweep(self) -> None:
        """Recover what crashes lose: runs whose worker died, queue messages that vanished."""
        for run in self.store.expired_runs():
            state = self.store.recover(run["id"], run["attempt"], self.settings.max_attempts)
            if state is None:
                continue
            log.warning("job %s: run %d's worker stopped renewing its lease; job now %s", run["id"], run["attempt"], state)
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

    # --- process -------------------------------------------------------------------------------

    def serve(self) -> None:
        """Run until SIGINT/SIGTERM; a job still running then goes back to the queue.

        The pipeline is imported (a broken install fails here, not in a job) and warmed up before
        the worker first checks in, so ``/readyz`` counts only workers whose next job runs at full
        speed; a SIGTERM meanwhile just ends the process, which holds no job yet.
        """
        from rewrite import pipeline  # noqa: F401

        self.store.create_schema()
        self.sweep()
        if self.settings.warm_up:
            _warm_up()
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
