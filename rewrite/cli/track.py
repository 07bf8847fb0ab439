"""``rewrite track VIDEO -o track.npz|track.json [--preview overlay.mp4] [--mouths mouths.npy]``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rewrite.cli.common import CliContext, progress_bar
from rewrite.errors import UserError


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "track", help="face track of footage: landmarks, head pose, lip shape per frame",
        description="Face track of footage: face mesh landmarks, the head-pose transform to the reference "
                    "face and the lip shape (width, height, inner height, teeth) of every frame; frames "
                    "without a usable face are flagged with the reason.")
    parser.add_argument("video", type=Path, help="the footage")
    parser.add_argument("-o", "--output", required=True, type=Path,
                        help="where to write the track: .npz (compact, complete) or .json")
    parser.add_argument("--preview", type=Path, metavar="OVERLAY.mp4",
                        help="also write a video of the landmarks, normalised mouth and lip curves")
    parser.add_argument("--mouths", type=Path, metavar="MOUTHS.npy",
                        help="also write the pose-normalised mouth images (N, H, W, 3) uint8")
    parser.add_argument("--person", default="auto",
                        help="whose face to follow when several are visible: auto (largest, most central), "
                             "largest, center, or an index counted from the left (0, 1, ...)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace, ctx: CliContext) -> int:
    from rewrite.face.track import parse_person, track_video

    if args.output.suffix.lower() not in (".npz", ".json"):
        raise UserError(f"-o {args.output}: the track is written as .npz or .json; choose one of these suffixes")
    if args.preview is not None and args.preview.suffix.lower() != ".mp4":
        raise UserError(f"--preview {args.preview}: the preview is an .mp4 video; give a name ending in .mp4")
    if args.mouths is not None and args.mouths.suffix.lower() != ".npy":
        raise UserError(f"--mouths {args.mouths}: mouth images are written as .npy; give a name ending in .npy")
    person = parse_person(args.person)
    with progress_bar(ctx) as progress:
        track = track_video(args.video, mouth_images=args.mouths, person=person, progress=progress)
        track.save(args.output)
        if args.preview is not None:
            from rewrite.face.preview import render_preview

            render_preview(args.video, track, args.preview, progress=progress)
    if not ctx.quiet:
        counts = ", ".join(f"{name.lower().replace('_', ' ')} {count}" for name, count in track.summary().items())
        print(f"{args.output}: {len(track)} frames ({counts})", file=sys.stderr)
    return 0
