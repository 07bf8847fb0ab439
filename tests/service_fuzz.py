"""Hostile input, seeded (no tests here): damaged copies of real media, and whole hostile upload
requests built from them. ``tests/test_service_fuzz.py`` runs a small number in CI,
``bench/service_fuzz.py`` a few thousand.

A case is reproducible from ``(seed, index)``; its name says what it is, so a failure can be
replayed alone.
"""

from __future__ import annotations

import random
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import httpx

# MP4 boxes whose fields hold sizes, counts, durations, time scales and picture dimensions.
_MP4_BOXES = (b"mvhd", b"tkhd", b"mdhd", b"avc1", b"avcC", b"stsz", b"stco", b"stts", b"stsc", b"mp4a",
              b"esds", b"hdlr", b"elst", b"ctts", b"stss")
_EXTREMES = (b"\x00\x00\x00\x00", b"\xff\xff\xff\xff", b"\x7f\xff\xff\xff", b"\x80\x00\x00\x00", b"\x00\x00\x00\x01")
# Names and transcripts no one should choke on: control characters, bidi overrides, combining
# marks, emoji, NUL, path tricks, lone surrogates escaped as text.
HOSTILE_TEXT = ("\x00\x01\x07\x1b[31m", "\u202eevil\u202c.mp4", "e\u0301\u0301\u0301" * 50, "\U0001f600" * 100,
                "../../etc/passwd", "C:\\Windows\\win.ini", "\ufeff\u200b\u2028\u2029", "\ufffd\uffff\ufffe",
                "%00%2e%2e%2f", "a" * 5000, "\r\n\r\n--boundary--", "'; DROP TABLE jobs; --")


def mutate(data: bytes, rng: random.Random) -> tuple[str, bytes]:
    """A damaged copy of a real media file: ``(what was done, bytes)``."""
    kind = rng.choice(("truncate", "bitflip", "bitflip_head", "overwrite", "mp4_field", "wav_field",
                       "duplicate", "zero_tail"))
    buffer = bytearray(data)
    if kind == "truncate":
        cut = rng.randrange(1, len(data))
        return f"truncate@{cut}", bytes(buffer[:cut])
    if kind in ("bitflip", "bitflip_head"):
        span = min(len(data), 4096) if kind == "bitflip_head" else len(data)
        flips = rng.randint(1, 32)
        for _ in range(flips):
            position = rng.randrange(span)
            buffer[position] ^= 1 << rng.randrange(8)
        return f"{kind}x{flips}", bytes(buffer)
    if kind == "overwrite":
        start = rng.randrange(len(data))
        length = rng.randint(1, 512)
        buffer[start:start + length] = rng.randbytes(min(length, len(data) - start))
        return f"overwrite@{start}+{length}", bytes(buffer)
    if kind == "mp4_field":
        box = rng.choice(_MP4_BOXES)
        found = data.find(box)
        if found < 0:
            return mutate(data, rng)
        offset = found + rng.randrange(4, 40)
        buffer[offset:offset + 4] = rng.choice(_EXTREMES + (rng.randbytes(4),))
        return f"mp4_{box.decode()}@{offset - found}", bytes(buffer[:len(data)])
    if kind == "wav_field":
        return _wav_field(buffer, rng)
    if kind == "duplicate":  # a chunk repeated: timestamps going backwards, boxes twice
        start = rng.randrange(len(data))
        chunk = data[start:start + rng.randint(16, 65536)]
        return f"duplicate@{start}+{len(chunk)}", data[:start] + chunk + data[start:]
    cut = rng.randrange(len(data) // 2, len(data))
    return f"zero_tail@{cut}", bytes(buffer[:cut]) + bytes(len(data) - cut)


def _wav_field(buffer: bytearray, rng: random.Random) -> tuple[str, bytes]:
    """A WAV header with an absurd declared size, rate, channel count or sample format."""
    if buffer[:4] != b"RIFF":
        buffer[:4] = b"RIFF"
        return "riff_magic", bytes(buffer)
    field_name, offset, fmt, values = rng.choice((
        ("riff_size", 4, "<I", (0, 0xFFFFFFFF, 36)),
        ("format", 20, "<H", (0, 3, 0xFFFE, 0x55)),
        ("channels", 22, "<H", (0, 255, 0xFFFF)),
        ("rate", 24, "<I", (0, 1, 0xFFFFFFFF, 384000 * 64)),
        ("byte_rate", 28, "<I", (0, 0xFFFFFFFF)),
        ("block_align", 32, "<H", (0, 0xFFFF)),
        ("bits", 34, "<H", (0, 1, 64, 0xFFFF)),
        ("data_size", 40, "<I", (0, 0xFFFFFFFF, 0x7FFFFFFF)),
    ))
    value = rng.choice(values)
    struct.pack_into(fmt, buffer, offset, value)
    return f"wav_{field_name}={value}", bytes(buffer)


@dataclass
class Upload:
    """One hostile request to ``POST /v1/jobs`` or ``POST /v1/subjects``."""

    name: str
    route: str  # "/v1/jobs" or "/v1/subjects"
    files: list[tuple[str, tuple[str, bytes, str]]] = field(default_factory=list)
    fields: dict[str, str | list[str]] = field(default_factory=dict)
    headers: dict[str, str] = field(default_factory=dict)
    raw_body: bytes | None = None  # sent as is (not multipart-encoded by the client)
    slow: bool = False  # body trickled in small pieces with pauses


def uploads(seed: int, count: int, *, wav: bytes, mp4: bytes, subject_id: str, limit_bytes: int) -> Iterator[Upload]:
    """``count`` hostile requests, reproducible from ``seed``. ``limit_bytes`` is the service's
    per-file limit (``REWRITE_MAX_UPLOAD_MB``), for the limit+1 case."""
    rng = random.Random(seed)
    for index in range(count):
        kind = rng.choices(("audio", "footage", "extension", "transcript", "name", "empty", "over_limit",
                            "slow", "bomb", "garbage_body"),
                           weights=(30, 15, 8, 10, 6, 5, 3, 3, 4, 4))[0]
        tag = f"{index}:{kind}"
        if kind == "audio":
            what, data = mutate(rng.choice((wav, mp4)), rng)
            yield Upload(f"{tag}:{what}", "/v1/jobs", [("audio", ("line.wav", data, "audio/wav"))],
                         {"subject_id": subject_id})
        elif kind == "footage":
            what, data = mutate(mp4, rng)
            yield Upload(f"{tag}:{what}", "/v1/subjects", [("video", ("take.mp4", data, "video/mp4"))])
        elif kind == "extension":  # real content under a lying name and type
            data = rng.choice((wav, mp4, b"%PDF-1.4\n" + rng.randbytes(2000),
                               b"\x89PNG\r\n\x1a\n" + rng.randbytes(500)))
            name = rng.choice(("line.txt", "line.exe", "line.mp4", "line", ".wav", "line.wav.php"))
            yield Upload(f"{tag}:{name}", "/v1/jobs", [("audio", (name, data, rng.choice(
                ("text/plain", "application/octet-stream", "video/mp4", "audio/wav"))))], {"subject_id": subject_id})
        elif kind == "transcript":
            text = rng.choice(HOSTILE_TEXT) * rng.randint(1, 20)
            yield Upload(f"{tag}", "/v1/jobs", [("audio", ("line.wav", wav, "audio/wav"))],
                         {"subject_id": subject_id, "transcript": text})
        elif kind == "name":
            name = rng.choice(HOSTILE_TEXT)
            yield Upload(f"{tag}", "/v1/subjects", [("video", (name, mp4, "video/mp4"))],
                         {"name": rng.choice(HOSTILE_TEXT)})
        elif kind == "empty":
            yield Upload(f"{tag}", "/v1/jobs", [("audio", ("line.wav", b"", "audio/wav"))], {"subject_id": subject_id})
        elif kind == "over_limit":
            yield Upload(f"{tag}", "/v1/jobs", [("audio", ("line.wav", wav + bytes(limit_bytes + 1 - len(wav)),
                                                           "audio/wav"))], {"subject_id": subject_id})
        elif kind == "slow":
            yield Upload(f"{tag}", "/v1/jobs", [("audio", ("line.wav", mutate(wav, rng)[1], "audio/wav"))],
                         {"subject_id": subject_id}, slow=True)
        elif kind == "bomb":  # a compressed transcript the server must not inflate, or a field past its limit
            import gzip

            bomb = gzip.compress(b"a " * (8 << 20))
            if rng.random() < 0.5:
                yield Upload(f"{tag}:gzip_body", "/v1/jobs", raw_body=bomb,
                             headers={"Content-Encoding": "gzip", "Content-Type": "multipart/form-data; boundary=x"})
            else:
                yield Upload(f"{tag}:field_limit+1", "/v1/jobs", [("audio", ("line.wav", wav, "audio/wav"))],
                             {"subject_id": subject_id, "transcript": "a" * (256 * 1024 + 1)})
        else:
            part = b'--x\r\nContent-Disposition: form-data; name="audio"; filename="a"\r\n\r\n'
            body = rng.choice((b"", rng.randbytes(rng.randint(1, 5000)), b"--x\r\n" * 1000, part + wav[:1000]))
            yield Upload(f"{tag}:{len(body)}", rng.choice(("/v1/jobs", "/v1/subjects")), raw_body=body,
                         headers={"Content-Type": rng.choice(("multipart/form-data; boundary=x", "multipart/form-data",
                                                              "application/json", "text/plain"))})


@dataclass
class Tally:
    """What the service answered to a run of hostile uploads."""

    sent: int = 0
    by_status: dict[int, int] = field(default_factory=dict)
    server_errors: list[str] = field(default_factory=list)  # "case name: status body"
    unclear: list[str] = field(default_factory=list)  # a 4xx without the error body and its message
    accepted: list[str] = field(default_factory=list)  # ids of created jobs and subjects

    def row(self) -> dict[str, int]:
        """Counts for a table: requests, 2xx, 4xx, 5xx."""
        count = lambda low, high: sum(n for s, n in self.by_status.items() if low <= s < high)  # noqa: E731
        return {"requests": self.sent, "2xx": count(200, 300), "4xx": count(400, 500), "5xx": count(500, 600)}


def send(client: httpx.Client, url: str, key: str, upload: Upload, tally: Tally) -> None:
    """Send one hostile upload and record the answer (a dropped connection counts as a 5xx)."""
    import httpx

    headers = {"Authorization": f"Bearer {key}", **upload.headers}
    if upload.raw_body is not None:
        request = client.build_request("POST", url + upload.route, content=upload.raw_body, headers=headers)
    else:
        request = client.build_request("POST", url + upload.route, files=upload.files, data=upload.fields,
                                       headers=headers)
    if upload.slow:
        body = request.read()
        request = client.build_request("POST", url + upload.route, content=_trickle(body),
                                       headers={**request.headers, "Content-Length": str(len(body))})
    tally.sent += 1
    try:
        response = client.send(request)
    except httpx.HTTPError as error:
        tally.server_errors.append(f"{upload.name}: {type(error).__name__}: {error}")
        return
    tally.by_status[response.status_code] = tally.by_status.get(response.status_code, 0) + 1
    if response.status_code >= 500:
        tally.server_errors.append(f"{upload.name}: {response.status_code} {response.text[:200]}")
    elif response.status_code >= 400:
        try:
            message = response.json()["error"]["message"]
        except (ValueError, KeyError, TypeError):
            message = ""
        if not message:
            tally.unclear.append(f"{upload.name}: {response.status_code} {response.text[:200]}")
    else:
        tally.accepted.append(response.json()["id"])


def _trickle(body: bytes, piece: int = 16384, pause: float = 0.05) -> Iterator[bytes]:
    """A body sent slowly, as from a bad mobile connection."""
    import time

    for start in range(0, len(body), piece):
        time.sleep(pause)
        yield body[start:start + piece]


def decode_everything(path: Path) -> None:
    """What a worker does with an input: probe, load the audio, read every video frame."""
    from rewrite.media import VideoReader, load_audio, probe

    info = probe(path)
    if info.audio:
        load_audio(path)
    if info.video is not None:
        with VideoReader(path) as reader:
            for _ in reader:
                pass


def media_fuzz(seed: int, count: int, samples: tuple[bytes, bytes], root: Path) -> list[str]:
    """``count`` damaged files through :func:`decode_everything`: the errors that escaped as
    something other than a :class:`rewrite.errors.UserError` (each with its case and mutation)."""
    from rewrite.errors import UserError

    rng = random.Random(seed)
    escaped = []
    for index in range(count):
        what, data = mutate(rng.choice(samples), rng)
        path = root / f"case-{index}.bin"
        path.write_bytes(data)
        try:
            decode_everything(path)
        except UserError:
            pass
        except Exception as error:  # noqa: BLE001 - what the fuzz looks for
            escaped.append(f"{index}:{what}: {type(error).__module__}.{type(error).__name__}: {error}")
        path.unlink()
    return escaped
