"""What goes wrong talking to the service: each a :class:`~rewrite.errors.UserError` with a message
saying what to do."""

from __future__ import annotations

from rewrite.errors import UserError


class ApiError(UserError):
    """The service refused the request (4xx), or kept failing (5xx) after all retries."""

    def __init__(self, status: int, code: str, message: str) -> None:
        super().__init__(f"{message} (HTTP {status}, {code})")
        self.status = status
        self.code = code
        self.message = message

    def __reduce__(self) -> tuple[type[ApiError], tuple[int, str, str]]:
        """Pickled with its own arguments, so that it crosses to another process (a pool's caller)."""
        return type(self), (self.status, self.code, self.message)


class ServiceUnreachable(UserError):
    """No answer from the service (connection refused, timeouts) after all retries."""

    code = "unreachable"


class WebhookError(UserError):
    """A webhook delivery whose signature or timestamp does not check out."""

    code = "bad_webhook"


class ClientError(UserError):
    """A call that cannot be made as asked (bad URL, transcripts not matching the files, unwritable download)."""

    code = "bad_request"
