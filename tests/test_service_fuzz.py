"""Hostile input, seeded and small (``bench/service_fuzz.py`` runs thousands): damaged real media
must raise only :class:`rewrite.errors.UserError` in the media layer the workers use, and
hostile uploads to a real ``rewrite serve`` must get a 4xx with a message or a 202, never a 5xx,
and leave nothing on disk when refused."""

from __future__ import annotations

import os
import socket
import time
from pathlib import Path

import httpx
import pytest
import sqlalchemy as sa

from app.store import jobs
from service_fuzz import Tally, media_fuzz, send, uploads
from test_service_harness import KEY_A, SUBJECT_CLIPS, Service, backend, transcript, video, write_wav

SEED = int(os.environ.get("REWRITE_FUZZ_SEED", "16"))
MEDIA_CASES = int(os.environ.get("REWRITE_FUZZ_MEDIA", "80"))
UPLOAD_CASES = int(os.environ.get("REWRITE_FUZZ_UPLOADS", "60"))


@pytest.fixture(scope="module")
def samples(tmp_path_factory: pytest.TempPathFactory) -> tuple[bytes, bytes]:
    root = tmp_path_factory.mktemp("fuzz_samples")
    return write_wav(root / "line.wav", ("bbaf2n",)).read_bytes(), video("bbaf2n").read_bytes()


def test_damaged_media_raises_only_user_errors(samples: tuple[bytes, bytes], tmp_path: Path) -> None:
    escaped = media_fuzz(SEED, MEDIA_CASES, samples, tmp_path)
    assert not escaped, "\n".join(escaped)


def _abandoned_upload(port: int, wav: bytes) -> None:
    """A client that sends half an upload and disconnects."""
    body = (b'--x\r\nContent-Disposition: form-data; name="audio"; filename="a.wav"\r\n\r\n' + wav)
    with socket.create_connection(("127.0.0.1", port)) as sock:
        sock.sendall(b"POST /v1/jobs HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer " + KEY_A.encode()
                     + b"\r\nContent-Type: multipart/form-data; boundary=x\r\nContent-Length: "
                     + str(len(body) * 2).encode() + b"\r\n\r\n" + body[: len(body) // 2])
        time.sleep(0.2)


def test_hostile_uploads_get_4xx_and_leave_nothing(samples: tuple[bytes, bytes], tmp_path: Path) -> None:
    wav, mp4 = samples
    with backend("embedded") as chosen:
        # API only: accepted jobs stay queued, so this measures the API's handling alone (the
        # workers' side is the media test above and bench/service_fuzz.py)
        service = Service(chosen, tmp_path / "data", workers=0).start()
        try:
            with httpx.Client(timeout=60) as client:
                subject = client.post(f"{service.url}/v1/subjects", headers={"Authorization": f"Bearer {KEY_A}"},
                                      files=[("video", (f"{c}.mp4", video(c).read_bytes())) for c in SUBJECT_CLIPS[:1]],
                                      data={"transcript": transcript(SUBJECT_CLIPS[0]).read_text()})
                assert subject.status_code == 202, subject.text
                tally = Tally()
                for upload in uploads(SEED, UPLOAD_CASES, wav=wav, mp4=mp4, subject_id=subject.json()["id"],
                                      limit_bytes=1 << 20):
                    send(client, service.url, KEY_A, upload, tally)
                _abandoned_upload(service.port, wav)
            assert not tally.server_errors, "\n".join(tally.server_errors)
            assert not tally.unclear, "\n".join(tally.unclear)
            assert tally.row()["4xx"] > UPLOAD_CASES // 5, tally.by_status  # the cases are not all harmless
            deadline = time.monotonic() + 10
            staged = service.data_dir / "uploads"
            while any(staged.iterdir()) and time.monotonic() < deadline:  # the abandoned upload's cleanup
                time.sleep(0.2)
            assert not any(staged.iterdir()), list(staged.iterdir())
            with service.store().read() as conn:
                job_ids = set(conn.execute(sa.select(jobs.c.id)).scalars())
            assert {p.name for p in (service.data_dir / "jobs").iterdir()} == job_ids
        finally:
            service.stop()
