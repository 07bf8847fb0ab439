"""Private Redis and PostgreSQL servers that a test may stop, restart and cut off (no tests here).

The machine's own servers are shared and must never be stopped, so outage tests and
``bench/service_outages.py`` start their own: ``redis-server`` on a free port, and a PostgreSQL
cluster made with ``initdb`` in a temporary directory (as user ``postgres`` when run as root),
listening on a free port with its socket in that directory.
"""

from __future__ import annotations

import glob
import os
import shutil
import subprocess
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from test_service_harness import Backend, free_port


def _postgres_bin(name: str) -> str | None:
    found = sorted(glob.glob(f"/usr/lib/postgresql/*/bin/{name}"))
    return found[-1] if found else shutil.which(name)


def _as_postgres(args: list[str]) -> list[str]:
    """Run as the ``postgres`` user when we are root (PostgreSQL refuses to run as root)."""
    return ["runuser", "-u", "postgres", "--", *args] if os.geteuid() == 0 else args


class PrivateServers:
    """One Redis and one PostgreSQL of this test's own, with the faults an operator sees."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.redis_port, self.pg_port = free_port(), free_port()
        self.pg_data = root / "pg"
        self.redis: subprocess.Popen[bytes] | None = None

    @property
    def redis_url(self) -> str:
        return f"redis://127.0.0.1:{self.redis_port}/0"

    @property
    def database_url(self) -> str:
        return f"postgresql://postgres@127.0.0.1:{self.pg_port}/postgres"

    def backend(self) -> Backend:
        return Backend("private", {"REWRITE_DATABASE_URL": self.database_url, "REWRITE_QUEUE_URL": self.redis_url},
                       self.database_url, split=True)

    # --- Redis ---------------------------------------------------------------------------------

    def start_redis(self) -> None:
        self.redis = subprocess.Popen(["redis-server", "--port", str(self.redis_port), "--bind", "127.0.0.1",
                                       "--save", "", "--appendonly", "no", "--dir", str(self.root)],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        _wait_port(self.redis_port)

    def stop_redis(self) -> None:
        """Like a crash of the queue server: its messages are gone (no persistence)."""
        assert self.redis is not None
        self.redis.terminate()
        self.redis.wait(10)

    # --- PostgreSQL ----------------------------------------------------------------------------

    def init_postgres(self) -> None:
        self.pg_data.mkdir()
        if os.geteuid() == 0:
            shutil.chown(self.root, "postgres")
            shutil.chown(self.pg_data, "postgres")
        subprocess.run(_as_postgres([_postgres_bin("initdb"), "-D", str(self.pg_data), "-U", "postgres",
                                     "--auth=trust", "-E", "UTF8"]), check=True, capture_output=True)
        self.start_postgres()

    def _pg_ctl(self, *args: str) -> None:
        subprocess.run(_as_postgres([_postgres_bin("pg_ctl"), "-D", str(self.pg_data), "-w", "-t", "60", *args]),
                       check=True, capture_output=True)

    def start_postgres(self) -> None:
        self._pg_ctl("-o", f"-p {self.pg_port} -k {self.root} -c listen_addresses=127.0.0.1 -c fsync=off",
                     "-l", str(self.root / "pg.log"), "start")

    def stop_postgres(self) -> None:
        self._pg_ctl("-m", "fast", "stop")

    def terminate_connections(self) -> int:
        """What a failover or an administrator does: every client connection is cut."""
        import psycopg

        with psycopg.connect(self.database_url, autocommit=True) as conn:
            return len(conn.execute("SELECT pg_terminate_backend(pid) FROM pg_stat_activity "
                                    "WHERE pid <> pg_backend_pid() AND datname = 'postgres'").fetchall())

    def stop(self) -> None:
        if self.redis is not None and self.redis.poll() is None:
            self.stop_redis()
        if (self.pg_data / "postmaster.pid").exists():
            self.stop_postgres()


def _wait_port(port: int, timeout: float = 20.0) -> None:
    import socket

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            return
        except OSError:
            time.sleep(0.05)
    raise TimeoutError(f"nothing listens on port {port} after {timeout} s")


@contextmanager
def private_servers() -> Iterator[PrivateServers]:
    """Fresh Redis and PostgreSQL servers for one test; skipped where they are not installed."""
    if not shutil.which("redis-server") or not _postgres_bin("initdb"):
        pytest.skip("redis-server and PostgreSQL's initdb are needed for the outage tests")
    root = Path(tempfile.mkdtemp(prefix="rewrite-outage-"))
    servers = PrivateServers(root)
    try:
        servers.start_redis()
        servers.init_postgres()
        yield servers
    finally:
        servers.stop()
        shutil.rmtree(root, ignore_errors=True)
