"""The job store: subjects, jobs, batches, idempotency keys and live workers, in SQLite or
PostgreSQL through SQLAlchemy Core (one code path for both).

The store, not the queue, is the source of truth. A queue message only says "look at job X";
every state change is a single conditional ``UPDATE ... WHERE state = ...`` so that concurrent
workers, sweeps and API calls cannot both win. A running job carries a *lease* (``lease_until``)
that its worker renews; an expired lease means the worker died (huey drops a message once it is
dequeued, so nothing else would notice), and the sweep puts the job back in the queue. The run
number ``attempt`` fences every write of a run, so a worker that lost its lease can no longer
change the job, and exactly one run's result is ever recorded.

The store is split by concern, over one :class:`~app.store.engine.Database` (engines and
transactions): :mod:`~app.store.catalog` (the API's subjects, batches, jobs, idempotency and
retention), :mod:`~app.store.runs` (workers running jobs, recovery), :mod:`~app.store.outbox`
(webhook deliveries) and :mod:`~app.store.registry` (live workers, metrics); the tables are in
:mod:`~app.store.schema` and the records it returns in :mod:`app.records`.
"""

from __future__ import annotations

from app.records import DUB_JOB, FINAL_STATES, SUBJECT_JOB
from app.store.catalog import Catalog
from app.store.outbox import Outbox
from app.store.registry import Registry
from app.store.runs import Runs
from app.store.schema import (CANCELED, FAILED, JOB_STATES, QUEUED, RUNNING, SUCCEEDED, Row, batches, decode_cursor,
                              encode_cursor, idempotency, jobs, new_id, subjects, workers)

__all__ = ["CANCELED", "DUB_JOB", "FAILED", "FINAL_STATES", "JOB_STATES", "QUEUED", "RUNNING", "SUBJECT_JOB",
           "SUCCEEDED", "Row", "Store", "batches", "decode_cursor", "encode_cursor", "idempotency", "jobs", "new_id",
           "subjects", "workers"]


class Store(Catalog, Runs, Outbox, Registry):
    """Every query the API and the workers make, as short transactions."""
