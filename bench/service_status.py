"""Status-call cost of two checkouts side by side (issue 16): a real ``rewrite serve --workers 0`` of
each code tree on a prepared store of running jobs, 10 callers polling ``GET /v1/jobs/{id}`` every
0.5 s per job (as :mod:`bench.service` does), while ``--burners`` CPU-bound processes at nice 19
stand in for busy workers. Rounds alternate between the trees, so both see the same machine load.

    python -m bench.service_status --roots /tmp/base,. [--rounds 3] [--seconds 20] [--burners 2]

Each caller is a process of its own (10 threads of one process would queue for its GIL) with the
product's :class:`rewrite.client.Client` (one keep-alive connection, as a real client has), and
starts at a random point of the 0.5 s period: callers in step would send their calls in bursts and
measure the queue behind each other.

Per run: client p50 / p95 / p99 (ms); the app's own time per call as the API reports it
(``Server-Timing``; none from a tree that does not send it); the API process's CPU per request
(from /proc: the figure least changed by other load), the time its threads waited for a CPU per
request (what the machine's other load adds), and their wake-ups per request (each one such
wait); the callers' own CPU per request. Figures go to ``bench/results/service_status.json``.
A tree is run with ``PYTHONPATH`` set to it, so both use this virtual environment's packages; a
root may be ``TREE:DIR`` to put DIR (e.g. packages installed with ``pip --target``) on the path too.
"""

from __future__ import annotations

import argparse
import os
import random
import secrets
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import httpx

from bench.common import add_json_option, save
from bench.service import percentiles, tree_commit
from rewrite.client import Client

_PREPARE = """
import sys, time
from app.store import Store
from app.records import Job, Subject, JobState
from app.auth import owner_id
data, key = sys.argv[1], sys.argv[2]
store = Store(f"sqlite:///{data}/jobs.sqlite3"); store.create_schema()
owner, now = owner_id(key), time.time()
store.create(owner=owner, idempotency_key=None, request_hash="", resource="s1",
             subject=Subject(id="s1", owner=owner, name="n", job_id="j0", created_at=now, videos=[]),
             new_jobs=[Job(id="j0", owner=owner, kind="subject", subject_id="s1", state=JobState.SUCCEEDED,
                           created_at=now, updated_at=now, started_at=now, finished_at=now)]
             + [Job(id=f"job{i:02d}", owner=owner, kind="dub", subject_id="s1", state=JobState.RUNNING,
                    created_at=now, updated_at=now, started_at=now, stage="render", progress=0.5, attempt=1,
                    stages={"align": 1.0, "select": 2.0}, inputs={"audio": {"name": "a.wav", "bytes": 1000}},
                    options={"blend": "poisson"}) for i in range(20)])
"""
JOB_IDS = [f"job{i:02d}" for i in range(20)]


def cpu_seconds(pid: int) -> float:
    """User + system CPU of process ``pid`` so far."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def scheduling(pid: int) -> tuple[float, int]:
    """Of the threads of process ``pid`` so far: the seconds they spent runnable but waiting for a
    CPU (``schedstat``: what the machine's other load adds to a call), and how often they went to
    sleep to be woken again (voluntary context switches: each wake-up is one such wait)."""
    waited = wakeups = 0
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            waited += int((task / "schedstat").read_text().split()[1])
            status = (task / "status").read_text()
        except (OSError, IndexError):  # a thread that ended meanwhile
            continue
        wakeups += int(status.split("voluntary_ctxt_switches:")[1].split()[0])
    return waited / 1e9, wakeups


POLL_PERIOD = 0.5  # seconds between a caller's rounds over its jobs, as in bench.service


def call_statuses(url: str, key: str, job_ids: list[str], seconds: float, start_at: float, seed: int) -> dict:
    """One caller (a process of its own): from ``start_at`` plus a random phase, GET each of
    ``job_ids`` every :data:`POLL_PERIOD` for ``seconds``; latencies, the app's times, own CPU."""
    latencies: list[float] = []
    app_ms: list[float] = []
    time.sleep(max(0.0, start_at - time.time()) + random.Random(seed).uniform(0, POLL_PERIOD))
    cpu = time.process_time()
    with Client(url, key) as client:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            for job_id in job_ids:
                start = time.perf_counter()
                answer = client.request("GET", f"/v1/jobs/{job_id}")
                latencies.append(time.perf_counter() - start)
                if "server-timing" in answer.headers:
                    app_ms.append(float(answer.headers["server-timing"].partition(";dur=")[2]))
            time.sleep(POLL_PERIOD)
    return {"latencies": latencies, "app_ms": app_ms, "cpu": time.process_time() - cpu}


def run_tree(root: str, seconds: float, burners: int, callers: int, tmp: Path) -> dict:
    """One run of the API of the code tree ``root`` (``TREE[:DIR...]``): latencies and server CPU per status call."""
    tree = Path(root.split(os.pathsep)[0])
    data = tmp / "data"
    data.mkdir(parents=True)
    key = "key-" + secrets.token_hex(6)
    keys = tmp / "keys"
    keys.write_text(f"# bench keys\n{key}\nother-key rpm=100\n")
    env = {**os.environ, "PYTHONPATH": root, "REWRITE_DATA_DIR": str(data), "REWRITE_API_KEYS_FILE": str(keys)}
    subprocess.run([sys.executable, "-c", _PREPARE, str(data), key], env=env, check=True, cwd=tree)
    port = 20000 + secrets.randbelow(20000)
    url = f"http://127.0.0.1:{port}"
    with (tmp / "serve.log").open("wb") as log:
        api = subprocess.Popen([str(Path(sys.executable).with_name("rewrite")), "serve", "--workers", "0", "--port",
                                str(port)], env=env, stdout=log, stderr=subprocess.STDOUT, cwd=tree)
    burning: list[subprocess.Popen[bytes]] = []
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                if httpx.get(url + "/healthz", timeout=1).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            assert api.poll() is None and time.monotonic() < deadline, (tmp / "serve.log").read_text()
            time.sleep(0.1)
        burning = [subprocess.Popen(["nice", "-n", "19", sys.executable, "-c", "while True: pass"])
                   for _ in range(burners)]
        share = len(JOB_IDS) // callers
        with ProcessPoolExecutor(callers, mp_context=get_context("spawn")) as pool:
            pool.submit(time.sleep, 0).result()  # the pool's processes have started (and imported) before timing
            start_at = time.time() + 2.0
            before, (waited, wakeups) = cpu_seconds(api.pid), scheduling(api.pid)
            done = [future.result() for future in
                    [pool.submit(call_statuses, url, key, JOB_IDS[share * i:share * (i + 1)], seconds, start_at, i)
                     for i in range(callers)]]
            used, (waited_after, wakeups_after) = cpu_seconds(api.pid) - before, scheduling(api.pid)
    finally:
        for process in burning:
            process.kill()
            process.wait()
        api.terminate()
        api.wait(30)
    latencies = [x for caller in done for x in caller["latencies"]]
    app_ms = [x / 1000 for caller in done for x in caller["app_ms"]]
    calls = len(latencies)
    return {"root": root, "commit": tree_commit(tree), "calls": calls, "status_ms": percentiles(latencies),
            "app_ms": percentiles(app_ms) if app_ms else None,
            "server_cpu_ms": 1000 * used / calls,
            "run_queue_ms": 1000 * (waited_after - waited) / calls,
            "wakeups": (wakeups_after - wakeups) / calls,
            "caller_cpu_ms": 1000 * sum(caller["cpu"] for caller in done) / calls, "load": os.getloadavg()[0]}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--roots", required=True,
                        help="two (or more) code trees, comma-separated; TREE:DIR adds DIR to the path")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--burners", type=int, default=2, help="nice-19 CPU-bound processes (the busy workers)")
    parser.add_argument("--callers", type=int, default=10, help="caller processes (the 20 jobs shared among them)")
    add_json_option(parser)
    args = parser.parse_args()
    roots = [os.pathsep.join(str(Path(p).resolve()) for p in r.split(os.pathsep)) for r in args.roots.split(",")]
    runs = []
    print("| tree | commit | calls | status p50 / p95 / p99 ms | app (Server-Timing) p50 / p95 / p99 ms "
          "| server CPU ms/call | waiting for a CPU ms/call | wake-ups/call | caller CPU ms/call | load |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for _ in range(args.rounds):
        for root in roots:
            with tempfile.TemporaryDirectory() as tmp:
                run = run_tree(root, args.seconds, args.burners, args.callers, Path(tmp))
            runs.append(run)
            app = " / ".join(f"{v:.1f}" for v in run["app_ms"]) if run["app_ms"] else "-"
            print(f"| {run['root']} | {run['commit']} | {run['calls']} | "
                  f"{' / '.join(f'{v:.1f}' for v in run['status_ms'])} | {app} | {run['server_cpu_ms']:.2f} "
                  f"| {run['run_queue_ms']:.2f} | {run['wakeups']:.2f} | {run['caller_cpu_ms']:.2f} "
                  f"| {run['load']:.1f} |", flush=True)
    save("service_status", runs, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
