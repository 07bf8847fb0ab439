"""Progress reporting shared by the CLI (tqdm bar), the service (job records) and the library.

Long-running functions take ``progress: ProgressFn | None``; they call it with the stage name and
the fraction of that stage done. A callback may raise :class:`rewrite.errors.Canceled` to stop.
"""

from __future__ import annotations

from typing import Protocol


class ProgressFn(Protocol):
    def __call__(self, stage: str, fraction: float) -> None: ...


def report(progress: ProgressFn | None, stage: str, fraction: float) -> None:
    """Call ``progress`` if there is one, clamping ``fraction`` to [0, 1]."""
    if progress is not None:
        progress(stage, min(1.0, max(0.0, float(fraction))))
