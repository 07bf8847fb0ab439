"""One run of one job in a worker process (:mod:`app.worker`): the progress callback the
pipeline calls, which records progress at most every half second and renews the lease, and the
cancel/lost-lease state that stops the pipeline at its next progress call."""

from __future__ import annotations

import logging
import threading
import time

from app.outages import down_dependency
from app.records import DUB_JOB, SUBJECT_JOB, Job
from app.settings import Settings
from app.store import Store
from rewrite.errors import Canceled

log = logging.getLogger("rewrite.worker")

# Share of a job's total work per pipeline stage, for the overall progress figure.
STAGE_WEIGHTS = {SUBJECT_JOB: {"segment": 0.15, "track": 0.75, "index": 0.10},
                 DUB_JOB: {"segment": 0.2, "select": 0.1, "render": 0.7}}
_PROGRESS_WRITE_SECONDS = 0.5  # at most this often per job (stage changes are written at once)


class LeaseLost(Exception):
    """This run no longer owns its job (its lease expired and the job was re-queued or ended)."""


class Run:
    """One run of one job in this process: the progress callback the pipeline calls, and the
    lease/cancel state the heartbeat thread keeps up to date."""

    def __init__(self, store: Store, settings: Settings, row: Job) -> None:
        self.store = store
        self.settings = settings
        self.row = row
        self.job_id: str = row.id
        self.attempt: int = row.attempt
        self.weights = STAGE_WEIGHTS[row.kind]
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
            try:
                self.note_lease(self.store.report_progress(
                    self.job_id, self.attempt, lease_seconds=self.settings.lease_seconds, stage=stage,
                    progress=self.overall(stage, fraction), stages=self.stages))
            except Exception as error:  # the store is down: progress can wait, the job goes on
                if down_dependency(error) is None:
                    raise
                log.warning("job %s: progress not recorded (%s unreachable)", self.job_id, down_dependency(error))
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
        return round(self.row.progress or 0.0, 4)

    def note_lease(self, cancel_requested: bool | None) -> None:
        """Act on the store's answer to a lease renewal: None = the lease is lost."""
        if cancel_requested is None:
            self.lost.set()
        elif cancel_requested:
            self.canceled.set()
