"""The store's connection: one SQLAlchemy engine (SQLite: a reader and a writer), the schema's
creation and upgrade, and the read and write transactions every query runs in."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import sqlalchemy as sa
from sqlalchemy.engine import Connection, Engine

from app.store.schema import metadata


def _sqlite_engine(url: str, begin: str, busy_seconds: float) -> Engine:
    """An SQLite engine in WAL mode whose transactions start with ``begin`` and wait up to
    ``busy_seconds`` for a lock.

    pysqlite's own transaction handling is switched off so that write transactions can take the
    write lock up front (``BEGIN IMMEDIATE``): a deferred transaction that reads and then writes
    fails at once with "database is locked" under contention instead of waiting its turn.
    """
    engine = sa.create_engine(url, connect_args={"timeout": busy_seconds, "check_same_thread": False})

    @sa.event.listens_for(engine, "connect")
    def _connect(dbapi_connection: Any, _record: Any) -> None:
        dbapi_connection.isolation_level = None
        cursor = dbapi_connection.cursor()
        for pragma in ("journal_mode=WAL", f"busy_timeout={int(busy_seconds * 1000)}", "synchronous=NORMAL",
                       "foreign_keys=ON"):
            cursor.execute(f"PRAGMA {pragma}")
        cursor.close()

    @sa.event.listens_for(engine, "begin")
    def _begin(connection: Connection) -> None:
        connection.exec_driver_sql(begin)

    return engine


class Database:
    """The engines every part of the store shares (one pool per process), and its transactions.

    ``local``: the store is an SQLite file on this host, whose reads (WAL mode) never wait for
    a lock or a network.
    """

    def __init__(self, url: str) -> None:
        """Connect to ``url`` (``sqlite:///...`` or ``postgresql://...``); SQLite gets a separate
        engine for writes, which take the write lock at ``BEGIN`` and wait for it up to 30 s. A
        WAL read waits for a lock only while another process recovers the file after a crash; the
        API reads in its event loop (:func:`app.dependencies.store_read`), so a read gives up after
        2 s (answered 503, as an outage) rather than stall every request for 30 s."""
        self.url = url
        self.local = url.startswith("sqlite")
        if self.local:
            self._writer = _sqlite_engine(url, "BEGIN IMMEDIATE", busy_seconds=30)
            self._reader = _sqlite_engine(url, "BEGIN", busy_seconds=2)
        else:
            # bounded waits: a database that does not answer is an outage (503), not a hung request
            self._writer = self._reader = sa.create_engine(url, pool_pre_ping=True, pool_size=10, max_overflow=20,
                                                           pool_timeout=10, connect_args={"connect_timeout": 5})

    def create_schema(self) -> None:
        """Create missing tables and add missing (nullable) columns to existing ones, so a store
        made by an older version keeps working (safe to call from every process at start)."""
        try:
            metadata.create_all(self._writer)
        except sa.exc.IntegrityError:  # another process created them at the same moment
            metadata.create_all(self._writer)
        inspector = sa.inspect(self._writer)
        for table in metadata.tables.values():
            present = {column["name"] for column in inspector.get_columns(table.name)}
            for column in table.columns:
                if column.name not in present and column.nullable:
                    kind = column.type.compile(dialect=self._writer.dialect)
                    try:
                        with self.write() as conn:
                            conn.exec_driver_sql(f'ALTER TABLE {table.name} ADD COLUMN "{column.name}" {kind}')
                    except (sa.exc.OperationalError, sa.exc.ProgrammingError):  # another process added it
                        pass

    @contextmanager
    def write(self) -> Iterator[Connection]:
        """A write transaction (committed on exit, rolled back on an exception)."""
        with self._writer.begin() as conn:
            yield conn

    @contextmanager
    def read(self) -> Iterator[Connection]:
        """A read-only transaction (never waits for SQLite's write lock)."""
        with self._reader.begin() as conn:
            yield conn

    def ping(self) -> None:
        """Raise if the store cannot be reached (``/readyz``)."""
        with self.read() as conn:
            conn.execute(sa.text("SELECT 1"))
