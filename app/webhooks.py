"""Webhook delivery: when a job ends, POST its final record to the job's ``webhook_url``.

Signed like Stripe's: ``Rewrite-Signature: t=<unix time>,v1=<hex HMAC-SHA256 of "<t>.<body>">``
with the API key's secret (``GET /v1/webhook-secret``; :func:`rewrite.client.verify_webhook`
checks it). Deliveries are tried until one gets a 2xx, with exponential backoff, and are
at-least-once: a receiver deduplicates by the ``Rewrite-Delivery`` header.

Workers run inside the operator's network, so a webhook URL is a way to make them send requests
there (server-side request forgery: ``http://169.254.169.254/`` is a cloud's metadata service).
Targets must resolve to public addresses only; this is checked when the job is created and again
at each delivery, which connects to the very address it checked (a DNS answer that changes in
between cannot redirect it). ``REWRITE_WEBHOOK_ALLOW_PRIVATE=1`` lifts the rule for local use.
"""

from __future__ import annotations

import ipaddress
import json
import logging
import socket
import time
from urllib.parse import urlsplit, urlunsplit

import httpx

from app.auth import webhook_secret
from app.schemas import job_view
from app.settings import Settings
from app.records import Job
from app.store import Store
from rewrite import __version__
from rewrite.client import sign_webhook

log = logging.getLogger("rewrite.webhooks")


class UnsafeTarget(Exception):
    """A webhook URL that does not resolve, or resolves to an address webhooks may not go to."""


def _kind(address: str) -> str | None:
    """Why an address is not a public unicast one (``"loopback"``, ``"private"``, ...), or None if it is."""
    ip = ipaddress.ip_address(address.split("%")[0])
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        ip = ip.ipv4_mapped
    for kind in ("loopback", "link_local", "multicast", "private", "unspecified", "reserved"):
        if getattr(ip, f"is_{kind}"):
            return kind.replace("_", "-")
    return None if ip.is_global else "non-public"


def checked_addresses(url: str, allow_private: bool) -> list[str]:
    """The addresses ``url``'s host resolves to, all of them public unless ``allow_private``.

    Raises
    ------
    UnsafeTarget
        The host does not resolve, or one of its addresses is loopback, private, link-local,
        multicast or otherwise not public (one bad address refuses the URL: a client cannot
        choose which one a delivery uses).
    """
    parts = urlsplit(url)
    host = parts.hostname or ""
    try:
        port = parts.port or (443 if parts.scheme == "https" else 80)
        found = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError, ValueError) as error:
        raise UnsafeTarget(f"the host {host!r} does not resolve ({getattr(error, 'strerror', None) or error}); "
                           "give a URL whose host has a public DNS name or address") from None
    addresses = list(dict.fromkeys(str(info[4][0]) for info in found))
    if not allow_private:
        for address in addresses:
            kind = _kind(address)
            if kind is not None:
                raise UnsafeTarget(f"the host {host!r} resolves to {address}, a {kind} address; webhooks are only "
                                   "sent to public addresses (an operator can allow private ones with "
                                   "REWRITE_WEBHOOK_ALLOW_PRIVATE=1)")
    return addresses


def _pinned(url: str, address: str) -> tuple[str, dict[str, str], dict[str, str]]:
    """``url`` with its host replaced by the checked ``address``: (url, Host header, TLS server name),
    so the connection goes where the check looked while the receiver still sees its own name."""
    parts = urlsplit(url)
    literal = f"[{address}]" if ":" in address else address
    netloc = literal if parts.port is None else f"{literal}:{parts.port}"
    host_header = parts.netloc.rpartition("@")[2]
    extensions = {"sni_hostname": parts.hostname or ""} if parts.scheme == "https" else {}
    return urlunsplit(parts._replace(netloc=netloc)), {"Host": host_header}, extensions


def payload(row: Job, retention: float | None = None) -> bytes:
    """The body POSTed for a job that ended: the event name and the job as ``GET /v1/jobs/{id}`` shows it."""
    job = job_view(row, time.time(), retention=retention).model_dump(mode="json")
    return json.dumps({"event": f"job.{row.state}", "job": job},
                      separators=(",", ":")).encode()


def deliver(settings: Settings, store: Store, row: Job, client: httpx.Client) -> None:
    """Try the next delivery of one due webhook (skipped if another worker took it)."""
    attempts = row.webhook_attempts
    if not store.claim_webhook(row.id, attempts, hold_seconds=settings.webhook_timeout_seconds + 30):
        return
    body = payload(row, settings.retention_seconds)
    headers = {
        "Content-Type": "application/json",
        "User-Agent": f"video-rewrite/{__version__}",
        "Rewrite-Event": f"job.{row.state}",
        "Rewrite-Delivery": f"{row.id}.{row.state}",
        "Rewrite-Signature": sign_webhook(webhook_secret(settings, row.owner), body, int(time.time())),
    }
    error: str | None = None
    try:
        address = checked_addresses(row.webhook_url, settings.webhook_allow_private)[0]
        url, host, extensions = _pinned(row.webhook_url, address)
        response = client.post(url, content=body, headers={**headers, **host}, extensions=extensions,
                               timeout=settings.webhook_timeout_seconds)
        if not 200 <= response.status_code < 300:
            error = f"HTTP {response.status_code} from the receiver"
    except UnsafeTarget as refused:
        error = str(refused)
    except httpx.HTTPError as failure:
        error = f"{type(failure).__name__}: {failure}"
    number = attempts + 1
    if error is None:
        store.webhook_outcome(row.id, state="delivered", error=None, next_at=None)
    elif number >= settings.webhook_attempts:
        log.warning("webhook of %s failed %d times, giving up: %s", row.id, number, error)
        store.webhook_outcome(row.id, state="failed", error=error, next_at=None)
    else:
        delay = settings.webhook_backoff_seconds * 2 ** (number - 1)
        store.webhook_outcome(row.id, state="pending", error=error, next_at=time.time() + delay)
