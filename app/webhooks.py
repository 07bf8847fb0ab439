"""Webhook delivery: when a job ends, POST its final record to the job's ``webhook_url``.

Signed like Stripe's: ``Rewrite-Signature: t=<unix time>,v1=<hex HMAC-SHA256 of "<t>.<body>">``
with the API key's secret (``GET /v1/webhook-secret``; :func:`rewrite.client.verify_webhook`
checks it). Deliveries are tried until one gets a 2xx, with exponential backoff, and are
at-least-once: a receiver deduplicates by the ``Rewrite-Delivery`` header.
"""

from __future__ import annotations

import json
import logging
import time

import httpx

from app.auth import webhook_secret
from app.schemas import job_view
from app.settings import Settings
from app.store import Row, Store
from rewrite import __version__
from rewrite.client import sign_webhook

log = logging.getLogger("rewrite.webhooks")


def payload(row: Row) -> bytes:
    """The body POSTed for a job that ended: the event name and the job as ``GET /v1/jobs/{id}`` shows it."""
    return json.dumps({"event": f"job.{row['state']}", "job": job_view(row, time.time()).model_dump(mode="json")},
                      separators=(",", ":")).encode()


def deliver(settings: Settings, store: Store, row: Row, client: httpx.Client) -> None:
    """Try the next delivery of one due webhook (skipped if another worker took it)."""
    attempts = row["webhook_attempts"]
    if not store.claim_webhook(row["id"], attempts, hold_seconds=settings.webhook_timeout_seconds + 30):
        return
    body = payload(row)
    headers = {
        "Content-Type": "application/json",
        "User-Agent": f"video-rewrite/{__version__}",
        "Rewrite-Event": f"job.{row['state']}",
        "Rewrite-Delivery": f"{row['id']}.{row['state']}",
        "Rewrite-Signature": sign_webhook(webhook_secret(settings, row["owner"]), body, int(time.time())),
    }
    error: str | None = None
    try:
        response = client.post(row["webhook_url"], content=body, headers=headers,
                               timeout=settings.webhook_timeout_seconds)
        if not 200 <= response.status_code < 300:
            error = f"HTTP {response.status_code} from the receiver"
    except httpx.HTTPError as failure:
        error = f"{type(failure).__name__}: {failure}"
    number = attempts + 1
    if error is None:
        store.webhook_outcome(row["id"], state="delivered", error=None, next_at=None)
    elif number >= settings.webhook_attempts:
        log.warning("webhook of %s failed %d times, giving up: %s", row["id"], number, error)
        store.webhook_outcome(row["id"], state="failed", error=error, next_at=None)
    else:
        delay = settings.webhook_backoff_seconds * 2 ** (number - 1)
        store.webhook_outcome(row["id"], state="pending", error=error, next_at=time.time() + delay)
