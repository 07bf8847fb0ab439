"""The Python client and `rewrite remote` without a pipeline: light imports, webhook signatures,
and retries while the service is still starting (a real `rewrite serve` coming up late)."""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from rewrite.client import ApiError, Client, WebhookError, sign_webhook, verify_webhook
from test_service_harness import REWRITE, TEST_SETTINGS, free_port

HEAVY = ("numpy", "cv2", "librosa", "av", "sklearn", "rewrite.pipeline", "fastapi", "sqlalchemy", "huey")


def _imported(code: str) -> list[str]:
    probe = f"import sys\n{code}\nprint(sorted(m for m in {HEAVY!r} if m in sys.modules))"
    return json.loads(subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
                      .stdout.strip().splitlines()[-1].replace("'", '"'))


def test_client_imports_nothing_heavy() -> None:
    assert _imported("import rewrite.client") == []


@pytest.mark.parametrize("command", [["--help"], ["remote", "dub", "--help"], ["dub", "--help"]])
def test_cli_start_up_imports_nothing_heavy(command: list[str]) -> None:
    code = f"from rewrite.cli import main\ntry:\n    main({command!r})\nexcept SystemExit:\n    pass"
    assert _imported(code) == []


def test_api_errors_cross_to_another_process() -> None:
    # a pool's caller that gets an error answer hands the error to its parent pickled
    copy = pickle.loads(pickle.dumps(ApiError(401, "unauthorized", "give an API key")))
    assert (type(copy), copy.status, copy.code, copy.message, str(copy)) == (
        ApiError, 401, "unauthorized", "give an API key", "give an API key (HTTP 401, unauthorized)")


def test_webhook_signature_round_trip_and_refusals() -> None:
    body = json.dumps({"event": "job.succeeded", "job": {"id": "job_1"}}).encode()
    now = int(time.time())
    header = sign_webhook("s3cret", body, now)
    assert verify_webhook("s3cret", body, header)["job"]["id"] == "job_1"
    for secret, payload, signature, message in (
        ("other", body, header, "signature"),
        ("s3cret", body.replace(b"job_1", b"job_2"), header, "signature"),
        ("s3cret", body, sign_webhook("s3cret", body, now - 3600), "timestamp"),
        ("s3cret", body, "v1=deadbeef", "timestamp"),
    ):
        try:
            verify_webhook(secret, payload, signature)
        except WebhookError as error:
            assert message in str(error)
        else:
            raise AssertionError(f"accepted a bad delivery ({message})")


def test_client_retries_until_the_service_is_up(tmp_path: Path) -> None:
    port = free_port()
    env = {**os.environ, **TEST_SETTINGS, "REWRITE_DATA_DIR": str(tmp_path / "data")}
    result: dict[str, object] = {}

    def call() -> None:
        with Client(f"http://127.0.0.1:{port}", retries=8, backoff=0.5) as client:
            result["ready"] = client.ready()

    caller = threading.Thread(target=call)
    caller.start()  # nothing listens yet: the first attempts fail to connect
    time.sleep(1.0)
    server = subprocess.Popen([REWRITE, "serve", "--open", "--port", str(port), "--workers", "0"], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        caller.join(120)
    finally:
        server.terminate()
        server.wait(30)
    assert result.get("ready", {}).get("status") == "ready", result


def test_alignment_files_are_uploaded_and_checked_against_the_media(tmp_path: Path) -> None:
    """A real `rewrite serve` (no workers): an alignment that fits is accepted with its subject or
    job, one of a longer recording is a 422 naming both files, one with a transcript too is refused."""
    from rewrite.audio import Interval, Segmentation
    from rewrite.client import ApiError
    from test_service_harness import video

    clip = video("bbaf2n")   # 3 s
    fits = Segmentation([Interval("bin", 0.9, 2.1)], [Interval("sil", 0.0, 0.9), Interval("B", 0.9, 1.0),
                                                        Interval("IH", 1.0, 1.1), Interval("N", 1.1, 2.1)], 3.0)
    good = fits.write(tmp_path / "take.TextGrid")
    late = Segmentation(fits.words, fits.phones + [Interval("sil", 2.1, 9.0)], 9.0).write(tmp_path / "other.json")
    port = free_port()
    env = {**os.environ, **TEST_SETTINGS, "REWRITE_DATA_DIR": str(tmp_path / "data")}
    server = subprocess.Popen([REWRITE, "serve", "--open", "--port", str(port), "--workers", "0"], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        with Client(f"http://127.0.0.1:{port}", retries=20, backoff=0.5) as client:
            with pytest.raises(ApiError) as refused:
                client.subjects.create([clip], alignments=[late])
            assert (refused.value.status, refused.value.code) == (422, "bad_alignment")
            assert "'other.json'" in refused.value.message and "'bbaf2n.mp4' lasts 3.00 s" in refused.value.message
            subject = client.subjects.create([clip], alignments=[good])
            job = client.jobs.create(subject.id, clip, alignment=good)
            assert job.inputs["alignment"] == {"filename": "take.TextGrid", "words": 1, "phones": 5}
            with pytest.raises(ApiError, match="not both"):
                client.jobs.create(subject.id, clip, "bin blue", alignment=good)
    finally:
        server.terminate()
        server.wait(30)


def test_insert_options_become_one_form_field_per_line() -> None:
    from rewrite.client.resources import _option_fields

    fields, upload = _option_fields({"at": [1, 2.5], "until": [None, 4.0], "person": "0", "background": "reel.mp4",
                                     "background_of": None, "alpha": None})
    assert fields == {"at": ["1", "2.5"], "until": ["", "4.0"], "person": "0"} and upload == [("background", "reel.mp4")]
    assert _option_fields({"at": 72.3, "until": None, "background_of": "job_1"})[0] == {"at": "72.3",
                                                                                    "background_of": "job_1"}
