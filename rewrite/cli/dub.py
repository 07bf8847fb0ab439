"""``rewrite dub SUBJECT_DIR AUDIO [--transcript FILE | --alignment FILE] -o OUT.mp4 [--report REPORT.json] [--alpha A]``."""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from rewrite.cli.common import OVERWRITE_NOTE, CliContext, existing_file, number_in, progress_bar, read_text
from rewrite.outputs import atomic_output, check_output

VIDEO_SUFFIXES = (".mp4", ".m4v", ".mov")
DEBUG_KINDS = ("side_by_side", "mask_overlay", "contact_sheet")  # rewrite.composite.DEBUG_KINDS, without importing it


alpha = number_in(0, 1, "alpha")
"""argparse type of ``--alpha``: the selection weight of D_p against D_s, in [0, 1]."""


def add_render_options(parser: argparse.ArgumentParser) -> None:
    """The options ``dub`` and ``run`` share: output, alpha, background video, debug views."""
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="OUT.mp4",
                        help="the dubbed video (.mp4, .m4v or .mov); <stem>.alignment.TextGrid and "
                             f"<stem>.selection.json are written beside it; {OVERWRITE_NOTE}")
    parser.add_argument("--alpha", type=alpha, metavar="A",
                        help="weight of D_p against D_s in [0, 1] (default: measured)")
    parser.add_argument("--background", type=existing_file, metavar="VIDEO",
                        help="stitch the mouth into this video instead of a stretch chosen from the footage")
    parser.add_argument("--debug-output", action="append", default=[], choices=DEBUG_KINDS, metavar="KIND",
                        help=f"also write a debug view beside the output: {', '.join(DEBUG_KINDS)} (repeatable)")


def add_alignment_option(parser: argparse.ArgumentParser, flag: str) -> None:
    """``--alignment FILE``: the new audio's timing from another aligner, instead of aligning it."""
    parser.add_argument(flag, type=existing_file, metavar="FILE",
                        help="phone alignment of the audio (TextGrid with tiers words/phones, or JSON; ARPAbet, "
                             "TIMIT, SAMPA or IPA labels), used as it is instead of aligning; not with a transcript")


def print_warnings(command: str, result) -> None:
    """The alignment's warnings (doubtful words, transcript mismatch) from the dub's report, on stderr."""
    import json

    report = json.loads(Path(result.artifacts["selection.json"]).read_text(encoding="utf-8"))
    for warning in report.get("warnings", []):
        print(f"rewrite {command}: warning: {warning}", file=sys.stderr)


def check_render_outputs(args: argparse.Namespace, inputs: list[Path | None]) -> None:
    """Refuse, before any work, an output that cannot be written or would overwrite an input."""
    stem = args.output.with_suffix("")
    check_output(args.output, suffixes=VIDEO_SUFFIXES, what="-o", inputs=inputs)
    for side in ("alignment.TextGrid", "selection.json"):
        check_output(Path(f"{stem}.{side}"), what="-o (side file)", inputs=inputs)


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``rewrite dub`` to the subcommands."""
    parser = sub.add_parser(
        "dub", help="make a built subject mouth new audio",
        description="Make a built subject mouth new audio: phonemes of the audio, the best triphone clips of the "
                    "subject (alpha * D_p + (1 - alpha) * D_s), stretched onto the new timing and rendered.")
    parser.add_argument("subject", type=Path, metavar="SUBJECT_DIR", help="made by 'rewrite subject build'")
    parser.add_argument("audio", metavar="AUDIO", help="the new audio (any file with sound)")
    parser.add_argument("--transcript", metavar="FILE",
                        help="plain-text transcript of the audio (forced alignment; without it phones are recognised)")
    add_alignment_option(parser, "--alignment")
    add_render_options(parser)
    parser.add_argument("--report", type=Path, metavar="REPORT.json",
                        help="also copy the selection report here: each target triphone, its clip, D_p, D_s, fallback")
    parser.set_defaults(func=_dub)


def _dub(args: argparse.Namespace, ctx: CliContext) -> int:
    from rewrite.pipeline import dub

    audio = existing_file(args.audio)  # checked here, so a bad path is a one-line error
    transcript_path = existing_file(args.transcript) if args.transcript is not None else None
    inputs = [audio, transcript_path, args.alignment, args.background]
    check_render_outputs(args, inputs)
    if args.report is not None:
        check_output(args.report, suffixes=(".json",), what="--report", inputs=inputs)
    transcript = read_text(transcript_path) if transcript_path is not None else None
    with progress_bar(ctx) as progress:
        result = dub(args.subject, audio, args.output, transcript=transcript, alignment=args.alignment, alpha=args.alpha,
                     background=args.background, debug=tuple(args.debug_output), progress=progress)
    if args.report is not None:
        with atomic_output(args.report) as partial:
            shutil.copyfile(result.artifacts["selection.json"], partial)
    print_warnings("dub", result)
    if not ctx.quiet and result.selection is not None:
        fallbacks = int(result.selection.fallback.sum())
        print(f"{len(result.selection)} triphones, {fallbacks} approximated by other clips", file=sys.stderr)
    print(result.video)
    return 0
