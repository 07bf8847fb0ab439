"""``rewrite align MEDIA [--transcript FILE] -o OUT.TextGrid|OUT.json``."""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

from rewrite.cli.common import OVERWRITE_NOTE, CliContext, existing_file, progress_bar, read_text
from rewrite.outputs import atomic_output, check_output

_SUFFIXES = (".TextGrid", ".json")


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``rewrite align`` to the subcommands."""
    parser = sub.add_parser(
        "align", help="phoneme segmentation of speech (forced alignment with a transcript, free phone recognition without)",
        description="Phoneme segmentation of speech: with a transcript, forced alignment of its words and "
                    "phones; without, free phone recognition. MEDIA may be an audio file or a video "
                    "(its soundtrack is used).")
    parser.add_argument("media", type=Path, help="audio file or video with a soundtrack")
    parser.add_argument("--transcript", type=Path, metavar="FILE",
                        help="plain-text transcript of the speech (UTF-8); without it, phones are recognised freely")
    parser.add_argument("-o", "--output", required=True, type=Path, metavar="OUT",
                        help="where to write the segmentation: .TextGrid (Praat, tiers words, phones and the words' confidence) or "
                             ".json (with scores and warnings); "
                             f"{OVERWRITE_NOTE}")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace, ctx: CliContext) -> int:
    """Segment the media and write the TextGrid/JSON."""
    from rewrite.audio import segment

    existing_file(str(args.media))
    check_output(args.output, suffixes=_SUFFIXES, what="-o", inputs=(args.media, args.transcript))
    transcript = read_text(args.transcript) if args.transcript is not None else None
    with progress_bar(ctx) as progress:
        seg = segment(args.media, transcript, progress=progress)
    with atomic_output(args.output) as partial:
        seg.write(partial)
    for warning in seg.warnings:
        print(f"rewrite align: warning: {warning}", file=sys.stderr)
    if not ctx.quiet:
        what = f"{len(seg.words)} words, " if transcript is not None else ""
        if seg.words:
            lowest = min(seg.words, key=lambda w: w.score)
            what += f"confidence median {statistics.median(w.score for w in seg.words):.2f}, lowest {lowest.label!r} {lowest.score:.2f}; "
        print(f"{args.output}: {what}{len(seg.phones)} phones over {seg.duration:.2f} s", file=sys.stderr)
    return 0
