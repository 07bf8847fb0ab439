"""``rewrite run --video VIDEO --audio AUDIO -o OUT.mp4``."""

from __future__ import annotations

import argparse

from rewrite.cli.common import not_available


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("run", help="one shot", description="one shot.")
    parser.set_defaults(func=not_available("run", " build the subject (cached) and dub it; with no inputs, the bundled sample:the compositing stage has not landed"))
