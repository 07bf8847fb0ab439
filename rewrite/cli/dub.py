"""``rewrite dub SUBJECT_DIR AUDIO [--transcript FILE] -o OUT.mp4 [--report REPORT.json] [--alpha A]``."""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from rewrite.cli.common import CliContext, existing_file, progress_bar
from rewrite.errors import UserError


def _alpha(value: str) -> float:
    try:
        alpha = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{value!r} is not a number; give alpha between 0 and 1") from None
    if not 0.0 <= alpha <= 1.0:
        raise argparse.ArgumentTypeError(f"alpha {alpha} is outside [0, 1]")
    return alpha


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "dub", help="make a built subject mouth new audio",
        description="Make a built subject mouth new audio: phonemes of the audio, the best triphone clips of the "
                    "subject (alpha * D_p + (1 - alpha) * D_s), stretched onto the new timing and rendered.")
    parser.add_argument("subject", type=Path, metavar="SUBJECT_DIR", help="made by 'rewrite subject build'")
    parser.add_argument("audio", metavar="AUDIO", help="the new audio (any file with sound)")
    parser.add_argument("--transcript", metavar="FILE",
                        help="plain-text transcript of the audio (forced alignment; without it phones are recognised)")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="OUT.mp4")
    parser.add_argument("--report", type=Path, metavar="REPORT.json",
                        help="write the selection report: each target triphone, its clip, D_p, D_s, fallback")
    parser.add_argument("--alpha", type=_alpha, metavar="A", help="weight of D_p against D_s in [0, 1] (default: measured)")
    parser.set_defaults(func=_dub)


def _dub(args: argparse.Namespace, ctx: CliContext) -> int:
    from rewrite.pipeline import dub

    audio = existing_file(args.audio)  # checked here, so a bad path is a one-line error
    transcript = None
    if args.transcript is not None:
        path = existing_file(args.transcript)
        try:
            transcript = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            raise UserError(f"{path}: not UTF-8 text; save the transcript as plain UTF-8 text") from None
    with progress_bar(ctx) as progress:
        result = dub(args.subject, audio, args.output, transcript=transcript, alpha=args.alpha, progress=progress)
    if args.report is not None:
        args.report.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(result.artifacts["selection.json"], args.report)
    if not ctx.quiet and result.selection is not None:
        fallbacks = int(result.selection.fallback.sum())
        print(f"{len(result.selection)} triphones, {fallbacks} approximated by other clips", file=sys.stderr)
    print(result.video)
    return 0
