"""``rewrite track VIDEO -o track.npz|track.json [--preview overlay.mp4]``."""

from __future__ import annotations

import argparse

from rewrite.cli.common import not_available


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("track", help="face track of footage", description="face track of footage.")
    parser.set_defaults(func=not_available("track", " landmarks, head pose, lip shape per frame:the face stage has not landed"))
