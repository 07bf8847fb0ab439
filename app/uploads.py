"""Receiving multipart uploads: streamed straight to files in the data dir, with limits.

Starlette's form parser spools files to the system temp dir with no size limit and only then
hands them over; here every file part is written as it arrives into a private directory under
``DATA_DIR/uploads`` (server-chosen names), hashed on the way (for ``Idempotency-Key``), and
cut off with 413 as soon as it passes the size limit. The caller moves the directory into place
or deletes it, so a rejected request leaves nothing behind.
"""

from __future__ import annotations

import hashlib
import re
import shutil
import unicodedata
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from python_multipart.exceptions import MultipartParseError
from python_multipart.multipart import MultipartParser, MultipartState, parse_options_header
from starlette.requests import ClientDisconnect, Request

from app.errors import ApiError

MAX_FIELD_BYTES = 256 * 1024  # a transcript or an option; a whole screenplay is far below this
# After a file passes the limit the rest of the body is read and dropped, up to this much, so
# that the client (still sending) gets to read the 413 instead of a broken connection.
_DRAIN_BYTES = 32 * 1024 * 1024


@dataclass
class UploadedFile:
    """One received file part: where it is stored and what the client called it."""

    field: str
    filename: str  # the client's name, cleaned for display; never used as a path
    path: Path
    size: int = 0
    sha256: str = ""


@dataclass
class Form:
    """A received multipart form: text fields and files in request order, and a digest of all of
    it (names, filenames, contents) that identifies the request for idempotency."""

    directory: Path
    fields: list[tuple[str, str]] = field(default_factory=list)
    files: list[UploadedFile] = field(default_factory=list)
    digest: str = ""

    def values(self, name: str) -> list[str]:
        """Every value of a repeatable text field, in request order (e.g. one transcript per file)."""
        return [value for key, value in self.fields if key == name]

    def value(self, name: str) -> str | None:
        """The single value of an optional field ('' counts as absent); 422 if repeated."""
        values = self.values(name)
        if len(values) > 1:
            raise ApiError(422, "bad_option", f"field {name!r} was sent {len(values)} times; send it once")
        return values[0].strip() or None if values else None

    def files_named(self, name: str) -> list[UploadedFile]:
        """The files sent under field ``name``, in request order."""
        return [f for f in self.files if f.field == name]

    def discard(self) -> None:
        """Delete what is still staged (files already moved to a job are not here any more)."""
        shutil.rmtree(self.directory, ignore_errors=True)


def display_name(raw: str) -> str:
    """A client filename made safe to show: last path component, no control characters, short."""
    name = re.split(r"[/\\]", raw)[-1]
    name = "".join(ch for ch in unicodedata.normalize("NFC", name) if unicodedata.category(ch)[0] != "C")
    return name.strip()[:200] or "upload"


class _Receiver:
    """Callbacks of python-multipart's streaming parser, writing parts as they come."""

    def __init__(self, form: Form, *, file_fields: set[str], text_fields: set[str], max_file_bytes: int,
                 max_files: int) -> None:
        self.form = form
        self.file_fields = file_fields
        self.text_fields = text_fields
        self.max_file_bytes = max_file_bytes
        self.max_files = max_files
        self.digest = hashlib.sha256()
        self._header_name = b""
        self._header_value = b""
        self._headers: dict[bytes, bytes] = {}
        self._name = ""
        self._file: UploadedFile | None = None
        self._out: BinaryIO | None = None
        self._hash = hashlib.sha256()
        self._text = bytearray()

    def callbacks(self) -> dict[str, Callable[..., None]]:
        """The callbacks to give :class:`multipart.MultipartParser`."""
        return {
            "on_part_begin": self._part_begin,
            "on_header_field": lambda data, start, end: self._append_header("_header_name", data[start:end]),
            "on_header_value": lambda data, start, end: self._append_header("_header_value", data[start:end]),
            "on_header_end": self._header_end,
            "on_headers_finished": self._headers_finished,
            "on_part_data": self._part_data,
            "on_part_end": self._part_end,
        }

    def _append_header(self, attr: str, data: bytes) -> None:
        """Header names and values may arrive in pieces split across chunks."""
        setattr(self, attr, getattr(self, attr) + data)

    def _part_begin(self) -> None:
        """A new part: forget the previous part's headers."""
        self._headers = {}

    def _header_end(self) -> None:
        """One header of a part is complete."""
        self._headers[self._header_name.strip().lower()] = self._header_value.strip()
        self._header_name = self._header_value = b""

    def _headers_finished(self) -> None:
        """A part's headers are in: refuse an unexpected field or too many, open a file part's file."""
        _, params = parse_options_header(self._headers.get(b"content-disposition", b""))
        self._name = params.get(b"name", b"").decode("utf-8", "replace")
        filename = params.get(b"filename")
        if filename is not None:
            if self._name not in self.file_fields:
                raise ApiError(422, "bad_field", f"unexpected file field {self._name!r}; this endpoint takes "
                                                 f"files in {sorted(self.file_fields)}")
            if len(self.form.files) >= self.max_files:
                raise ApiError(413, "too_many_files", f"more than {self.max_files} files in one request "
                                                      "(REWRITE_MAX_FILES); send fewer per request")
            path = self.form.directory / f"part-{len(self.form.files)}"
            self._file = UploadedFile(self._name, display_name(filename.decode("utf-8", "replace")), path)
            self._out = path.open("wb")
            self._hash = hashlib.sha256()
        else:
            if len(self.form.fields) >= 2 * self.max_files + 16:  # a transcript per file, and options
                raise ApiError(413, "too_many_fields", f"more than {len(self.form.fields)} form fields in one "
                                                       "request; send one transcript per file and each option once")
            if self._name not in self.text_fields and self._name not in self.file_fields:
                raise ApiError(422, "bad_field", f"unexpected field {self._name!r}; this endpoint takes "
                                                 f"{sorted(self.text_fields | self.file_fields)}")
            self._file = None
            self._text = bytearray()

    def _part_data(self, data: bytes, start: int, end: int) -> None:
        """A chunk of a part's body: append it to the text, or write and hash it (within the limits)."""
        chunk = data[start:end]
        if self._file is None:
            self._text += chunk
            if len(self._text) > MAX_FIELD_BYTES:
                raise ApiError(413, "field_too_large", f"field {self._name!r} is longer than "
                                                       f"{MAX_FIELD_BYTES // 1024} KB; shorten it")
            return
        assert self._out is not None
        self._file.size += len(chunk)
        if self._file.size > self.max_file_bytes:
            raise ApiError(413, "file_too_large",
                           f"{self._file.filename!r} is larger than the {self.max_file_bytes / 2**20:g} MB "
                           "upload limit (REWRITE_MAX_UPLOAD_MB); compress or split it")
        self._out.write(chunk)
        self._hash.update(chunk)

    def _part_end(self) -> None:
        """A part is complete: keep it and add it to the request digest."""
        if self._file is not None:
            assert self._out is not None
            self._out.close()
            self._out = None
            self._file.sha256 = self._hash.hexdigest()
            self.form.files.append(self._file)
            record = f"file\0{self._name}\0{self._file.filename}\0{self._file.sha256}\0"
        else:
            try:
                value = self._text.decode("utf-8")
            except UnicodeDecodeError:
                raise ApiError(422, "bad_field", f"field {self._name!r} is not UTF-8 text") from None
            if self._name in self.file_fields:
                raise ApiError(422, "bad_field", f"field {self._name!r} must be a file upload "
                                                 "(multipart part with a filename)")
            self.form.fields.append((self._name, value))
            record = f"field\0{self._name}\0{value}\0"
        self.digest.update(record.encode())

    def close(self) -> None:
        """Close the file of a part left unfinished by an error."""
        if self._out is not None:
            self._out.close()


async def receive_form(request: Request, directory: Path, *, file_fields: set[str], text_fields: set[str],
                       max_file_bytes: int, max_files: int) -> Form:
    """Stream a ``multipart/form-data`` request body into ``directory`` (created here).

    Raises :class:`ApiError` (415 not multipart, 413 too large, 422 unexpected or malformed
    fields, 400 broken body); ``directory`` is removed then.
    """
    content_type, params = parse_options_header(request.headers.get("content-type", ""))
    if content_type != b"multipart/form-data" or not params.get(b"boundary"):
        raise ApiError(415, "not_multipart", "send the request as multipart/form-data (files as parts with a filename)")
    limit = max_files * max_file_bytes + max_files * MAX_FIELD_BYTES
    length = request.headers.get("content-length", "")
    if length.isdigit() and int(length) > limit:
        raise ApiError(413, "request_too_large", f"the request is {int(length) / 2**20:.0f} MB; at most {max_files} "
                                                 f"files of {max_file_bytes / 2**20:g} MB each are accepted")
    directory.mkdir(parents=True)
    form = Form(directory)
    receiver = _Receiver(form, file_fields=file_fields, text_fields=text_fields,
                         max_file_bytes=max_file_bytes, max_files=max_files)
    parser = MultipartParser(params[b"boundary"], receiver.callbacks())
    stream = request.stream()
    try:
        async for chunk in stream:
            parser.write(chunk)
        if parser.state != MultipartState.END:
            raise ApiError(400, "bad_body", "the multipart body ends before its closing boundary; "
                                            "send the whole request again")
    except ApiError:
        receiver.close()
        form.discard()
        await _drain(stream)
        raise
    except MultipartParseError as error:
        receiver.close()
        form.discard()
        raise ApiError(400, "bad_body", f"the multipart body cannot be parsed ({error}); send it again") from None
    except ClientDisconnect:
        receiver.close()
        form.discard()
        raise
    form.digest = receiver.digest.hexdigest()
    return form


async def _drain(stream: object) -> None:
    """Read and drop what the client is still sending, up to a limit (see ``_DRAIN_BYTES``)."""
    dropped = 0
    try:
        async for chunk in stream:  # type: ignore[attr-defined]
            dropped += len(chunk)
            if dropped > _DRAIN_BYTES:
                return
    except ClientDisconnect:
        return
