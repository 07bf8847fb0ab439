"""The connection to one service: authentication, retries with backoff, resumable downloads."""

from __future__ import annotations

import os
import random
import time
from collections.abc import Mapping, Sequence
from contextlib import ExitStack, suppress
from pathlib import Path
from typing import Any

import httpx

from rewrite.client.errors import ApiError, ClientError, ServiceUnreachable
from rewrite.client.resources import LONG_POLL_SECONDS, Batches, Jobs, PathLike, Subjects

_RETRY_STATUS = {429, 500, 502, 503, 504}


class Client:
    """Talks to one service. ``retries`` more attempts are made after a connection error or a
    5xx, waiting ``backoff * 2**n`` seconds (with jitter) before attempt ``n + 1``.

    Parameters
    ----------
    url
        The service, ``http://HOST:PORT`` or ``https://...``.
    api_key
        Sent as ``Authorization: Bearer``; None for a service without keys.
    timeout
        Seconds per request (a long poll waits up to 25 s more).
    retries, backoff
        Further attempts after a connection error or a 5xx, and the first wait in seconds.

    Attributes
    ----------
    subjects : Subjects
        Upload footage and follow its analysis.
    jobs : Jobs
        Dub jobs: create, wait, download, cancel, list.
    batches : Batches
        Many dubs of one subject in one request.

    Raises
    ------
    ClientError
        ``url`` is not an http(s) URL.

    Examples
    --------
    Making a client does not connect yet:

    >>> from rewrite.client import Client
    >>> with Client("http://127.0.0.1:8000/", api_key="KEY", retries=2) as client:
    ...     client.url
    'http://127.0.0.1:8000'
    >>> Client("127.0.0.1:8000")
    Traceback (most recent call last):
    rewrite.client.errors.ClientError: '127.0.0.1:8000' is not a service URL; give it as http://HOST:PORT (or https://...)

    A dub, against a running service (``rewrite serve``):

    >>> with Client("http://127.0.0.1:8000", api_key="KEY") as client:  # doctest: +SKIP
    ...     job = client.jobs.wait(client.jobs.create("sub_123", "line.wav", "hello there").id)
    ...     client.jobs.download(job.id, "line.mp4")
    PosixPath('line.mp4')
    """

    def __init__(self, url: str, api_key: str | None = None, *, timeout: float = 60.0, retries: int = 5,
                 backoff: float = 0.5) -> None:
        if not url.startswith(("http://", "https://")):
            raise ClientError(f"{url!r} is not a service URL; give it as http://HOST:PORT (or https://...)")
        headers = {"Authorization": f"Bearer {api_key}"} if api_key else {}
        self.url = url.rstrip("/")
        self.retries = retries
        self.backoff = backoff
        self._http = httpx.Client(base_url=self.url, headers=headers,
                                  timeout=httpx.Timeout(timeout, read=timeout + LONG_POLL_SECONDS))
        self.subjects = Subjects(self)
        self.jobs = Jobs(self)
        self.batches = Batches(self)

    def close(self) -> None:
        """Close the connection pool (``with Client(...) as client`` does it for you)."""
        self._http.close()

    def __enter__(self) -> Client:
        """The client itself; leaving the block closes it."""
        return self

    def __exit__(self, *_exc: object) -> None:
        """Close the connection pool."""
        self.close()

    def webhook_secret(self) -> str:
        """The secret your webhooks are signed with (for :func:`verify_webhook`)."""
        return self.request("GET", "/v1/webhook-secret").json()["secret"]

    def ready(self) -> dict[str, Any]:
        """``GET /readyz``: ``{"status": "ready", "queue_depth": ..., "workers": ...}`` once the service can take jobs."""
        return self.request("GET", "/readyz").json()

    def request(self, method: str, path: str, *, params: Mapping[str, Any] | None = None,
                data: Mapping[str, Any] | None = None, upload: Sequence[tuple[str, PathLike]] = (),
                headers: Mapping[str, str] | None = None) -> httpx.Response:
        """One API call with retries; ``upload`` lists ``(field, path)`` files, re-opened (and
        streamed from disk) on every attempt.

        Parameters
        ----------
        method, path
            The HTTP method and the path under the service URL (``/v1/jobs``).
        params, data
            Query parameters and form fields.
        upload
            ``(field, path)`` pairs sent as multipart files.
        headers
            Extra request headers.

        Returns
        -------
        httpx.Response
            The successful answer.

        Raises
        ------
        ApiError
            An error answer (a 4xx, or a 5xx after the last attempt).
        ServiceUnreachable
            No answer after the last attempt.

        Examples
        --------
        >>> client.request("GET", "/v1/jobs", params={"limit": 1}).json()["items"]  # doctest: +SKIP
        [...]
        """
        for attempt in range(self.retries + 1):
            try:
                with ExitStack() as opened:
                    multipart = [(name, (Path(p).name, opened.enter_context(open(p, "rb")), "application/octet-stream"))
                                 for name, p in upload] or None
                    response = self._http.request(method, path, params=params, data=data, files=multipart,
                                                  headers=headers)
                if response.status_code not in _RETRY_STATUS or attempt == self.retries:
                    break
            except httpx.TransportError as error:
                if attempt == self.retries:
                    raise ServiceUnreachable(f"cannot reach {self.url} ({type(error).__name__}: {error}) after "
                                             f"{self.retries + 1} attempts; is the service running?") from None
            self._sleep(attempt)
        if response.is_error:
            raise _api_error(response)
        return response

    def _sleep(self, attempt: int) -> None:
        """Back off before the next attempt; the jitter keeps many clients from retrying in step."""
        time.sleep(self.backoff * 2 ** attempt * random.uniform(0.5, 1.5))

    def download(self, path: str, destination: PathLike) -> Path:
        """Stream a file to ``destination`` (written to ``.part`` then renamed); an interrupted
        transfer resumes with an HTTP Range request instead of starting over.

        Parameters
        ----------
        path
            The file's path under the service URL (``/v1/jobs/{id}/result``).
        destination
            Where to save it; its folder is made if missing.

        Returns
        -------
        pathlib.Path
            ``destination``.

        Raises
        ------
        ClientError
            ``destination`` cannot be written.
        ApiError, ServiceUnreachable
            As for :meth:`request`.

        Examples
        --------
        >>> client.download(f"/v1/jobs/{job.id}/result", "out/line.mp4")  # doctest: +SKIP
        PosixPath('out/line.mp4')
        """
        destination = Path(destination)
        partial = destination.with_name(destination.name + ".part")
        try:
            destination.parent.mkdir(parents=True, exist_ok=True)
            partial.unlink(missing_ok=True)
            return self._download(path, destination, partial)
        except OSError as error:
            raise ClientError(f"{destination}: cannot be written ({error.strerror or error}); "
                              "choose another place or free some space") from None
        finally:  # a failed transfer leaves no .part file behind (a finished one was renamed)
            with suppress(OSError):
                partial.unlink(missing_ok=True)

    def _download(self, path: str, destination: Path, partial: Path) -> Path:
        """The transfer of :meth:`download`, resuming into ``partial`` while the ETag is unchanged."""
        etag: str | None = None
        for attempt in range(self.retries + 1):
            have = partial.stat().st_size if partial.exists() else 0
            headers = {"Range": f"bytes={have}-", "If-Range": etag} if have and etag else {}
            try:
                with self._http.stream("GET", path, headers=headers) as response:
                    if response.status_code in _RETRY_STATUS and attempt < self.retries:
                        self._sleep(attempt)
                        continue
                    if response.is_error:
                        response.read()
                        raise _api_error(response)
                    etag = response.headers.get("etag")
                    with partial.open("ab" if response.status_code == 206 else "wb") as out:
                        for chunk in response.iter_bytes(1 << 20):
                            out.write(chunk)
                os.replace(partial, destination)
                return destination
            except httpx.TransportError as error:
                if attempt == self.retries:
                    raise ServiceUnreachable(f"download of {path} failed ({error}); try again") from None
                self._sleep(attempt)
        raise ServiceUnreachable(f"download of {path} kept failing with server errors; try again later")


def _api_error(response: httpx.Response) -> ApiError:
    """The :class:`ApiError` of an error answer (the service's JSON body, or whatever a proxy sent)."""
    try:
        error = response.json()["error"]
        return ApiError(response.status_code, error["code"], error["message"])
    except (ValueError, KeyError, TypeError):
        return ApiError(response.status_code, "http_error", response.text[:200] or response.reason_phrase)
