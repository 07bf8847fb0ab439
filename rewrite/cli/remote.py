"""``rewrite remote ...``."""

from __future__ import annotations

import argparse

from rewrite.cli.common import not_available


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("remote", help="talk to a running service from the shell", description="talk to a running service from the shell.")
    parser.set_defaults(func=not_available("remote", "the service has not landed"))
