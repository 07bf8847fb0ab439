"""The job service under load (issue 7): many real dub jobs submitted from many threads to two
workers, on the embedded backend (SQLite + SqliteHuey) and on Redis + PostgreSQL, side by side
in one run.

Per backend: all jobs complete, none lost or duplicated (checked in the job store: every job
ran exactly once and has exactly one output); wall time and throughput; the latency of status
calls (``GET /v1/jobs/{id}``) seen by the clients with the workers idle and under load, and their
ratio; the server-side p99 from ``/metrics``. Each polling client is a process of its own with one
keep-alive connection (the product's :class:`rewrite.client.Client`).

    python -m bench.service [--jobs 200] [--threads 20] [--backends embedded,redis+postgres] [--json PATH]
                            [--subject-clips 3]   (20: a 1-minute subject)
                            [--roots /tmp/base,.]  (code trees side by side, alternating per backend)

Figures go to ``bench/results/service.json``. With ``--roots``, each backend runs once per code
tree (the service's processes get ``PYTHONPATH`` set to it; the checks use this tree's store
code), so an old and a new tree see the same machine load, one after the other.

Needs the local Redis and PostgreSQL (``.ci/services``) for the second backend. Uses the
bundled sample (a 3-clip subject, held-out clips as the new audio), not ``../shared``.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from concurrent.futures import Future, ProcessPoolExecutor, ThreadPoolExecutor
from contextlib import contextmanager
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from test_service_harness import (HELD_OUT, KEY_A, SUBJECT_CLIPS, running_service,
                                  transcript, video)

from bench.common import add_json_option, save
from rewrite.client import Client

STATUS_ROUTE = 'route="/v1/jobs/{job_id}"'


def percentiles(samples: list[float]) -> tuple[float, float, float]:
    """(p50, p95, p99) in milliseconds."""
    values = np.asarray(samples) * 1000
    return tuple(float(np.percentile(values, q)) for q in (50, 95, 99))


def subject_clips(count: int) -> list[str]:
    """The 3-clip test subject, then more bundled clips (3 s each) up to ``count``, never the
    held-out ones used as new audio."""
    others = sorted(p.stem for p in video(SUBJECT_CLIPS[0]).parent.glob("*.mp4")
                    if p.stem not in SUBJECT_CLIPS and p.stem not in HELD_OUT)
    chosen = [*SUBJECT_CLIPS, *others][:count]
    if len(chosen) < count:
        raise SystemExit(f"--subject-clips: the bundled sample has {len(chosen)} usable clips")
    return chosen


def poll_statuses(url: str, key: str, job_ids: list[str], until_done: bool, seconds: float) -> list[float]:
    """One caller, run in a process of its own (callers as threads of one process would queue for
    its GIL, and the bench would measure that): GET each job's status in turn, every 0.5 s per
    job, on one keep-alive connection; the latencies in seconds. ``key``: the harness makes its
    keys anew in every process that imports it."""
    latencies = []
    with Client(url, key) as client:
        pending = list(job_ids)
        deadline = time.monotonic() + seconds
        while pending and (until_done or time.monotonic() < deadline):
            for job_id in list(pending):
                start = time.perf_counter()
                state = client.jobs.get(job_id).state
                latencies.append(time.perf_counter() - start)
                if until_done and state in ("succeeded", "failed", "canceled"):
                    pending.remove(job_id)
            time.sleep(0.5)
    return latencies


def gathered(futures: list[Future[list[float]]]) -> list[float]:
    """The latencies of all the callers (each one's result, in order)."""
    return [x for future in futures for x in future.result()]


def server_p99(metrics: str) -> float:
    """Upper bound (ms) of the histogram bucket holding the 99th percentile of status calls."""
    buckets = []
    for line in metrics.splitlines():
        if line.startswith("rewrite_http_request_duration_seconds_bucket") and STATUS_ROUTE in line \
                and 'method="GET"' in line:
            bound = re.search(r'le="([^"]+)"', line).group(1)
            buckets.append((float(bound), float(line.rsplit(" ", 1)[1])))
    buckets.sort()
    total = buckets[-1][1]
    return next(bound for bound, count in buckets if count >= 0.99 * total) * 1000


def run_backend(name: str, jobs: int, threads: int, clips: list[str], root: Path) -> dict:
    with running_service(name, root) as service:
        client = Client(service.url, KEY_A)
        subject = client.subjects.create([video(c) for c in clips], [transcript(c) for c in clips])
        subject = client.subjects.wait(subject.id, timeout=1800)
        assert subject.ready, subject.job.error
        warm = [client.jobs.create(subject.id, video(HELD_OUT[i]), transcript(HELD_OUT[i])) for i in range(2)]
        for job in warm:  # one dub per worker first: the first job of a process loads the libraries
            assert client.jobs.wait(job.id).state == "succeeded"
        lock = threading.Lock()
        with ProcessPoolExecutor(threads, mp_context=get_context("spawn")) as callers:
            for started in [callers.submit(time.sleep, 1.0) for _ in range(threads)]:  # all started and
                started.result()  # imported before any timing: one process per caller
            idle = gathered([callers.submit(poll_statuses, service.url, KEY_A, [warm[0].id], False, 10.0)
                             for _ in range(threads)])
            following: list[Future[list[float]]] = []
            submits: list[float] = []

            def submit_and_follow(thread: int) -> list[str]:
                ids = []
                with Client(service.url, KEY_A) as own:
                    for k in range(jobs // threads):
                        clip = HELD_OUT[(thread + k) % len(HELD_OUT)]
                        start = time.perf_counter()
                        ids.append(own.jobs.create(subject.id, video(clip), transcript(clip),
                                                   idempotency_key=f"bench-{thread}-{k}").id)
                        with lock:
                            submits.append(time.perf_counter() - start)
                with lock:
                    following.append(callers.submit(poll_statuses, service.url, KEY_A, ids, True, 0.0))
                return ids

            start = time.monotonic()
            with ThreadPoolExecutor(threads) as pool:
                ids = [job_id for chunk in pool.map(submit_and_follow, range(threads)) for job_id in chunk]
            loaded = gathered(following)
            wall = time.monotonic() - start
        rows = service.store().jobs_by_id(ids)
        outputs = {job_id: sorted(p.name for p in (service.data_dir / "jobs" / job_id).iterdir()
                                  if p.name != "input") for job_id in ids}
        checks = {
            "distinct": len(set(ids)) == len(ids) == len(rows),
            "all succeeded": {row.state for row in rows.values()} == {"succeeded"},
            "each ran once": {row.attempt for row in rows.values()} == {1},
            "one output each": all(out == ["out-1"] for out in outputs.values()),
        }
        run_seconds = [row.finished_at - row.started_at for row in rows.values()]
        metrics = client.request("GET", "/metrics").text
        client.close()
        return {"backend": name, "jobs": len(ids), "wall": wall, "checks": checks,
                "idle": percentiles(idle), "loaded": percentiles(loaded), "submit": percentiles(submits),
                "status_calls": len(loaded), "run_mean": float(np.mean(run_seconds)),
                "server_p99": server_p99(metrics)}


@contextmanager
def code_tree(root: Path | None) -> Iterator[None]:
    """The service processes started inside run the code of ``root`` (``PYTHONPATH``; None: this tree)."""
    before = os.environ.get("PYTHONPATH")
    if root is not None:
        os.environ["PYTHONPATH"] = str(root)
    try:
        yield
    finally:
        if before is None:
            os.environ.pop("PYTHONPATH", None)
        else:
            os.environ["PYTHONPATH"] = before


def tree_commit(root: Path) -> str:
    """The short commit of a code tree ('' for an exported tree without git)."""
    return subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True,
                          text=True).stdout.strip()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=200)
    parser.add_argument("--threads", type=int, default=20)
    parser.add_argument("--backends", default="embedded,redis+postgres")
    parser.add_argument("--subject-clips", type=int, default=3, help="3 s clips of footage (20: a 1-minute subject)")
    parser.add_argument("--roots", help="code trees to run the service from, comma-separated (default: this one)")
    add_json_option(parser)
    args = parser.parse_args()
    clips = subject_clips(args.subject_clips)
    roots = [Path(r).resolve() for r in args.roots.split(",")] if args.roots else [None]
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.backends.split(","):
            for index, root in enumerate(roots):
                print(f"{name}: {args.jobs} jobs from {args.threads} threads, 2 workers, {len(clips)}-clip subject"
                      + (f", code of {root}" if root else "") + " ...", flush=True)
                with code_tree(root):
                    result = run_backend(name, args.jobs, args.threads, clips,
                                         Path(tmp) / f"{name.replace('+', '_')}-{index}")
                if root is not None:
                    result.update(root=str(root), commit=tree_commit(root), load=os.getloadavg()[0])
                results.append(result)
                print("  ", {k: result[k] for k in ("idle", "loaded", "submit", "wall")}, flush=True)
    print()
    print("| backend | code | jobs | all complete, none lost or duplicated | wall s | jobs/min | mean run s "
          "| status p50 / p95 / p99 ms idle | under load | p95 ratio | server p99 ms | submit p99 ms |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in results:
        ok = "yes" if all(r["checks"].values()) else "NO: " + ", ".join(k for k, v in r["checks"].items() if not v)
        print(f"| {r['backend']} | {r.get('commit', 'this')} | {r['jobs']} | {ok} | {r['wall']:.0f} "
              f"| {60 * r['jobs'] / r['wall']:.1f} "
              f"| {r['run_mean']:.2f} | {' / '.join(f'{v:.1f}' for v in r['idle'])} "
              f"| {' / '.join(f'{v:.1f}' for v in r['loaded'])} | {r['loaded'][1] / r['idle'][1]:.2f} "
              f"| <= {r['server_p99']:.0f} | {r['submit'][2]:.0f} |")
    if len(results) == 2 and len(roots) == 1:
        a, b = results
        print(f"\nthroughput {b['backend']} / {a['backend']}: {a['wall'] / b['wall']:.2f}; "
              f"status p95 under load {b['backend']} / {a['backend']}: {b['loaded'][1] / a['loaded'][1]:.2f}")
    save("service", results, args.json)
    return 0 if all(all(r["checks"].values()) for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
