"""``rewrite subject build VIDEO [VIDEO ...] [--transcripts DIR] [--alignments DIR] -o SUBJECT_DIR [--append]``,
``rewrite subject reindex SUBJECT_DIR [--resegment]`` and ``rewrite subject report SUBJECT_DIR``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rewrite.cli.common import CliContext, existing_file, progress_bar, read_text
from rewrite.errors import UserError
from rewrite.outputs import writable_dir


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``rewrite subject build|reindex|report`` to the subcommands."""
    parser = sub.add_parser("subject", help="build and inspect subject databases (triphone clips of footage)",
                            description="Build and inspect subject databases.")
    parser.set_defaults(func=lambda args, ctx: parser.print_help() or 2)  # bare `rewrite subject`: its actions
    actions = parser.add_subparsers(title="actions", metavar="ACTION", parser_class=type(parser))
    build = actions.add_parser(
        "build", help="cut footage into a triphone-clip database",
        description="Cut footage of one person talking into a triphone-clip database (a subject directory): "
                    "segments the audio into phonemes, tracks the face, and writes the clip table and a "
                    "coverage report (report.json, report.txt).")
    build.add_argument("videos", nargs="+", metavar="VIDEO", help="footage of the subject talking")
    build.add_argument("--transcripts", type=Path, metavar="DIR",
                       help="directory of <video-stem>.txt plain-text transcripts (forced alignment where present, "
                            "free phone recognition where not)")
    build.add_argument("--alignments", type=Path, metavar="DIR",
                       help="directory of <video-stem>.TextGrid or .json phone alignments made elsewhere, used instead of "
                            "aligning those videos (before a transcript of the same video)")
    build.add_argument("-o", "--output", type=Path, required=True, metavar="SUBJECT_DIR", help="the subject directory to write")
    build.add_argument("--append", action="store_true", help="add the footage to the existing subject in SUBJECT_DIR")
    build.set_defaults(func=_build)
    again = actions.add_parser(
        "reindex", help="rebuild a subject's clip table from the files it keeps (no tracking)",
        description="Rebuild the clip table and coverage report of a subject from its stored segmentations and face "
                    "tracks (after an upgrade), or with --resegment segment its footage again with the current "
                    "acoustic models first. The face is not tracked again.")
    again.add_argument("subject", type=Path, metavar="SUBJECT_DIR")
    again.add_argument("--resegment", action="store_true", help="segment the footage copies again (stored transcripts)")
    again.set_defaults(func=_reindex)
    show = actions.add_parser("report", help="print a subject's coverage summary",
                              description="Print the coverage summary of a built subject (what report.txt holds).")
    show.add_argument("subject", type=Path, metavar="SUBJECT_DIR")
    show.set_defaults(func=_report)


def read_transcripts(directory: Path | None, videos: list[Path]) -> list[str | None]:
    """``<stem>.txt`` from ``directory`` for each video (None where there is none)."""
    if directory is None:
        return [None] * len(videos)
    if not directory.is_dir():
        raise UserError(f"{directory}: no such transcripts directory; give the directory holding <video-stem>.txt files")
    paths = [directory / f"{video.stem}.txt" for video in videos]
    return [read_text(path) if path.is_file() else None for path in paths]


def find_alignments(directory: Path | None, videos: list[Path]) -> list[Path | None]:
    """``<stem>.TextGrid`` (or ``.json``) from ``directory`` for each video (None where there is none)."""
    if directory is None:
        return [None] * len(videos)
    if not directory.is_dir():
        raise UserError(f"{directory}: no such alignments directory; give the directory holding <video-stem>.TextGrid files")
    found = {p.name.lower(): p for p in directory.iterdir()}
    return [next((found[n] for n in (f"{v.stem.lower()}.textgrid", f"{v.stem.lower()}.json") if n in found), None)
            for v in videos]


def _build(args: argparse.Namespace, ctx: CliContext) -> int:
    from rewrite.pipeline import build_subject
    from rewrite.subject.report import summary

    videos = [existing_file(v) for v in args.videos]  # checked here, so a bad path is a one-line error
    writable_dir(args.output, what="subject directory")
    transcripts = read_transcripts(args.transcripts, videos)
    alignments = find_alignments(args.alignments, videos)
    with progress_bar(ctx) as progress:
        subject = build_subject(videos, args.output, transcripts=transcripts, alignments=alignments, append=args.append,
                                progress=progress)
    if not ctx.quiet:
        print(summary(subject), file=sys.stderr)
    for warning in subject.warnings:
        print(f"rewrite: warning: {warning}", file=sys.stderr)
    print(subject.root)
    return 0


def _reindex(args: argparse.Namespace, ctx: CliContext) -> int:
    from rewrite.subject import reindex
    from rewrite.subject.report import summary

    with progress_bar(ctx) as progress:
        subject = reindex(args.subject, resegment=args.resegment, progress=progress)
    if not ctx.quiet:
        print(summary(subject), file=sys.stderr)
    print(subject.root)
    return 0


def _report(args: argparse.Namespace, ctx: CliContext) -> int:
    from rewrite.subject import Subject
    from rewrite.subject.report import summary

    print(summary(Subject.load(args.subject)))
    return 0
