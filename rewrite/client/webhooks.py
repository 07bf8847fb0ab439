"""Webhook signatures: how the service signs a delivery and how a receiver checks it (no HTTP here)."""

from __future__ import annotations

import hashlib
import hmac
import json
import time
from typing import Any

from rewrite.client.errors import WebhookError


def sign_webhook(secret: str, body: bytes, timestamp: int) -> str:
    """The ``Rewrite-Signature`` header value: ``t=<timestamp>,v1=<HMAC-SHA256 of "t.body">``."""
    digest = hmac.new(secret.encode(), f"{timestamp}.".encode() + body, hashlib.sha256).hexdigest()
    return f"t={timestamp},v1={digest}"


def verify_webhook(secret: str, body: bytes, signature: str, *, tolerance: float = 300.0,
                   now: float | None = None) -> dict[str, Any]:
    """Check a webhook delivery and return its JSON payload.

    ``signature`` is the ``Rewrite-Signature`` header; a delivery older (or newer) than
    ``tolerance`` seconds is refused, so a captured request cannot be replayed later.
    """
    parts = dict(item.split("=", 1) for item in signature.split(",") if "=" in item)
    try:
        timestamp = int(parts["t"])
    except (KeyError, ValueError):
        raise WebhookError("the Rewrite-Signature header has no timestamp") from None
    if abs((time.time() if now is None else now) - timestamp) > tolerance:
        raise WebhookError(f"the webhook timestamp is more than {tolerance:g} s off; refusing a replay")
    if not hmac.compare_digest(sign_webhook(secret, body, timestamp), f"t={timestamp},v1={parts.get('v1', '')}"):
        raise WebhookError("the webhook signature does not match; check the secret (GET /v1/webhook-secret)")
    return json.loads(body)
