"""``rewrite serve [--host H] [--port P] [--data-dir DIR] [--workers N]``."""

from __future__ import annotations

import argparse

from rewrite.cli.common import not_available


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("serve", help="the HTTP job service with embedded workers", description="the HTTP job service with embedded workers.")
    parser.set_defaults(func=not_available("serve", "the service has not landed"))
