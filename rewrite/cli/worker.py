"""``rewrite worker [--data-dir DIR]``."""

from __future__ import annotations

import argparse

from rewrite.cli.common import not_available


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("worker", help="a job worker for the HTTP service, on any host", description="a job worker for the HTTP service, on any host.")
    parser.set_defaults(func=not_available("worker", "the service has not landed"))
