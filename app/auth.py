"""API keys: ``Authorization: Bearer KEY``. Each key owns what it creates and sees nothing else.

Rows record an *owner id* (a hash of the key), never the key itself, so a leaked database does
not leak keys, and a key removed from the configuration loses access at once. The keys file may
hold the keys' SHA-256 hashes instead of the keys (``sha256:HEX``, made with ``printf %s KEY |
sha256sum``), so it leaks nothing either; keys are checked by comparing hashes in constant time.
Logs name a key by :func:`key_id`, never by the key. The keys file is re-read when it changes,
so keys can be added, revoked or given other quotas without a restart.

A keys file line: the key (or its hash), then optional quotas overriding the service defaults
(``REWRITE_QUOTA_*``; 0 = no limit)::

    # team a: at most 2 jobs running, 50 waiting, 120 requests a minute, 20 GB stored
    sha256:9f86d081884c7d659a2feaa0c55ad015a3bf4f1b2b0b822cd15d6c15b0f00a08 running=2 queued=50 rpm=120 stored_mb=20000
"""

from __future__ import annotations

import hashlib
import hmac
import re
import threading
from dataclasses import dataclass

from app.errors import ApiError
from app.settings import ConfigError, Settings

OPEN_OWNER = "local"  # owner of everything under `rewrite serve --open`
_HASH = re.compile(r"^sha256:([0-9a-fA-F]{64})$")
_QUOTA_NAMES = {"running": "running", "queued": "queued", "rpm": "requests_per_minute", "stored_mb": "stored_mb"}


@dataclass(frozen=True)
class Quota:
    """Per-key limits; None = no limit."""

    running: int | None = None  # jobs running at once (workers hold the rest back)
    queued: int | None = None  # jobs waiting to run (a new job beyond it: 429)
    requests_per_minute: int | None = None  # authenticated requests (beyond: 429)
    stored_mb: int | None = None  # uploads and results kept in the data dir (an upload beyond: 413)


def _digest(key: str) -> str:
    return hashlib.sha256(key.encode()).hexdigest()


def owner_id(key: str) -> str:
    """The id rows are owned by: a hash of the API key, so the store never holds a key."""
    return _digest(key)[:24]


def key_id(owner: str) -> str:
    """How logs name a key: a short prefix of its owner id (never the key)."""
    return owner[:8]


def webhook_secret(settings: Settings, owner: str) -> str:
    """The HMAC key this owner's webhooks are signed with (derived, so nothing else is stored)."""
    return hmac.new(settings.webhook_key, f"webhook:{owner}".encode(), hashlib.sha256).hexdigest()


def _default_quota(settings: Settings) -> Quota:
    return Quota(running=settings.quota_running or None, queued=settings.quota_queued or None,
                 requests_per_minute=settings.quota_requests_per_minute or None,
                 stored_mb=settings.quota_stored_mb or None)


def parse_entry(line: str, default: Quota) -> tuple[str, Quota]:
    """One keys entry -> (SHA-256 hex of the key, its quota); :class:`ConfigError` if malformed."""
    token, *options = line.split()
    found = _HASH.match(token)
    digest = found.group(1).lower() if found else _digest(token)
    if token.startswith("sha256:") and not found:
        raise ConfigError(f"keys entry {token[:14]}...: a hash is 'sha256:' and 64 hex digits (printf %s KEY | "
                          "sha256sum)")
    limits = {}
    for option in options:
        name, _, value = option.partition("=")
        if name not in _QUOTA_NAMES or not value.isdigit():
            raise ConfigError(f"keys entry for key {digest[:8]}: {option!r} is not a quota; use "
                              f"{', '.join(f'{n}=N' for n in _QUOTA_NAMES)} (0 = no limit)")
        limits[_QUOTA_NAMES[name]] = int(value) or None
    return digest, Quota(**{**default.__dict__, **limits})


class KeyRing:
    """The accepted keys and their quotas, refreshed when the keys file changes (one ``stat`` per
    request tells: :meth:`authenticate`)."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.default = _default_quota(settings)
        self._lock = threading.Lock()
        self._stamp: tuple[int, int, int] | None = None
        self._entries: dict[str, tuple[str, Quota]] = {}  # owner id -> (key digest, quota)
        self._read = False
        self._refresh()

    def _refresh(self) -> None:
        """Re-read the keys when the keys file changed (its modification time, size or inode)."""
        path = self.settings.api_keys_file
        try:
            info = path.stat() if path is not None else None
        except OSError:  # gone or unreadable: re-read, which says why (ConfigError)
            info = None
        stamp = (info.st_mtime_ns, info.st_size, info.st_ino) if info is not None else None
        if self._read and stamp == self._stamp and (stamp is not None or path is None):
            return
        with self._lock:
            entries = (parse_entry(line, self.default) for line in self.settings.api_key_lines())
            self._entries = {digest[:24]: (digest, quota) for digest, quota in entries}
            self._stamp, self._read = stamp, True

    def authenticate(self, authorization: str | None) -> tuple[str, Quota]:
        """Owner id and quota of the request's key; 401 if there is no valid key."""
        if self.settings.open:
            return OPEN_OWNER, self.default
        scheme, _, key = (authorization or "").partition(" ")
        key = key.strip()
        if scheme.lower() != "bearer" or not key:
            raise ApiError(401, "unauthorized", "send your API key as 'Authorization: Bearer KEY'",
                           headers={"WWW-Authenticate": "Bearer"})
        self._refresh()
        digest = _digest(key)
        known = self._entries.get(digest[:24])
        if known is None or not hmac.compare_digest(known[0], digest):
            raise ApiError(401, "unauthorized", "this API key is not valid; check it with the service's operator",
                           headers={"WWW-Authenticate": "Bearer"})
        return digest[:24], known[1]

    def owner(self, authorization: str | None) -> str:
        """Owner id of the request's key; 401 if there is no valid key."""
        return self.authenticate(authorization)[0]

    def quota(self, owner: str) -> Quota:
        """The owner's quota (the defaults for the open service or a key removed meanwhile)."""
        if self.settings.open:
            return self.default
        self._refresh()
        known = self._entries.get(owner)
        return known[1] if known is not None else self.default
