"""Python client of the video-rewrite HTTP service. Needs only httpx (tqdm for progress bars,
if installed); it imports nothing of the pipeline, so it is light to install and to import.

>>> from rewrite.client import Client
>>> with Client("http://127.0.0.1:8000", api_key="KEY") as client:       # doctest: +SKIP
...     subject = client.subjects.create(videos=["take1.mp4", "take2.mp4"], name="anna")
...     subject = client.subjects.wait(subject.id)
...     job = client.jobs.create(subject.id, "line1.wav", transcript="hello there")
...     job = client.jobs.wait(job.id, progress=True)
...     client.jobs.download(job.id, "line1.mp4")

Every call retries with exponential backoff on connection errors and 5xx answers. Creating
calls send an ``Idempotency-Key`` (one per call, the same on each retry), so a retry after a
lost answer returns the resource the first attempt created instead of creating it twice.

The package is split by concern: :mod:`~rewrite.client.session` (the connection, retries,
downloads), :mod:`~rewrite.client.resources` (one method per API call), :mod:`~rewrite.client.records`
(the typed answers), :mod:`~rewrite.client.errors` and :mod:`~rewrite.client.webhooks`.
"""

from rewrite.client.errors import ApiError, ClientError, ServiceUnreachable, WebhookError
from rewrite.client.records import Batch, Job, JobError, Page, Subject
from rewrite.client.resources import Batches, Jobs, PathLike, Subjects, Transcript
from rewrite.client.session import Client
from rewrite.client.webhooks import sign_webhook, verify_webhook

__all__ = ["ApiError", "Batch", "Batches", "Client", "ClientError", "Job", "JobError", "Jobs", "Page", "PathLike",
           "ServiceUnreachable", "Subject", "Subjects", "Transcript", "WebhookError", "sign_webhook", "verify_webhook"]
