"""``rewrite align MEDIA [--transcript FILE] -o OUT.TextGrid|OUT.json``."""

from __future__ import annotations

import argparse

from rewrite.cli.common import not_available


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser("align", help="phoneme segmentation of speech (forced alignment with a transcript, free phone recognition without)", description="phoneme segmentation of speech (forced alignment with a transcript, free phone recognition without).")
    parser.set_defaults(func=not_available("align", "the audio stage has not landed"))
