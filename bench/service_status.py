"""Status-call cost of two checkouts side by side (issue 16): a real ``rewrite serve --workers 0`` of
each code tree on a prepared store of running jobs, 10 client threads polling ``GET /v1/jobs/{id}``
every 0.5 s per job (as :mod:`bench.service` does), while ``--burners`` CPU-bound processes at nice
19 stand in for busy workers. Rounds alternate between the trees, so both see the same machine load.

    python -m bench.service_status --roots /tmp/base,. [--rounds 3] [--seconds 20] [--burners 2]

Per run: client p50 / p95 / p99 (ms), the API process's CPU per request (from /proc: the
figure least changed by other load), the time its threads waited for a CPU per request (what the
machine's other load adds), and their wake-ups per request (each one such wait). Figures go to ``bench/results/service_status.json``.
A tree is run with ``PYTHONPATH`` set to it, so both use this virtual environment's packages.
"""

from __future__ import annotations

import argparse
import os
import secrets
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx

from bench.common import add_json_option, save
from bench.service import percentiles, tree_commit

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


def run_tree(root: Path, seconds: float, burners: int, tmp: Path) -> dict:
    """One run of the API of the code tree ``root``: latencies and server CPU per status call."""
    data = tmp / "data"
    data.mkdir(parents=True)
    key = "key-" + secrets.token_hex(6)
    keys = tmp / "keys"
    keys.write_text(f"# bench keys\n{key}\nother-key rpm=100\n")
    env = {**os.environ, "PYTHONPATH": str(root), "REWRITE_DATA_DIR": str(data), "REWRITE_API_KEYS_FILE": str(keys)}
    subprocess.run([sys.executable, "-c", _PREPARE, str(data), key], env=env, check=True, cwd=root)
    port = 20000 + secrets.randbelow(20000)
    url = f"http://127.0.0.1:{port}"
    with (tmp / "serve.log").open("wb") as log:
        api = subprocess.Popen([str(Path(sys.executable).with_name("rewrite")), "serve", "--workers", "0", "--port",
                                str(port)], env=env, stdout=log, stderr=subprocess.STDOUT, cwd=root)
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
        latencies: list[float] = []
        lock = threading.Lock()

        def poll(mine: list[str]) -> None:
            with httpx.Client(base_url=url, headers={"Authorization": f"Bearer {key}"}) as client:
                end = time.monotonic() + seconds
                while time.monotonic() < end:
                    for job_id in mine:
                        start = time.perf_counter()
                        answer = client.get(f"/v1/jobs/{job_id}")
                        elapsed = time.perf_counter() - start
                        assert answer.status_code == 200, answer.text
                        with lock:
                            latencies.append(elapsed)
                    time.sleep(0.5)

        before, (waited, wakeups) = cpu_seconds(api.pid), scheduling(api.pid)
        threads = [threading.Thread(target=poll, args=(JOB_IDS[2 * i:2 * i + 2],)) for i in range(10)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        used, (waited_after, wakeups_after) = cpu_seconds(api.pid) - before, scheduling(api.pid)
    finally:
        for process in burning:
            process.kill()
            process.wait()
        api.terminate()
        api.wait(30)
    return {"root": str(root), "commit": tree_commit(root), "calls": len(latencies), "status_ms": percentiles(latencies),
            "server_cpu_ms": 1000 * used / len(latencies),
            "run_queue_ms": 1000 * (waited_after - waited) / len(latencies),
            "wakeups": (wakeups_after - wakeups) / len(latencies), "load": os.getloadavg()[0]}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--roots", required=True, help="two (or more) code trees, comma-separated")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--burners", type=int, default=2, help="nice-19 CPU-bound processes (the busy workers)")
    add_json_option(parser)
    args = parser.parse_args()
    roots = [Path(r).resolve() for r in args.roots.split(",")]
    runs = []
    print("| tree | commit | calls | status p50 / p95 / p99 ms | server CPU ms/call | waiting for a CPU ms/call "
          "| wake-ups/call | load |")
    print("|---|---|---|---|---|---|---|---|")
    for _ in range(args.rounds):
        for root in roots:
            with tempfile.TemporaryDirectory() as tmp:
                run = run_tree(root, args.seconds, args.burners, Path(tmp))
            runs.append(run)
            print(f"| {run['root']} | {run['commit']} | {run['calls']} | "
                  f"{' / '.join(f'{v:.1f}' for v in run['status_ms'])} | {run['server_cpu_ms']:.2f} | {run['run_queue_ms']:.2f} | {run['wakeups']:.2f} | "
                  f"{run['load']:.1f} |", flush=True)
    save("service_status", runs, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
