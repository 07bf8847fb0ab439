"""``rewrite align MEDIA [--transcript FILE] -o OUT.TextGrid|OUT.json``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rewrite.cli.common import CliContext, existing_file, progress_bar
from rewrite.errors import UserError

_SUFFIXES = (".textgrid", ".json")


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "align", help="phoneme segmentation of speech (forced alignment with a transcript, free phone recognition without)",
        description="Phoneme segmentation of speech: with a transcript, forced alignment of its words and "
                    "phones; without, free phone recognition. MEDIA may be an audio file or a video "
                    "(its soundtrack is used).")
    parser.add_argument("media", type=Path, help="audio file or video with a soundtrack")
    parser.add_argument("--transcript", type=Path, metavar="FILE",
                        help="plain-text transcript of the speech (UTF-8); without it, phones are recognised freely")
    parser.add_argument("-o", "--output", required=True, type=Path, metavar="OUT",
                        help="where to write the segmentation: .TextGrid (Praat, tiers words and phones) or .json (with scores)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace, ctx: CliContext) -> int:
    from rewrite.audio import segment

    if args.output.suffix.lower() not in _SUFFIXES:
        raise UserError(f"-o {args.output}: the segmentation is written as .TextGrid or .json; choose one of these suffixes")
    existing_file(str(args.media))
    transcript = None
    if args.transcript is not None:
        try:
            transcript = existing_file(str(args.transcript)).read_text(encoding="utf-8")
        except UnicodeDecodeError:
            raise UserError(f"--transcript {args.transcript}: not UTF-8 text; save the transcript as plain UTF-8") from None
    with progress_bar(ctx) as progress:
        seg = segment(args.media, transcript, progress=progress)
    seg.write(args.output)
    for warning in seg.warnings:
        print(f"rewrite align: warning: {warning}", file=sys.stderr)
    if not ctx.quiet:
        what = f"{len(seg.words)} words, " if transcript is not None else ""
        print(f"{args.output}: {what}{len(seg.phones)} phones over {seg.duration:.2f} s", file=sys.stderr)
    return 0
