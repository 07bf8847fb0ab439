"""What the service tests share (no tests here): real ``rewrite serve`` and ``rewrite worker``
processes on a real backend, either the embedded default (SQLite + SqliteHuey in the data dir)
or Redis + PostgreSQL on this machine, each test session in its own Redis key prefix and
PostgreSQL schema, removed afterwards."""

from __future__ import annotations

import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import wave
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import numpy as np
import pytest

from app.store import Store
from rewrite.resources import sample_dir

REWRITE = str(Path(sys.executable).with_name("rewrite"))
SAMPLE = sample_dir() / "grid_s1"
SUBJECT_CLIPS = ("bgwb7a", "praxzp", "lbaq5s")  # 9 s of footage: small, still every test's words
HELD_OUT = ("bbaf2n", "bbbm3a", "bgan4n", "bbws9s")
KEY_A = "key-a-" + secrets.token_hex(8)
KEY_B = "key-b-" + secrets.token_hex(8)
REDIS_URL = "redis://127.0.0.1:6379"
POSTGRES = "127.0.0.1:5432/test"

# Short leases and sweeps so that crash recovery takes seconds; small limits to test them.
TEST_SETTINGS = {
    "REWRITE_API_KEYS": f"{KEY_A},{KEY_B}",
    "REWRITE_LEASE_SECONDS": "3",
    "REWRITE_SWEEP_SECONDS": "1",
    "REWRITE_WEBHOOK_BACKOFF_SECONDS": "0.3",
    "REWRITE_WEBHOOK_ALLOW_PRIVATE": "1",  # the tests' receivers listen on 127.0.0.1
    "REWRITE_MAX_UPLOAD_MB": "1",
    "REWRITE_MAX_AUDIO_SECONDS": "10",
    "REWRITE_WORKERS": "1",  # subject builds without a nested process pool
    "OMP_NUM_THREADS": "1",
    "REWRITE_LOG_LEVEL": "WARNING",
}


def video(clip: str) -> Path:
    return SAMPLE / "video" / f"{clip}.mp4"


def transcript(clip: str) -> Path:
    return SAMPLE / "transcripts" / f"{clip}.txt"


def write_wav(path: Path, clips: tuple[str, ...]) -> Path:
    """The soundtracks of ``clips``, end to end, as a 16 kHz mono WAV (real speech, longer audio)."""
    from rewrite.media import load_audio

    audio = np.concatenate([load_audio(video(clip), sr=16000) for clip in clips])
    with wave.open(str(path), "wb") as out:
        out.setnchannels(1)
        out.setsampwidth(2)
        out.setframerate(16000)
        out.writeframes((np.clip(audio, -1, 1) * 32767).astype("<i2").tobytes())
    return path


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@dataclass
class Backend:
    name: str
    env: dict[str, str]
    database_url: str | None  # None: the default SQLite file in the data dir
    split: bool  # API-only `rewrite serve --workers 0` plus separate `rewrite worker` processes


@contextmanager
def backend(name: str) -> Iterator[Backend]:
    if name == "embedded":
        yield Backend(name, {}, None, split=False)
        return
    import psycopg
    import redis

    _skip_without_servers()
    token = secrets.token_hex(4)
    schema, queue_name = f"rewrite_test_{token}", f"rewrite_test_{token}"
    user = _postgres_user()
    admin = psycopg.connect(f"postgresql://{user}@{POSTGRES}", autocommit=True)
    admin.execute(f'CREATE SCHEMA "{schema}"')
    database_url = f"postgresql://{user}@{POSTGRES}?options=-csearch_path%3D{schema}"
    redis_url = f"{REDIS_URL}/1"
    try:
        yield Backend(name, {"REWRITE_DATABASE_URL": database_url, "REWRITE_QUEUE_URL": redis_url,
                             "REWRITE_QUEUE_NAME": queue_name}, database_url, split=True)
    finally:
        admin.execute(f'DROP SCHEMA "{schema}" CASCADE')
        admin.close()
        client = redis.Redis.from_url(redis_url)
        keys = list(client.scan_iter(f"huey.*{queue_name}*"))
        if keys:
            client.delete(*keys)
        client.close()


def _reachable(port: int) -> bool:
    try:
        socket.create_connection(("127.0.0.1", port), timeout=2).close()
        return True
    except OSError:
        return False


def _skip_without_servers() -> None:
    """Skip the scale-out backend on a machine that has no Redis or PostgreSQL server installed
    (``make test`` starts installed ones through ``.ci/services``); an installed server that does
    not answer is a failure, not a skip, so CI cannot lose these tests silently."""
    servers = (("Redis", 6379, ("redis-server",)), ("PostgreSQL", 5432, ("pg_ctlcluster", "pg_ctl", "postgres")))
    missing = [name for name, port, binaries in servers
               if not _reachable(port) and not any(shutil.which(b) for b in binaries)]
    if missing:
        pytest.skip(f"{' and '.join(missing)} not installed here: the redis+postgres backend is not tested "
                    "(install redis-server and postgresql, then make test starts them)")


def _postgres_user() -> str:
    import psycopg

    for user in ("root", "postgres"):
        try:
            psycopg.connect(f"postgresql://{user}@{POSTGRES}", connect_timeout=3).close()
            return user
        except psycopg.OperationalError:
            continue
    raise RuntimeError(f"PostgreSQL at {POSTGRES} accepts neither user root nor postgres; run .ci/services")


@dataclass
class Service:
    """A running service: the API process and its workers (embedded, or separate processes)."""

    backend: Backend
    data_dir: Path
    workers: int = 2
    port: int = field(default_factory=free_port)
    api: subprocess.Popen[bytes] | None = None
    worker_processes: list[subprocess.Popen[bytes]] = field(default_factory=list)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def env(self) -> dict[str, str]:
        return {**os.environ, **TEST_SETTINGS, **self.backend.env, "REWRITE_DATA_DIR": str(self.data_dir)}

    def _spawn(self, *args: str) -> subprocess.Popen[bytes]:
        self.data_dir.parent.mkdir(parents=True, exist_ok=True)
        with (self.data_dir.parent / "service.log").open("ab") as log:
            return subprocess.Popen([REWRITE, *args], env=self.env(), stdout=log, stderr=subprocess.STDOUT)

    def start(self) -> Service:
        self.start_api()
        if self.backend.split:
            for _ in range(self.workers):
                self.start_worker()
        self.wait_ready()
        return self

    def start_api(self) -> None:
        embedded = 0 if self.backend.split else self.workers
        self.api = self._spawn("serve", "--port", str(self.port), "--workers", str(embedded))

    def start_worker(self) -> None:
        self.worker_processes.append(self._spawn("worker"))

    def wait_ready(self, timeout: float | None = None) -> None:
        """Until /readyz answers and all workers have checked in; by default for
        :func:`ready_timeout` (recomputed while waiting), and not at all once the API has exited."""
        start = time.monotonic()
        while time.monotonic() - start < (timeout or ready_timeout()):
            assert self.api is not None and self.api.poll() is None, f"the API exited:\n{self.log_tail()}"
            try:
                ready = httpx.get(f"{self.url}/readyz", timeout=2)
                if ready.status_code == 200 and ready.json()["workers"] >= self.workers:
                    return
            except httpx.TransportError:
                pass
            time.sleep(0.2)
        raise TimeoutError(f"service not ready after {time.monotonic() - start:.0f} s (load {os.getloadavg()[0]:.1f}):\n"
                           f"{self.log_tail()}")

    def worker_pids(self) -> list[int]:
        """The live worker processes (children of `rewrite serve` when embedded)."""
        if self.backend.split:
            return [p.pid for p in self.worker_processes if p.poll() is None]
        assert self.api is not None
        tasks = Path(f"/proc/{self.api.pid}/task").glob("*/children")
        return sorted(int(pid) for task in tasks for pid in task.read_text().split())

    def signal_worker(self, pid: int, signum: int, timeout: float = 30.0) -> None:
        """Send a worker a signal and wait until it has exited."""
        os.kill(pid, signum)
        own = [p for p in self.worker_processes if p.pid == pid]
        if own:
            own[0].wait(timeout)
            return
        deadline = time.monotonic() + timeout
        while Path(f"/proc/{pid}").exists():  # a child of `rewrite serve`, which reaps it
            assert time.monotonic() < deadline, f"worker {pid} did not exit"
            time.sleep(0.05)

    def store(self) -> Store:
        """The job store itself, for white-box checks of what the API reports."""
        from app.settings import Settings

        url = self.backend.database_url
        return Store(Settings(data_dir=self.data_dir, database_url=url or "").store_url)

    def stop_api(self) -> None:
        if self.api is not None and self.api.poll() is None:
            self.api.send_signal(signal.SIGTERM)
            self.api.wait(30)

    def stop(self) -> None:
        embedded = [] if self.backend.split or self.api is None or self.api.poll() is not None else self.worker_pids()
        self.stop_api()
        _reap(embedded)
        for process in self.worker_processes:
            if process.poll() is None:
                process.send_signal(signal.SIGTERM)
        for process in self.worker_processes:
            try:
                process.wait(15)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()

    def log_tail(self, lines: int = 60) -> str:
        path = self.data_dir.parent / "service.log"
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:]) if path.exists() else ""


READY_SECONDS = 300.0
"""How long a start may take on an unloaded 2-core machine (library imports and the workers' warm-up dub)."""


def ready_timeout() -> float:
    """:data:`READY_SECONDS` times the runnable processes per core (the load average), at least 1:
    on a shared machine at load 12 a start took over 300 s, and a timed-out start is a failed
    measurement, not a finding."""
    return READY_SECONDS * max(1.0, os.getloadavg()[0] / (os.cpu_count() or 1))


def _reap(pids: list[int], timeout: float = 15.0) -> None:
    """Wait for processes to end; SIGKILL any still there (a test must never leak workers)."""
    deadline = time.monotonic() + timeout
    for pid in pids:
        while time.monotonic() < deadline and Path(f"/proc/{pid}").exists():
            time.sleep(0.1)
        if Path(f"/proc/{pid}").exists():
            os.kill(pid, signal.SIGKILL)


@contextmanager
def running_service(name: str, root: Path, workers: int = 2) -> Iterator[Service]:
    with backend(name) as chosen:
        service = Service(chosen, root / "data", workers=workers)
        try:
            yield service.start()
        finally:
            service.stop()


class FlakyProxy:
    """A TCP proxy in front of the service that misbehaves like a real network, once per fault:
    ``"drop"`` forwards the request but closes the connection as the answer starts (the answer
    is lost after the server acted on the request); ``"502"`` answers like a gateway whose
    backend is down. Connections beyond the listed faults are passed through."""

    def __init__(self, target_port: int, faults: list[str]) -> None:
        self.target_port = target_port
        self.faults = list(faults)
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.closed = False
        threading.Thread(target=self._accept, daemon=True).start()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def _accept(self) -> None:
        while not self.closed:
            try:
                client, _ = self.server.accept()
            except OSError:
                return
            fault = self.faults.pop(0) if self.faults else None
            threading.Thread(target=self._serve, args=(client, fault), daemon=True).start()

    def _serve(self, client: socket.socket, fault: str | None) -> None:
        try:
            if fault == "502":
                client.recv(65536)
                client.sendall(b"HTTP/1.1 502 Bad Gateway\r\nContent-Length: 0\r\nConnection: close\r\n\r\n")
                return
            with socket.create_connection(("127.0.0.1", self.target_port)) as upstream:
                threading.Thread(target=self._pipe, args=(client, upstream), daemon=True).start()
                while chunk := upstream.recv(65536):
                    if fault == "drop":
                        return  # the server has answered; the client never hears it
                    client.sendall(chunk)
        except OSError:
            pass
        finally:  # shutdown, not just close: it also ends the pipe thread's blocked recv
            try:
                client.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            client.close()

    @staticmethod
    def _pipe(source: socket.socket, target: socket.socket) -> None:
        try:
            while chunk := source.recv(65536):
                target.sendall(chunk)
        except OSError:
            pass

    def close(self) -> None:
        self.closed = True
        self.server.close()
