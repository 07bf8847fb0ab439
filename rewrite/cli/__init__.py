"""The ``rewrite`` command line. One module per subcommand; this module only dispatches.

Convention: a :class:`rewrite.errors.UserError` (bad file, bad option) prints one line
``rewrite: error: <what is wrong and what to do>`` and exits 2; ``--debug`` shows the traceback.
Long work shows a progress bar on a terminal unless ``--quiet``.

Other installed packages add subcommands through the entry point group ``rewrite.commands``: each
entry is a ``register(subparsers)`` function. The HTTP service's ``serve`` and ``worker`` come
that way (from :mod:`app.cli`), so the library never imports the service.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from importlib.metadata import entry_points

from rewrite import __version__
from rewrite.cli import align, dub, remote, run, subject, track
from rewrite.cli.common import EXIT_USER_ERROR, CliContext
from rewrite.errors import UserError
from rewrite.outputs import os_error_message

COMMANDS = (align, track, subject, dub, run, remote)
PLUGIN_GROUP = "rewrite.commands"


class _Parser(argparse.ArgumentParser):
    """argparse, but option errors use our one-line format and exit code."""

    def error(self, message: str) -> None:  # type: ignore[override]
        """Print ``prog: error: message (see --help)`` and exit 2 (argparse would print usage too)."""
        self.exit(EXIT_USER_ERROR, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    """The ``rewrite`` parser with every subcommand registered."""
    parser = _Parser(
        prog="rewrite",
        description="Video Rewrite: make the person in your footage mouth new audio.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    parser.add_argument("--quiet", "-q", action="store_true", help="no progress bars or chatter")
    sub = parser.add_subparsers(title="commands", metavar="COMMAND", parser_class=_Parser)
    for command in COMMANDS:
        command.register(sub)
    for plugin in sorted(entry_points(group=PLUGIN_GROUP), key=lambda entry: entry.name):
        plugin.load()(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv[: _first_command(argv)]
    parser = build_parser()
    try:
        # Inside the try: argparse ``type=`` checks (e.g. existing_file) raise UserError too.
        args = parser.parse_args(argv)
        if not hasattr(args, "func"):
            parser.print_help()
            return EXIT_USER_ERROR
        ctx = CliContext(debug=args.debug, quiet=args.quiet or not sys.stderr.isatty())
        return int(args.func(args, ctx) or 0)
    except UserError as error:
        if debug:
            raise
        print(f"rewrite: error: {error}", file=sys.stderr)
        return EXIT_USER_ERROR
    except OSError as error:  # disk full, read-only file system, permissions: the user's to fix
        message = os_error_message(error)
        if debug or message is None:
            raise
        print(f"rewrite: error: {message} (--debug shows where)", file=sys.stderr)
        return EXIT_USER_ERROR
    except KeyboardInterrupt:
        print("rewrite: interrupted", file=sys.stderr)
        return 130


def _first_command(argv: list[str]) -> int:
    """Index of the first subcommand word: global options such as ``--debug`` come before it."""
    return next((i for i, arg in enumerate(argv) if not arg.startswith("-")), len(argv))
