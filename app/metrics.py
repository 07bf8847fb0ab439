"""Prometheus metrics. Job figures are read from the job store at scrape time, so they cover every
worker on every host and survive restarts; HTTP figures are this API process's own."""

from __future__ import annotations

import shutil
import time
from collections.abc import Iterator
from pathlib import Path

from prometheus_client import CollectorRegistry, Counter, Histogram
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, HistogramMetricFamily, Metric
from prometheus_client.registry import Collector
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.queue import JobQueue
from app.store import DUB_JOB, FAILED, JOB_STATES, SUBJECT_JOB, Store

# Job run times (seconds): a short dub takes seconds, a subject from an hour of footage minutes.
KINDS = (SUBJECT_JOB, DUB_JOB)
DURATION_BUCKETS = (1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 120.0, 300.0, 600.0, 1800.0, 3600.0)


class JobCollector(Collector):
    """Job, queue and worker figures, read from the store and the queue at each scrape."""

    def __init__(self, store: Store, queue: JobQueue, live_within: float) -> None:
        self.store = store
        self.queue = queue
        self.live_within = live_within

    def collect(self) -> Iterator[Metric]:
        """Jobs by kind and state, queue depth and messages, failures by code, run times, live workers."""
        counts = self.store.job_counts()
        jobs = GaugeMetricFamily("rewrite_jobs", "Jobs in the store by kind and state", labels=["kind", "state"])
        by_state: dict[tuple[str, str], int] = {}
        for row in counts:
            by_state[row["kind"], row["state"]] = by_state.get((row["kind"], row["state"]), 0) + row["n"]
        for kind in KINDS:
            for state in JOB_STATES:
                jobs.add_metric([kind, state], by_state.get((kind, state), 0))
        yield jobs
        depth = GaugeMetricFamily("rewrite_queue_depth", "Jobs waiting to run (queued in the store)")
        depth.add_metric([], sum(n for (_, state), n in by_state.items() if state == "queued"))
        yield depth
        messages = GaugeMetricFamily("rewrite_queue_messages", "Messages waiting in the huey queue")
        messages.add_metric([], self.queue.depth())
        yield messages
        failures = CounterMetricFamily("rewrite_job_failures", "Failed jobs by kind and error code",
                                       labels=["kind", "code"])
        for row in counts:
            if row["state"] == FAILED:
                failures.add_metric([row["kind"], row["error_code"] or "unknown"], row["n"])
        yield failures
        durations = HistogramMetricFamily("rewrite_job_duration_seconds", "Run time of succeeded jobs",
                                          labels=["kind"])
        measured = {row["kind"]: row for row in self.store.duration_histogram(DURATION_BUCKETS)}
        for kind in KINDS:
            row = measured.get(kind, {})
            buckets = [(f"{b:g}", row.get(f"le_{i}") or 0) for i, b in enumerate(DURATION_BUCKETS)]
            durations.add_metric([kind], buckets + [("+Inf", row.get("count", 0))], sum_value=row.get("sum") or 0.0)
        yield durations
        workers = GaugeMetricFamily("rewrite_workers", "Workers seen recently")
        workers.add_metric([], len(self.store.live_workers(self.live_within)))
        yield workers


class DiskCollector(Collector):
    """Space of the data dir's filesystem at each scrape (uploads get 507 below the floor)."""

    def __init__(self, data_dir: Path) -> None:
        self.data_dir = data_dir

    def collect(self) -> Iterator[Metric]:
        """Total, used and free bytes."""
        usage = shutil.disk_usage(self.data_dir)
        for name, value in (("total", usage.total), ("used", usage.used), ("free", usage.free)):
            gauge = GaugeMetricFamily(f"rewrite_data_dir_{name}_bytes", f"{name.capitalize()} bytes of the data "
                                                                         "dir's filesystem")
            gauge.add_metric([], value)
            yield gauge


class HttpMetrics:
    """Request counts and latencies by route template (not raw path: ids would explode labels)."""

    def __init__(self, registry: CollectorRegistry) -> None:
        self.requests = Counter("rewrite_http_requests", "HTTP requests", ["method", "route", "status"],
                                registry=registry)
        self.latency = Histogram("rewrite_http_request_duration_seconds", "HTTP request latency",
                                 ["method", "route"], registry=registry,
                                 buckets=(0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0))

    def middleware(self, app: ASGIApp) -> ASGIApp:
        """Wrap ``app`` so that each HTTP request is counted and timed (an exception counts as a 500).

        A plain ASGI wrapper rather than ``@app.middleware("http")``: Starlette's ``BaseHTTPMiddleware``
        runs every request through an extra task and memory streams, a large share of a status
        call's cost. The latency is taken when the response starts, as ``call_next`` returned it, and
        sent to the client as ``Server-Timing: app;dur=MS``, so that a caller can tell the app's share
        of a call from what lies around it (the network, the server's parser and event loop, the
        caller's own process)."""

        async def timed(scope: Scope, receive: Receive, send: Send) -> None:
            if scope["type"] != "http":
                await app(scope, receive, send)
                return
            start = time.perf_counter()
            status, started = 500, None

            async def send_timed(message: Message) -> None:
                nonlocal status, started
                if message["type"] == "http.response.start":
                    status, started = message["status"], time.perf_counter()
                    timing = (b"server-timing", f"app;dur={1000 * (started - start):.1f}".encode())
                    message = {**message, "headers": [*message.get("headers", ()), timing]}
                await send(message)

            try:
                await app(scope, receive, send_timed)
            finally:
                route = getattr(scope.get("route"), "path", "unmatched")
                self.requests.labels(scope["method"], route, str(status)).inc()
                self.latency.labels(scope["method"], route).observe((started or time.perf_counter()) - start)

        return timed
