"""Service configuration: environment variables ``REWRITE_*`` (flags of ``rewrite serve`` /
``rewrite worker`` set the same variables), read once per process with pydantic-settings.

The defaults run everything in one data directory with no external service (SQLite job store,
SqliteHuey queue). Pointing ``REWRITE_DATABASE_URL`` at PostgreSQL and ``REWRITE_QUEUE_URL`` at
Redis scales out: every API and worker process then shares the database, the queue and the data
directory (a shared volume), and runs the same code.
"""

from __future__ import annotations

import os
import re
import secrets
from functools import cached_property
from pathlib import Path

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from rewrite.errors import UserError


def default_data_dir() -> Path:
    """``$XDG_DATA_HOME/video-rewrite`` (``~/.local/share/video-rewrite``): a per-user place that
    survives reboots, unlike ``/tmp``."""
    base = os.environ.get("XDG_DATA_HOME") or Path.home() / ".local" / "share"
    return Path(base) / "video-rewrite"


_UNITS = {"": 1, "s": 1, "m": 60, "h": 3600, "d": 86400}


def parse_duration(text: str) -> float:
    """``"7d"``, ``"12h"``, ``"30m"``, ``"90s"`` or ``"3600"`` in seconds; ValueError otherwise."""
    found = re.fullmatch(r"\s*(\d+(?:\.\d+)?)\s*([smhd]?)\s*", text)
    if not found or float(found.group(1)) <= 0:
        raise ValueError(f"{text!r} is not a duration: give seconds, or a number with s, m, h or d (e.g. 7d)")
    return float(found.group(1)) * _UNITS[found.group(2)]


class ConfigError(UserError):
    """The service configuration cannot work (bad URL, unreadable keys file, ...)."""

    code = "bad_config"


class Settings(BaseSettings):
    """Every knob of the service; the field name upper-cased with ``REWRITE_`` is its variable."""

    model_config = SettingsConfigDict(env_prefix="REWRITE_", extra="ignore")

    data_dir: Path = Field(default_factory=default_data_dir,
                           description="uploads, subjects, results (shared by all workers)")
    database_url: str = Field("", description="job store; default sqlite:///DATA_DIR/jobs.sqlite3")
    queue_url: str = Field("", description="queue; default SqliteHuey DATA_DIR/queue.sqlite3; redis://...")
    queue_name: str = Field("rewrite", description="queue name (Redis key prefix)")
    api_keys: str = Field("", description="comma-separated API keys")
    api_keys_file: Path | None = Field(None, description="file with one API key per line")
    open: bool = Field(False, description="no authentication (local use only)")
    max_upload_mb: float = Field(500.0, gt=0, description="largest accepted file, per file")
    max_files: int = Field(100, ge=1, description="most files in one request")
    max_video_seconds: float = Field(1800.0, gt=0, description="longest accepted footage, per video")
    max_audio_seconds: float = Field(600.0, gt=0, description="longest accepted new audio")
    lease_seconds: float = Field(30.0, gt=0, description="a running job whose worker is silent this long is re-queued")
    sweep_seconds: float = Field(10.0, gt=0, description="how often workers look for expired leases and lost messages")
    max_attempts: int = Field(3, ge=1, description="runs of a job (worker crashes) before it fails")
    worker_timeout_seconds: float = Field(10.0, gt=0, description="a worker process silent this long is dead: "
                                                                  "its running job is taken over")
    log_level: str = Field("INFO", description="worker log level (DEBUG, INFO, WARNING, ERROR)")
    worker_nice: int = Field(10, ge=0, le=19, description="CPU priority of workers (nice), so the API stays responsive")
    warm_up: bool = Field(True, description="workers pay the pipeline's one-off costs before taking jobs, not in "
                                            "their first job (rewrite.pipeline.warm_up)")
    retention: str = Field("7d", description="results, uploads of finished jobs and idempotency records are kept "
                                             "this long: seconds, or a number with s, m, h, d")
    min_free_mb: float = Field(1024.0, ge=0, description="free space the data dir keeps: uploads beyond it get "
                                                         "507, /readyz fails below it")
    quota_running: int = Field(0, ge=0, description="default per key: jobs running at once (0: no limit)")
    quota_queued: int = Field(0, ge=0, description="default per key: jobs waiting to run (0: no limit)")
    quota_requests_per_minute: int = Field(0, ge=0, description="default per key: requests a minute (0: no limit)")
    quota_stored_mb: int = Field(0, ge=0, description="default per key: MB of uploads and results kept (0: no limit)")
    webhook_secret: str = Field("", description="HMAC key material for webhooks; default: generated in DATA_DIR")
    webhook_attempts: int = Field(6, ge=1, description="deliveries tried per webhook")
    webhook_backoff_seconds: float = Field(2.0, gt=0, description="first retry delay, doubled each time")
    webhook_timeout_seconds: float = Field(10.0, gt=0, description="time a receiver has to answer")
    webhook_allow_private: bool = Field(False, description="allow webhooks to loopback, private and link-local "
                                                           "addresses (local use and tests)")

    @field_validator("data_dir")
    @classmethod
    def _absolute(cls, value: Path) -> Path:
        """Absolute, so that workers started in another directory find the same data dir."""
        return value.expanduser().resolve()

    @field_validator("retention")
    @classmethod
    def _duration(cls, value: str) -> str:
        """A duration the service can read (checked at start, not at the first sweep)."""
        parse_duration(value)
        return value

    # --- derived -------------------------------------------------------------------------------

    @cached_property
    def retention_seconds(self) -> float:
        """``retention`` in seconds (read per job row and per webhook: parsed once)."""
        return parse_duration(self.retention)

    @property
    def max_upload_bytes(self) -> int:
        """``max_upload_mb`` in bytes: the per-file limit uploads are checked against as they stream."""
        return int(self.max_upload_mb * 1024 * 1024)

    @property
    def checkin_seconds(self) -> float:
        """How often a worker process records that it is alive and renews its job's lease
        (``/readyz`` counts workers seen within ``worker_timeout_seconds``, four times this or more)."""
        return min(self.lease_seconds, self.worker_timeout_seconds) / 4

    @property
    def store_url(self) -> str:
        """SQLAlchemy URL of the job store (``postgresql://`` means the psycopg 3 driver)."""
        url = self.database_url or f"sqlite:///{self.data_dir / 'jobs.sqlite3'}"
        for prefix in ("postgresql://", "postgres://"):
            if url.startswith(prefix):
                return "postgresql+psycopg://" + url[len(prefix):]
        if not url.startswith(("sqlite:", "postgresql+")):
            raise ConfigError(f"REWRITE_DATABASE_URL={url!r}: use sqlite:///PATH or postgresql://USER@HOST/DB")
        return url

    def api_key_lines(self) -> list[str]:
        """The key entries: ``REWRITE_API_KEYS`` (comma-separated) plus the keys file's lines (re-read
        on every call, so keys can be rotated without a restart; :class:`app.auth.KeyRing` caches by
        the file's mtime). An entry is a key or ``sha256:HEX``, then optional per-key quotas."""
        lines = [k.strip() for k in self.api_keys.split(",") if k.strip()]
        if self.api_keys_file is not None:
            try:
                text = self.api_keys_file.read_text().splitlines()
            except OSError as error:
                raise ConfigError(f"REWRITE_API_KEYS_FILE={self.api_keys_file}: {error.strerror}; "
                                  "point it at a readable file with one key per line") from None
            lines += [line.strip() for line in text if line.strip() and not line.lstrip().startswith("#")]
        return lines

    @cached_property
    def webhook_key(self) -> bytes:
        """Server-wide webhook key material; per API key signing secrets derive from it.

        Without ``REWRITE_WEBHOOK_SECRET`` a random one is created once in the data dir (which
        all processes share), so signatures stay valid across restarts and hosts.
        """
        if self.webhook_secret:
            return self.webhook_secret.encode()
        path = self.data_dir / "webhook.key"
        if not path.exists():
            self.data_dir.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f".webhook.key.{os.getpid()}")
            tmp.write_text(secrets.token_hex(32))
            tmp.chmod(0o600)
            try:
                os.link(tmp, path)  # first writer wins; never overwrite a key in use
            except FileExistsError:
                pass
            finally:
                tmp.unlink()
        return path.read_text().strip().encode()

    def check_auth(self) -> None:
        """Refuse to start with no way to authenticate, unless explicitly open."""
        if not self.open and not self.api_key_lines():
            raise ConfigError("no API keys configured: set REWRITE_API_KEYS=KEY[,KEY...] or "
                              "REWRITE_API_KEYS_FILE=FILE, or run `rewrite serve --open` for local use")
