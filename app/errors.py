"""HTTP errors of the API: a status and the ``{"error": {"code", "message"}}`` body every 4xx has."""

from __future__ import annotations


class ApiError(Exception):
    """An error answer; ``message`` says what is wrong and what to do."""

    def __init__(self, status: int, code: str, message: str, headers: dict[str, str] | None = None) -> None:
        super().__init__(message)
        self.status = status
        self.code = code
        self.message = message
        self.headers = headers or {}

    def body(self) -> dict[str, dict[str, str]]:
        """The JSON body of the answer (:class:`app.schemas.ErrorBody`)."""
        return {"error": {"code": self.code, "message": self.message}}


def not_found(what: str, ident: str) -> ApiError:
    """404 both for missing things and for other keys' things (so ids do not leak)."""
    return ApiError(404, "not_found", f"no {what} {ident!r}; check the id (ids are per API key)")
