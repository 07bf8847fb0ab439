"""The webhook outbox: a job that ends with a ``webhook_url`` is due for delivery in the same
transaction (``webhook_state`` pending); workers claim deliveries one attempt at a time and record
each outcome (:mod:`app.webhooks`)."""

from __future__ import annotations

import time

import sqlalchemy as sa

from app.records import Job
from app.store.engine import Database
from app.store.schema import jobs


class Outbox(Database):
    """Webhook deliveries due, claimed and recorded."""

    def due_webhooks(self, limit: int = 20) -> list[Job]:
        """Jobs with a webhook delivery due now, most overdue first."""
        with self.read() as conn:
            rows = conn.execute(sa.select(jobs).where(
                jobs.c.webhook_state == "pending", jobs.c.webhook_next_at <= time.time())
                .order_by(jobs.c.webhook_next_at).limit(limit)).all()
        return [Job(**r._mapping) for r in rows]

    def claim_webhook(self, job_id: str, attempts: int, hold_seconds: float) -> bool:
        """Take delivery number ``attempts + 1``; others skip it for ``hold_seconds``."""
        now = time.time()
        with self.write() as conn:
            return bool(conn.execute(jobs.update().where(
                jobs.c.id == job_id, jobs.c.webhook_state == "pending", jobs.c.webhook_attempts == attempts,
                jobs.c.webhook_next_at <= now).values(
                webhook_attempts=attempts + 1, webhook_next_at=now + hold_seconds)).rowcount)

    def webhook_outcome(self, job_id: str, *, state: str, error: str | None, next_at: float | None) -> None:
        """Record a delivery's outcome: its state, its error, and when to try again (None: never)."""
        with self.write() as conn:
            conn.execute(jobs.update().where(jobs.c.id == job_id).values(
                webhook_state=state, webhook_error=error, webhook_next_at=next_at))
