"""API keys: ``Authorization: Bearer KEY``. Each key owns what it creates and sees nothing else.

Rows record an *owner id* (a hash of the key), never the key itself, so a leaked database does
not leak keys, and a key removed from the configuration loses access at once. The keys file is
re-read when it changes, so keys can be added or revoked without a restart.
"""

from __future__ import annotations

import hashlib
import hmac
import threading

from app.errors import ApiError
from app.settings import Settings

OPEN_OWNER = "local"  # owner of everything under `rewrite serve --open`


def owner_id(key: str) -> str:
    """The id rows are owned by: a hash of the API key, so the store never holds a key."""
    return hashlib.sha256(key.encode()).hexdigest()[:24]


def webhook_secret(settings: Settings, owner: str) -> str:
    """The HMAC key this owner's webhooks are signed with (derived, so nothing else is stored)."""
    return hmac.new(settings.webhook_key, f"webhook:{owner}".encode(), hashlib.sha256).hexdigest()


class KeyRing:
    """The accepted keys, refreshed when the keys file's modification time changes."""

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self._lock = threading.Lock()
        self._stamp: float | None = None
        self._owners: dict[str, str] = {}
        self._refresh()

    def _refresh(self) -> None:
        """Re-read the keys when the keys file changed (a cheap stat per request otherwise)."""
        path = self.settings.api_keys_file
        stamp = path.stat().st_mtime if path is not None and path.exists() else None
        if self._owners and stamp == self._stamp:
            return
        with self._lock:
            self._owners = {owner_id(key): key for key in self.settings.api_key_set()}
            self._stamp = stamp

    def owner(self, authorization: str | None) -> str:
        """Owner id of the request's key; 401 if there is no valid key."""
        if self.settings.open:
            return OPEN_OWNER
        scheme, _, key = (authorization or "").partition(" ")
        key = key.strip()
        if scheme.lower() != "bearer" or not key:
            raise ApiError(401, "unauthorized", "send your API key as 'Authorization: Bearer KEY'",
                           headers={"WWW-Authenticate": "Bearer"})
        self._refresh()
        owner = owner_id(key)
        known = self._owners.get(owner)
        if known is None or not hmac.compare_digest(known, key):
            raise ApiError(401, "unauthorized", "this API key is not valid; check it with the service's operator",
                           headers={"WWW-Authenticate": "Bearer"})
        return owner
