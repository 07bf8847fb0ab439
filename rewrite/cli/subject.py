"""``rewrite subject build VIDEO [VIDEO ...] [--transcripts DIR] -o SUBJECT_DIR [--append]``."""

from __future__ import annotations

import argparse

from rewrite.cli.common import not_available


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("subject", help="build and inspect subject databases (triphone clips of footage)",
                            description="Build and inspect subject databases.")
    actions = parser.add_subparsers(title="actions", metavar="ACTION", parser_class=type(parser))
    build = actions.add_parser("build", help="cut footage into a triphone-clip database",
                               description="Cut footage into a triphone-clip database.")
    build.set_defaults(func=not_available("subject build", "the subject stage has not landed"))
