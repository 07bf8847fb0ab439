"""Per-key quotas (:class:`app.auth.Quota`): requests a minute, jobs waiting, jobs running, bytes stored.

Requests are counted per API process in a sliding minute (with several API processes behind a
balancer, each allows the rate). Waiting jobs are counted in the job store when a job is
created; running jobs when a worker claims one (:meth:`app.store.Store.claim`), so a key over
its running quota keeps its jobs queued, not failed, and other keys' jobs go first. Stored bytes
are each job's inputs (recorded at creation) plus its result (added when it succeeds), until
retention expires the job or its subject is deleted; an upload that would pass the quota is
refused, while a running job always keeps its result (the next upload is refused instead).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque

from app.auth import Quota, key_id
from app.errors import ApiError

QUEUED_RETRY_SECONDS = 30


class RequestRate:
    """Sliding-window request counter per owner."""

    def __init__(self, window_seconds: float = 60.0) -> None:
        self.window = window_seconds
        self._lock = threading.Lock()
        self._seen: dict[str, deque[float]] = {}

    def check(self, owner: str, quota: Quota) -> None:
        """Count one request; 429 with ``Retry-After`` if the owner is over its rate."""
        limit = quota.requests_per_minute
        if limit is None:
            return
        now = time.monotonic()
        with self._lock:
            seen = self._seen.setdefault(owner, deque())
            while seen and seen[0] <= now - self.window:
                seen.popleft()
            if len(seen) >= limit:
                wait = math.ceil(seen[0] + self.window - now)
                raise ApiError(429, "rate_limited", f"this key made {limit} requests in the last minute, its quota "
                                                    f"(key {key_id(owner)}); retry in {wait} s",
                               headers={"Retry-After": str(max(1, wait))})
            seen.append(now)


def check_queued(owner: str, quota: Quota, waiting: int, adding: int) -> None:
    """429 if ``adding`` new jobs would put the owner over its quota of waiting jobs."""
    if quota.queued is not None and waiting + adding > quota.queued:
        raise ApiError(429, "quota_queued", f"this key has {waiting} job(s) waiting and may have {quota.queued} "
                                            f"(key {key_id(owner)}); this request adds {adding}; retry once some "
                                            "have started, or ask the operator for a larger quota",
                       headers={"Retry-After": str(QUEUED_RETRY_SECONDS)})


def check_stored(owner: str, quota: Quota, stored: int, adding: int) -> None:
    """413 if keeping ``adding`` more bytes would put the owner over its quota of stored bytes."""
    if quota.stored_mb is not None and stored + adding > quota.stored_mb * 2**20:
        raise ApiError(413, "quota_storage", f"this key keeps {stored / 2**20:.1f} MB of uploads and results and may "
                                             f"keep {quota.stored_mb} MB (key {key_id(owner)}); this upload adds "
                                             f"{adding / 2**20:.1f} MB; delete subjects you no longer need, wait "
                                             "for old results to expire, or ask the operator for a larger quota")
