"""``rewrite track VIDEO -o track.npz|track.json [--preview overlay.mp4] [--mouths mouths.npy]``."""

from __future__ import annotations

import argparse
import sys
from contextlib import ExitStack
from pathlib import Path

from rewrite.cli.common import OVERWRITE_NOTE, CliContext, existing_file, progress_bar
from rewrite.cli.dub import PERSON_HELP
from rewrite.errors import UserError
from rewrite.outputs import atomic_output, check_output


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``rewrite track`` to the subcommands."""
    parser = sub.add_parser(
        "track", help="face track of footage: landmarks, head pose, lip shape per frame",
        description="Face track of footage: face mesh landmarks, the head-pose transform to the reference "
                    "face and the lip shape (width, height, inner height, teeth) of every frame; frames "
                    "without a usable face are flagged with the reason.")
    parser.add_argument("video", type=Path, help="the footage")
    parser.add_argument("-o", "--output", required=True, type=Path,
                        help=f"where to write the track: .npz (compact, complete) or .json; {OVERWRITE_NOTE}")
    parser.add_argument("--preview", type=Path, metavar="OVERLAY.mp4",
                        help="also write a video of the landmarks, normalised mouth and lip curves")
    parser.add_argument("--mouths", type=Path, metavar="MOUTHS.npy",
                        help="also write the pose-normalised mouth images (N, H, W, 3) uint8")
    parser.add_argument("--person", default="auto", metavar="WHO", help=PERSON_HELP)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace, ctx: CliContext) -> int:
    """Track the face and write the track (and the preview and mouth images when asked)."""
    from rewrite.face.track import parse_person, track_video

    existing_file(str(args.video))
    outputs = [check_output(args.output, suffixes=(".npz", ".json"), what="-o", inputs=[args.video])]
    if args.preview is not None:
        outputs.append(check_output(args.preview, suffixes=(".mp4",), what="--preview", inputs=[args.video]))
    if args.mouths is not None:
        outputs.append(check_output(args.mouths, suffixes=(".npy",), what="--mouths", inputs=[args.video]))
    if len({path.resolve() for path in outputs}) < len(outputs):
        raise UserError("-o, --preview and --mouths name the same file; give each its own name")
    person = parse_person(args.person)
    with progress_bar(ctx) as progress, ExitStack() as stack:
        mouths = stack.enter_context(atomic_output(args.mouths)) if args.mouths is not None else None
        track = track_video(args.video, mouth_images=mouths, person=person, progress=progress)
        if args.preview is not None:
            from rewrite.face.preview import render_preview

            render_preview(args.video, track, args.preview, progress=progress)
        with atomic_output(args.output) as partial:
            track.save(partial)
    if not ctx.quiet:
        counts = ", ".join(f"{name.lower().replace('_', ' ')} {count}" for name, count in track.summary().items())
        print(f"{args.output}: {len(track)} frames ({counts})", file=sys.stderr)
    return 0
