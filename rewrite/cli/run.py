"""``rewrite run --video VIDEO [--video VIDEO ...] --audio AUDIO -o OUT.mp4``: the one-shot path.

Builds the subject of the footage (cached by content hash, so a second run on the same footage
only dubs) and dubs the audio with it. With neither ``--video`` nor ``--audio`` it runs the
bundled sample: the sample's ``subject`` clips as footage and its ``held_out`` clips, one after the
other, as the new audio (the README's demo).
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

from rewrite.cli.common import CliContext, existing_file, progress_bar
from rewrite.cli.dub import _alpha
from rewrite.errors import UserError

DEBUG_KINDS = ("side_by_side", "mask_overlay", "contact_sheet")  # rewrite.composite.DEBUG_KINDS, without importing it


def register(sub: argparse._SubParsersAction) -> None:
    parser = sub.add_parser(
        "run", help="one shot: build the subject (cached) and dub it; no inputs = the bundled sample",
        description="One shot: build the subject of the footage (cached by content, so repeated runs only dub) "
                    "and make it mouth the new audio. With no --video and no --audio, runs the bundled sample.")
    parser.add_argument("--video", type=existing_file, action="append", default=[], metavar="VIDEO",
                        help="footage of the person talking (repeat for several videos)")
    parser.add_argument("--audio", type=existing_file, metavar="AUDIO", help="the new audio (any file with sound)")
    parser.add_argument("--video-transcript", type=existing_file, action="append", default=[], metavar="FILE",
                        help="plain-text transcript of each --video, in the same order (all or none)")
    parser.add_argument("--audio-transcript", type=existing_file, metavar="FILE",
                        help="plain-text transcript of the audio (forced alignment; without it phones are recognised)")
    parser.add_argument("-o", "--output", type=Path, required=True, metavar="OUT.mp4")
    parser.add_argument("--background", type=existing_file, metavar="VIDEO",
                        help="stitch the mouth into this video instead of a stretch chosen from the footage")
    parser.add_argument("--debug-output", action="append", default=[], choices=DEBUG_KINDS, metavar="KIND",
                        help=f"also write a debug view beside the output: {', '.join(DEBUG_KINDS)} (repeatable)")
    parser.add_argument("--alpha", type=_alpha, metavar="A",
                        help="weight of D_p against D_s in [0, 1] (default: measured)")
    parser.add_argument("--cache-dir", type=Path, metavar="DIR",
                        help="where built subjects are cached (default: $REWRITE_CACHE_DIR or ~/.cache/video-rewrite)")
    parser.set_defaults(func=_run)


def read_transcript(path: Path) -> str:
    """The text of a transcript file, or a clear error if it is not UTF-8 text."""
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise UserError(f"{path}: not UTF-8 text; save the transcript as plain UTF-8 text") from None


def sample_inputs(work_dir: Path) -> tuple[list[Path], list[str], Path, str]:
    """The bundled sample as ``run`` inputs: footage + transcripts, and the held-out clips' audio.

    The held-out clips' audio is joined into one WAV in ``work_dir`` (their transcripts likewise),
    so the demo says several sentences the subject never said.
    """
    import soundfile

    from rewrite.media import load_audio
    from rewrite.resources import sample_dir

    root = sample_dir() / "grid_s1"
    with (root / "manifest.tsv").open(encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle, delimiter="\t"))
    subject = [r["id"] for r in rows if r["role"] == "subject"]
    held_out = [r["id"] for r in rows if r["role"] == "held_out"]
    videos = [root / "video" / f"{i}.mp4" for i in subject]
    transcripts = [read_transcript(root / "transcripts" / f"{i}.txt") for i in subject]
    rate = 44100  # the clips' own rate: the demo should sound as good as the footage
    audio = np.concatenate([load_audio(root / "video" / f"{i}.mp4", sr=rate) for i in held_out])
    work_dir.mkdir(parents=True, exist_ok=True)
    audio_path = work_dir / "sample-held-out.wav"
    soundfile.write(audio_path, audio, rate, subtype="PCM_16")
    text = " ".join(read_transcript(root / "transcripts" / f"{i}.txt").strip() for i in held_out)
    return videos, transcripts, audio_path, text


def _run(args: argparse.Namespace, ctx: CliContext) -> int:
    from rewrite.pipeline import default_cache_dir, run

    if args.output.suffix.lower() not in (".mp4", ".m4v", ".mov"):
        raise UserError(f"{args.output}: the output must be an .mp4 file")
    cache_dir = args.cache_dir if args.cache_dir is not None else default_cache_dir()
    if not args.video and args.audio is None:
        if args.video_transcript or args.audio_transcript:
            raise UserError("transcripts were given without --video/--audio; give the footage and the audio too")
        videos, transcripts, audio, audio_text = sample_inputs(cache_dir.parent / "sample")
        if not ctx.quiet:
            print(f"rewrite run: the bundled sample: {len(videos)} footage clips, new audio from held-out clips "
                  f"({audio_text!r})", file=sys.stderr)
    elif not args.video or args.audio is None:
        raise UserError("give both --video (the footage) and --audio (the new speech), "
                        "or neither to run the bundled sample")
    else:
        videos, audio = args.video, args.audio
        if args.video_transcript and len(args.video_transcript) != len(args.video):
            raise UserError(f"{len(args.video_transcript)} --video-transcript for {len(args.video)} --video; "
                            "give one transcript per video, in the same order, or none")
        transcripts = [read_transcript(p) for p in args.video_transcript] or None
        audio_text = read_transcript(args.audio_transcript) if args.audio_transcript else None
    with progress_bar(ctx) as progress:
        result = run(videos, audio, args.output, video_transcripts=transcripts, audio_transcript=audio_text,
                     cache_dir=cache_dir, progress=progress, alpha=args.alpha, background=args.background,
                     debug=tuple(args.debug_output))
    if not ctx.quiet:
        for name, path in result.artifacts.items():
            print(f"  {name}: {path}", file=sys.stderr)
        print(f"rewrite run: wrote {result.video}", file=sys.stderr)
    print(result.video)
    return 0
