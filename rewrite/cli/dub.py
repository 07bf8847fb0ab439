"""``rewrite dub SUBJECT_DIR AUDIO [--transcript FILE] -o OUT.mp4``."""

from __future__ import annotations

import argparse

from rewrite.cli.common import not_available


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("dub", help="make a built subject mouth new audio", description="make a built subject mouth new audio.")
    parser.set_defaults(func=not_available("dub", "the selection stage has not landed"))
