"""Operating the service in the open (issue 16), without starting a server: webhook targets,
API key hashes, on a real SQLite store and real sockets."""

from __future__ import annotations

import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import httpx
import pytest

from app import webhooks
from app.errors import ApiError
from app.settings import Settings
from app.store import SUCCEEDED, Store, new_id
from app.validate import parse_webhook_url

_INTERNAL = ("http://127.0.0.1:9/hook", "http://localhost/x", "http://10.1.2.3/", "http://192.168.0.10:8080/",
             "http://172.16.5.4/", "http://169.254.169.254/latest/meta-data/", "http://[::1]/",
             "http://[fe80::1]/", "http://224.0.0.1/", "http://0.0.0.0/", "http://[::ffff:127.0.0.1]/",
             "http://100.64.0.1/")


@pytest.mark.parametrize("url", _INTERNAL)
def test_webhooks_to_internal_addresses_are_refused(url: str) -> None:
    with pytest.raises(ApiError) as refused:
        parse_webhook_url(url, allow_private=False)
    assert refused.value.status == 422 and refused.value.code == "unsafe_webhook"
    assert "REWRITE_WEBHOOK_ALLOW_PRIVATE" in refused.value.message
    assert parse_webhook_url(url, allow_private=True) == url  # the operator's choice, for local use


def test_webhook_checks_and_pins_the_address() -> None:
    assert webhooks.checked_addresses("https://8.8.8.8/hook", allow_private=False) == ["8.8.8.8"]
    with pytest.raises(webhooks.UnsafeTarget, match="does not resolve"):
        webhooks.checked_addresses("http://no-such-host.invalid/hook", allow_private=False)
    with pytest.raises(ApiError, match="http:// or https://"):
        parse_webhook_url("http://example.com:notaport/", allow_private=False)
    assert webhooks._pinned("https://user@hooks.example.com:8443/p?q=1", "93.184.216.34") == (
        "https://93.184.216.34:8443/p?q=1", {"Host": "hooks.example.com:8443"}, {"sni_hostname": "hooks.example.com"})
    assert webhooks._pinned("http://example.com/p", "2001:db8::1")[0] == "http://[2001:db8::1]/p"


class _Receiver(BaseHTTPRequestHandler):
    hits: list[str] = []

    def do_POST(self) -> None:  # noqa: N802 - the http.server API
        self.rfile.read(int(self.headers["Content-Length"]))
        _Receiver.hits.append(self.headers["Host"])
        self.send_response(204)
        self.end_headers()

    def log_message(self, *args: object) -> None:
        pass


def _finished_job_with_webhook(store: Store, url: str) -> str:
    now = time.time()
    job_id = new_id("job")
    store.create(owner="o", idempotency_key=None, request_hash="", resource=job_id, new_jobs=[dict(
        id=job_id, owner="o", kind="dub", subject_id="sub_x", state=SUCCEEDED, progress=1.0, created_at=now,
        updated_at=now, stages={}, attempt=1, cancel_requested=False, options={}, inputs={}, artifacts={},
        webhook_url=url, webhook_state="pending", webhook_next_at=0.0, webhook_attempts=0)])
    return job_id


def test_delivery_rechecks_the_target(tmp_path: Path) -> None:
    """A URL accepted earlier (or whose DNS now answers differently) is re-checked at delivery: a
    private target gets no request; with private targets allowed, the receiver gets the delivery
    with its own Host header, on the address that was checked."""
    server = ThreadingHTTPServer(("127.0.0.1", 0), _Receiver)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    url = f"http://localhost:{server.server_port}/hook"
    try:
        for allow, expected in ((False, "pending"), (True, "delivered")):
            settings = Settings(data_dir=tmp_path, webhook_allow_private=allow, webhook_secret="s")
            store = Store(settings.store_url)
            store.create_schema()
            job_id = _finished_job_with_webhook(store, url)
            with httpx.Client() as client:
                webhooks.deliver(settings, store, store.get_job(None, job_id), client)
            row = store.get_job(None, job_id)
            assert row["webhook_state"] == expected, row["webhook_error"]
            if not allow:
                assert "loopback" in row["webhook_error"] and not _Receiver.hits
        assert _Receiver.hits == [f"localhost:{server.server_port}"]
    finally:
        server.shutdown()
