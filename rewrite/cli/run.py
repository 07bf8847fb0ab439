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
import tempfile
from pathlib import Path

from rewrite.cli.common import CliContext, existing_file, progress_bar, read_text
from rewrite.cli.dub import add_alignment_option, add_render_options, check_render_outputs, print_warnings
from rewrite.errors import UserError
from rewrite.outputs import writable_dir


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``rewrite run`` to the subcommands."""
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
    parser.add_argument("--video-alignment", type=existing_file, action="append", default=[], metavar="FILE",
                        help="phone alignment (TextGrid/JSON) of each --video, in the same order (all or none), "
                             "used instead of aligning the footage")
    add_alignment_option(parser, "--alignment")
    add_render_options(parser)
    parser.add_argument("--cache-dir", type=Path, metavar="DIR",
                        help="where built subjects are cached (default: $REWRITE_CACHE_DIR or "
                             "~/.cache/video-rewrite/subjects)")
    parser.set_defaults(func=_run)


def sample_inputs(work_dir: Path) -> tuple[list[Path], list[str], Path, str]:
    """The bundled sample as ``run`` inputs: footage + transcripts, and the held-out clips' audio.

    The held-out clips' audio is joined into one WAV in ``work_dir`` (their transcripts likewise),
    so the demo says several sentences the subject never said.
    """
    import numpy as np
    import soundfile

    from rewrite.media import load_audio
    from rewrite.resources import sample_dir

    root = sample_dir() / "grid_s1"
    with (root / "manifest.tsv").open(encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle, delimiter="\t"))
    subject = [r["id"] for r in rows if r["role"] == "subject"]
    held_out = [r["id"] for r in rows if r["role"] == "held_out"]
    videos = [root / "video" / f"{i}.mp4" for i in subject]
    transcripts = [read_text(root / "transcripts" / f"{i}.txt") for i in subject]
    rate = 44100  # the clips' own rate: the demo should sound as good as the footage
    audio = np.concatenate([load_audio(root / "video" / f"{i}.mp4", sr=rate) for i in held_out])
    work_dir.mkdir(parents=True, exist_ok=True)
    audio_path = work_dir / "sample-held-out.wav"
    soundfile.write(audio_path, audio, rate, subtype="PCM_16")
    text = " ".join(read_text(root / "transcripts" / f"{i}.txt").strip() for i in held_out)
    return videos, transcripts, audio_path, text


def _run(args: argparse.Namespace, ctx: CliContext) -> int:
    from rewrite.pipeline import default_cache_dir

    inputs = [*args.video, args.audio, *args.video_transcript, args.audio_transcript, *args.video_alignment,
              args.alignment, args.background]
    check_render_outputs(args, inputs)
    cache_dir = writable_dir(args.cache_dir if args.cache_dir is not None else default_cache_dir(),
                             what="--cache-dir")
    if not args.video and args.audio is None:
        if args.video_transcript or args.audio_transcript or args.video_alignment or args.alignment:
            raise UserError("transcripts or alignments were given without --video/--audio; give the footage and the audio too")
        with tempfile.TemporaryDirectory(prefix="rewrite-sample-") as work:
            videos, transcripts, audio, audio_text = sample_inputs(Path(work))
            if not ctx.quiet:
                print(f"rewrite run: the bundled sample: {len(videos)} footage clips, new audio from held-out "
                      f"clips ({audio_text!r})", file=sys.stderr)
            return _dub_footage(args, ctx, cache_dir, videos, transcripts, audio, audio_text)
    if not args.video or args.audio is None:
        raise UserError("give both --video (the footage) and --audio (the new speech), "
                        "or neither to run the bundled sample")
    if args.video_transcript and len(args.video_transcript) != len(args.video):
        raise UserError(f"{len(args.video_transcript)} --video-transcript for {len(args.video)} --video; "
                        "give one transcript per video, in the same order, or none")
    if args.video_alignment and len(args.video_alignment) != len(args.video):
        raise UserError(f"{len(args.video_alignment)} --video-alignment for {len(args.video)} --video; "
                        "give one alignment per video, in the same order, or none")
    transcripts = [read_text(p) for p in args.video_transcript] or None
    audio_text = read_text(args.audio_transcript) if args.audio_transcript else None
    return _dub_footage(args, ctx, cache_dir, args.video, transcripts, args.audio, audio_text)


def _dub_footage(args: argparse.Namespace, ctx: CliContext, cache_dir: Path, videos: list[Path],
                 transcripts: list[str] | None, audio: Path, audio_text: str | None) -> int:
    from rewrite.pipeline import run

    with progress_bar(ctx) as progress:
        result = run(videos, audio, args.output, video_transcripts=transcripts, audio_transcript=audio_text,
                     video_alignments=args.video_alignment or None, audio_alignment=args.alignment, cache_dir=cache_dir, progress=progress, alpha=args.alpha, background=args.background,
                     debug=tuple(args.debug_output))
    print_warnings("run", result)
    if not ctx.quiet:
        for name, path in result.artifacts.items():
            print(f"  {name}: {path}", file=sys.stderr)
        print(f"rewrite run: wrote {result.video}", file=sys.stderr)
    print(result.video)
    return 0
