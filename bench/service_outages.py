"""Dependency outages under load (issue 16), in the scale-out mode on private Redis and
PostgreSQL servers (``tests/service_outages.py``; the machine's own are shared and never touched).

Per fault: an API and two workers with a built subject; a batch of ``--jobs`` real dub jobs
(3 s lines) is submitted, and once the workers are busy the fault is injected: Redis restarted
(its queue is lost: no persistence), Redis stopped 10 s, PostgreSQL restarted, PostgreSQL
stopped 10 s, all PostgreSQL connections terminated, a worker killed with SIGKILL. Meanwhile a
client polls job statuses (and submits single jobs without retrying) and counts the answers.

Counts: jobs lost (not succeeded in the end), duplicated (more than one output dir, or more jobs
in the store than submitted), answers 500/reset (must be 0; 503 with Retry-After is the answer
during an outage, counted apart), recovery time (dependency back -> ``/readyz`` 200 and the next
job finished), and the batch's wall time.

    python -m bench.service_outages [--jobs 50] [--faults redis_restart,redis_stop,...] [--json PATH]

Figures go to ``bench/results/service_outages.json``.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import sqlalchemy as sa

from service_outages import PrivateServers, private_servers
from test_service_harness import HELD_OUT, KEY_A, SUBJECT_CLIPS, Service, transcript, video

from app.store import jobs
from bench.common import add_json_option, save
from rewrite.client import Client

AUTH = {"Authorization": f"Bearer {KEY_A}"}
FAULTS = ("redis_restart", "redis_stop", "postgres_restart", "postgres_stop", "postgres_terminate", "worker_kill")
OUTAGE_SECONDS = 10.0


class Watcher(threading.Thread):
    """Polls job statuses and submits single jobs (no retries) while the fault happens."""

    def __init__(self, url: str, job_ids: list[str], subject_id: str) -> None:
        super().__init__(daemon=True)
        self.url, self.job_ids, self.subject_id = url, job_ids, subject_id
        self.stop = threading.Event()
        self.answers: dict[str, int] = {}
        self.created: list[str] = []

    def _count(self, what: str) -> None:
        self.answers[what] = self.answers.get(what, 0) + 1

    def run(self) -> None:
        clip = HELD_OUT[0]
        with httpx.Client(timeout=30) as http:
            index = 0
            while not self.stop.is_set():
                index += 1
                try:
                    if index % 200 == 0:  # a new job every ~10 s
                        response = http.post(f"{self.url}/v1/jobs", headers=AUTH,
                                             data={"subject_id": self.subject_id,
                                                   "transcript": transcript(clip).read_text()},
                                             files=[("audio", ("line.mp4", video(clip).read_bytes()))])
                        if response.status_code == 202:
                            self.created.append(response.json()["id"])
                    else:
                        job_id = self.job_ids[index % len(self.job_ids)]
                        response = http.get(f"{self.url}/v1/jobs/{job_id}", headers=AUTH)
                    status = response.status_code
                    if status == 503 and not response.headers.get("Retry-After"):
                        self._count("503 without Retry-After")
                    self._count(str(status))
                except httpx.HTTPError as error:
                    self._count(type(error).__name__)
                time.sleep(0.05)


def inject(fault: str, servers: PrivateServers, service: Service) -> float:
    """Cause ``fault``; returns the monotonic time at which the dependency was back."""
    if fault == "redis_restart":
        servers.stop_redis()
        servers.start_redis()
    elif fault == "redis_stop":
        servers.stop_redis()
        time.sleep(OUTAGE_SECONDS)
        servers.start_redis()
    elif fault == "postgres_restart":
        servers.stop_postgres()
        servers.start_postgres()
    elif fault == "postgres_stop":
        servers.stop_postgres()
        time.sleep(OUTAGE_SECONDS)
        servers.start_postgres()
    elif fault == "postgres_terminate":
        servers.terminate_connections()
    elif fault == "worker_kill":
        with service.store().read() as conn:
            worker = conn.execute(sa.select(jobs.c.worker).where(jobs.c.state == "running").limit(1)).scalar()
        os.kill(int(worker.split(":")[1]), signal.SIGKILL)
        service.start_worker()  # as an orchestrator would
    return time.monotonic()


def run_fault(fault: str, count: int, servers: PrivateServers, service: Service, client: Client,
              subject_id: str) -> dict:
    """One batch with one fault in its middle; what the clients saw and what the store holds after."""
    lines = [HELD_OUT[i % len(HELD_OUT)] for i in range(count)]
    done_before = _finished(service)
    batch = client.batches.create(subject_id, [video(c) for c in lines], [transcript(c) for c in lines])
    ids = [job.id for job in batch.jobs]
    watcher = Watcher(service.url, ids, subject_id)
    watcher.start()
    start = time.monotonic()
    while _finished(service) < done_before + 2:  # the workers are busy with the batch
        time.sleep(0.5)
    back = inject(fault, servers, service)
    ready_after = None
    while ready_after is None:
        try:
            if httpx.get(f"{service.url}/readyz", timeout=5).status_code == 200:
                ready_after = time.monotonic() - back
        except httpx.HTTPError:
            pass
        time.sleep(0.1)
    finished_at_back = _finished(service)
    next_done = None
    deadline = time.monotonic() + 60 * count
    while time.monotonic() < deadline:
        if next_done is None and _finished(service) > finished_at_back:
            next_done = time.monotonic() - back
        if watcher.is_alive() and all(_state(service, i) in ("succeeded", "failed", "canceled") for i in ids):
            watcher.stop.set()  # the batch is done: no more new jobs, wait for the watcher's own
            watcher.join()
        if not watcher.is_alive() and all(_state(service, i) in ("succeeded", "failed", "canceled")
                                          for i in ids + watcher.created):
            break
        time.sleep(1)
    watcher.stop.set()
    watcher.join()
    wall = time.monotonic() - start
    submitted = ids + watcher.created
    with service.store().read() as conn:
        rows = {r.id: r for r in conn.execute(sa.select(jobs).where(jobs.c.id.in_(submitted))).all()}
        in_store = conn.execute(sa.select(sa.func.count()).select_from(jobs).where(
            jobs.c.batch_id == batch.id)).scalar_one()
    lost = [i for i in submitted if rows[i].state != "succeeded"]
    outputs = [[p.name for p in (service.data_dir / "jobs" / i).iterdir() if p.name.startswith(("out", "work"))]
               for i in submitted]
    duplicated = sum(len(o) > 1 for o in outputs) + max(0, in_store - len(ids))
    bad = sum(n for a, n in watcher.answers.items() if a not in ("200", "202", "503"))
    return {"fault": fault, "jobs": len(submitted), "lost": len(lost), "duplicated": duplicated,
            "bad": bad, "answers": watcher.answers, "ready_after": ready_after, "next_done": next_done,
            "wall": wall, "errors": sorted({(rows[i].state, rows[i].error_code) for i in lost}),
            "attempts": max(r.attempt for r in rows.values())}


def _state(service: Service, job_id: str) -> str:
    with service.store().read() as conn:
        return conn.execute(sa.select(jobs.c.state).where(jobs.c.id == job_id)).scalar_one()


def _finished(service: Service) -> int:
    with service.store().read() as conn:
        return conn.execute(sa.select(sa.func.count()).select_from(jobs).where(
            jobs.c.kind == "dub", jobs.c.state == "succeeded")).scalar_one()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--jobs", type=int, default=50)
    parser.add_argument("--faults", default=",".join(FAULTS))
    add_json_option(parser)
    args = parser.parse_args()
    os.environ["REWRITE_WARM_UP"] = "0"  # first-job speed is not measured here; start in seconds
    results = []
    with tempfile.TemporaryDirectory() as tmp, private_servers() as servers:
        backend = servers.backend()
        backend.env.update({"REWRITE_LEASE_SECONDS": "30", "REWRITE_WORKER_TIMEOUT_SECONDS": "10",
                            "REWRITE_SWEEP_SECONDS": "2"})  # the shipped lease and timeout
        service = Service(backend, Path(tmp) / "data", workers=2)
        try:
            service.start()
            with Client(service.url, KEY_A) as client:
                subject = client.subjects.create([video(c) for c in SUBJECT_CLIPS],
                                                 [transcript(c) for c in SUBJECT_CLIPS])
                subject = client.subjects.wait(subject.id, timeout=1800)
                assert subject.ready, subject.job.error
                for fault in args.faults.split(","):
                    print(f"{fault}: a batch of {args.jobs} jobs ...", flush=True)
                    results.append(run_fault(fault, args.jobs, servers, service, client, subject.id))
                    print("  ", results[-1], flush=True)
                    save("service_outages", results, args.json)  # each fault's figures, should a later one not end
        finally:
            service.stop()
    print()
    print("| fault | jobs | lost | duplicated | 500 / reset seen | 503 (Retry-After) | /readyz 200 after s "
          "| next job done after s | batch wall s | most runs of a job |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in results:
        print(f"| {r['fault']} | {r['jobs']} | {r['lost']} | {r['duplicated']} | {r['bad']} "
              f"| {r['answers'].get('503', 0)} | {r['ready_after']:.1f} | "
              f"{r['next_done'] if r['next_done'] is None else round(r['next_done'], 1)} | {r['wall']:.0f} "
              f"| {r['attempts']} |")
    save("service_outages", results, args.json)
    return 0 if all(r["lost"] == r["duplicated"] == r["bad"] == 0 for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
