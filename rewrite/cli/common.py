"""Helpers shared by the subcommand modules."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from rewrite.errors import UserError
from rewrite.progress import ProgressFn

EXIT_USER_ERROR = 2


@dataclass(frozen=True)
class CliContext:
    """Global options every subcommand sees: ``--debug`` (tracebacks) and quiet (no bars or chatter)."""

    debug: bool
    quiet: bool


@contextmanager
def progress_bar(ctx: CliContext) -> Iterator[ProgressFn | None]:
    """A ProgressFn drawing one tqdm bar per stage on stderr, or None when quiet / not a TTY."""
    if ctx.quiet:
        yield None
        return
    from tqdm import tqdm

    bars: dict[str, tqdm] = {}

    def update(stage: str, fraction: float) -> None:
        bar = bars.get(stage)
        if bar is None:
            for other in bars.values():
                other.close()
            bar = bars[stage] = tqdm(total=1000, desc=stage, unit="", file=sys.stderr, leave=True,
                                     bar_format="{desc:<14} {percentage:3.0f}%|{bar}| {elapsed}<{remaining}")
        bar.update(int(round(fraction * 1000)) - bar.n)

    try:
        yield update
    finally:
        for bar in bars.values():
            bar.close()


def existing_file(value: str) -> Path:
    """argparse type: a path that must exist as a file."""
    path = Path(value)
    if path.is_dir():
        raise UserError(f"{value}: is a directory, not a file; give the path of a file")
    if not path.is_file():
        raise UserError(f"{value}: no such file; check the path")
    return path


def number_in(low: float, high: float, what: str, kind: type = float) -> Callable[[str], float]:
    """argparse type: a number of ``kind`` in ``[low, high]`` (NaN is outside), named ``what`` in errors."""
    def parse(value: str) -> float:
        try:
            number = kind(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{value!r} is not a number; give {what} from {low} to {high}") from None
        if not low <= number <= high:
            raise argparse.ArgumentTypeError(f"{what} {number} is outside [{low}, {high}]")
        return number

    return parse


def read_text(path: Path, what: str = "transcript") -> str:
    """The UTF-8 text of a (transcript) file, or a one-line error saying how to fix it."""
    try:
        return existing_file(str(path)).read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise UserError(f"{path}: not UTF-8 text; save the {what} as plain UTF-8 text") from None


OVERWRITE_NOTE = "an existing file is replaced once the new one is complete"
"""Said in the help of every ``-o``: outputs replace existing files (never an input, never half-written)."""
