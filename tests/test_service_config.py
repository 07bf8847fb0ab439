"""Service configuration, start-up refusals, key rotation, and the job store's run fencing (on a
real SQLite store), without starting a server."""

from __future__ import annotations

import asyncio
import os
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from app.auth import KeyRing, owner_id
from app.cli import _listen
from app.errors import ApiError
from app.records import Job
from app.settings import ConfigError, Settings
from app.store import FAILED, QUEUED, SUCCEEDED, Store, new_id
from test_service_harness import REWRITE

ROOT = Path(__file__).resolve().parents[1]


def test_docs_list_every_setting() -> None:
    documented = set(re.findall(r"`(REWRITE_[A-Z_]+)`", (ROOT / "docs" / "service-operations.md").read_text()))
    assert {f"REWRITE_{name.upper()}" for name in Settings.model_fields} <= documented


def test_urls_are_checked(tmp_path: Path) -> None:
    assert Settings(data_dir=tmp_path).store_url == f"sqlite:///{tmp_path / 'jobs.sqlite3'}"
    assert Settings(data_dir=tmp_path, database_url="postgresql://u@h/db").store_url == "postgresql+psycopg://u@h/db"
    with pytest.raises(ConfigError, match="REWRITE_DATABASE_URL"):
        _ = Settings(data_dir=tmp_path, database_url="mysql://x").store_url
    from app.queue import JobQueue

    with pytest.raises(ConfigError, match="REWRITE_QUEUE_URL"):
        JobQueue(Settings(data_dir=tmp_path, queue_url="amqp://x"))


def _serve(tmp_path: Path, *args: str, **env: str) -> subprocess.CompletedProcess[str]:
    environment = {k: v for k, v in os.environ.items() if not k.startswith("REWRITE_")}
    environment.update(REWRITE_DATA_DIR=str(tmp_path), **env)
    return subprocess.run([REWRITE, "serve", "--workers", "0", *args], env=environment, capture_output=True,
                          text=True, timeout=120)


def test_serve_refuses_to_run_unprotected(tmp_path: Path) -> None:
    no_keys = _serve(tmp_path)
    assert no_keys.returncode == 2 and no_keys.stderr.startswith("rewrite: error: no API keys configured")
    exposed = _serve(tmp_path, "--open", "--host", "0.0.0.0")
    assert exposed.returncode == 2 and "loopback" in exposed.stderr and len(exposed.stderr.splitlines()) == 1


def test_connections_to_serve_send_small_writes_at_once() -> None:
    """The socket ``rewrite serve`` hands uvicorn makes asyncio turn Nagle's algorithm off on each
    connection: with it on, the body of every keep-alive answer waited ~40 ms for a delayed ACK."""

    async def accept_one() -> int:
        accepted: asyncio.Future[int] = asyncio.get_running_loop().create_future()

        async def handle(_reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            accepted.set_result(writer.get_extra_info("socket").getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY))
            writer.close()

        server = await asyncio.start_server(handle, sock=_listen("127.0.0.1", 0))
        async with server:
            _, writer = await asyncio.open_connection(*server.sockets[0].getsockname())
            nodelay = await asyncio.wait_for(accepted, 10)
            writer.close()
        return nodelay

    assert asyncio.run(accept_one()) != 0


def test_keys_file_is_reread_when_it_changes(tmp_path: Path) -> None:
    keys = tmp_path / "keys"
    keys.write_text("# team keys\nalpha\n")
    ring = KeyRing(Settings(data_dir=tmp_path, api_keys_file=keys))
    assert ring.owner("Bearer alpha") == owner_id("alpha")
    with pytest.raises(ApiError):
        ring.owner("Bearer beta")
    time.sleep(0.01)
    keys.write_text("beta\n")
    os.utime(keys, (time.time() + 1, time.time() + 1))
    assert ring.owner("Bearer beta") == owner_id("beta")
    with pytest.raises(ApiError):  # revoked
        ring.owner("Bearer alpha")


def _store_with_queued_job(tmp_path: Path) -> tuple[Store, str]:
    store = Store(Settings(data_dir=tmp_path).store_url)
    store.create_schema()
    now = time.time()
    job_id = new_id("job")
    store.create(owner="o", idempotency_key=None, request_hash="", resource=job_id, new_jobs=[Job(
        id=job_id, owner="o", kind="dub", subject_id="sub_x", state=QUEUED, created_at=now, enqueued_at=now,
        updated_at=now)])
    return store, job_id


def test_runs_are_fenced(tmp_path: Path) -> None:
    """Only the current run of a job can record its end; an expired run is taken back once."""
    store, job_id = _store_with_queued_job(tmp_path)
    first = store.claim(job_id, "w1", lease_seconds=0.05)
    assert first.attempt == 1 and store.claim(job_id, "w2", lease_seconds=10) is None
    time.sleep(0.1)
    assert [r["id"] for r in store.expired_runs()] == [job_id]
    assert store.recover(job_id, 1, max_attempts=3) == QUEUED
    assert store.recover(job_id, 1, max_attempts=3) is None  # a second sweep finds nothing
    second = store.claim(job_id, "w2", lease_seconds=10)
    assert second.attempt == 2
    assert store.report_progress(job_id, 1, lease_seconds=10, stage="render", progress=0.5, stages={}) is None
    assert not store.finish(job_id, 1, SUCCEEDED, output_dir="jobs/x/out-1")  # the lost run
    assert store.report_progress(job_id, 2, lease_seconds=10) is False
    assert store.finish(job_id, 2, SUCCEEDED, output_dir="jobs/x/out-2")
    row = store.get_job("o", job_id)
    assert (row.state, row.output_dir, row.attempt) == (SUCCEEDED, "jobs/x/out-2", 2)
    assert store.get_job("someone else", job_id) is None


def test_a_job_that_keeps_killing_workers_fails(tmp_path: Path) -> None:
    store, job_id = _store_with_queued_job(tmp_path)
    for attempt in (1, 2):
        assert store.claim(job_id, "w", lease_seconds=0.01).attempt == attempt
        time.sleep(0.05)
        assert store.recover(job_id, attempt, max_attempts=2) == (QUEUED if attempt == 1 else FAILED)
    row = store.get_job(None, job_id)
    assert row.state == FAILED and row.error_code == "worker_lost"


_FIRST_ALIGNMENT = """
import sys, time
from rewrite.audio import segment
from rewrite.media import load_audio
from rewrite.pipeline import warm_up
from rewrite.resources import sample_dir

if sys.argv[1] == "warm":
    warm_up()
clip = sample_dir() / "grid_s1"
audio = load_audio(clip / "video" / "bbbm3a.mp4", sr=16000)  # not the warm-up's clip
text = (clip / "transcripts" / "bbbm3a.txt").read_text()
loaded = set(sys.modules)
start = time.perf_counter()
segment(audio, text)
print(time.perf_counter() - start)
print(" ".join(sorted(set(sys.modules) - loaded)) or "-")
"""


def test_warm_up_takes_the_one_off_costs_out_of_the_first_job() -> None:
    """A fresh process's first alignment, as a worker's first job would run it: after
    ``warm_up()`` it costs a fraction of what it costs cold (librosa's and hmmlearn's lazy
    imports, CMUdict and the models, numba's kernels are then loaded already) and imports nothing."""
    seconds, imported = {}, {}
    for mode in ("cold", "warm"):
        done = subprocess.run([sys.executable, "-c", _FIRST_ALIGNMENT, mode], capture_output=True, text=True,
                              timeout=300, env={**os.environ, "OMP_NUM_THREADS": "1"})
        assert done.returncode == 0, done.stderr
        took, imported[mode] = done.stdout.split("\n")[-3:-1]
        seconds[mode] = float(took)
    assert seconds["warm"] < seconds["cold"] / 3, seconds
    assert "hmmlearn.hmm" in imported["cold"].split() and imported["warm"] == "-", imported
