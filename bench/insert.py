"""Insert mode (``rewrite dub --background EDIT --at T``): fidelity outside the windows, sync inside, cost.

Edits are made from real GRID footage: held-out clips joined with the bundled ffmpeg (sound and
picture, re-encoded once, as an editor's export would be), scaled and letterboxed for the 720p
cases. The subject is built from training clips (cached by ``rewrite.pipeline.cached_subject``).

- ``fidelity``: a 60 s edit, one 3 s line (a held-out clip's own audio, not in the edit) at 20 s.
  Frames outside the line's window: PSNR against the decoded input (min over frames); sound
  outside the window: decoded samples compared with the input's (delay compensated: both decoded
  on the file timeline); durations; and the line's mouth in sync: the output's window re-tracked,
  its inner-lip height correlated with that of the clip's real footage (``r`` of
  bench/reconstruct.py). Twice: the edit's AAC written by FFmpeg's encoder with its defaults
  (noise substitution on) and with ``-aac_pns 0`` (as most encoders at 128 kb/s and above).
- ``scale``: 1- and 10-minute edits (``--size``, default 1280x720), 5 lines each, insert run in a child process (peak
  RSS from ``getrusage``), side by side with a plain ffmpeg re-encode of the same edit at the same
  x264 settings and the sound copied (``-c:a copy``), alternating, in the same run.

    python -m bench.insert [--parts fidelity,scale] [--minutes 1,10] [--size 1280x720] [--json PATH]

Figures go to ``bench/results/insert.json`` (one part alone: ``insert-<part>.json``).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.common import FFMPEG, add_json_option, save
from bench.grid_split import GRID_DIR, held_out_ids, train_ids
from rewrite.composite.insert import INSERT_CRF
from rewrite.face import track_video
from rewrite.media import VideoReader, probe
from rewrite.media.audio import decoded_audio
from rewrite.media.writer import DEFAULT_PRESET

INNER = 2  # inner lip height in a track's lip vector (bench/reconstruct.py)


def transcripts() -> dict[str, str]:
    with (GRID_DIR / "manifest.tsv").open(encoding="utf-8") as handle:
        next(handle)
        return {row[0]: row[-1] for row in (line.rstrip("\n").split("\t") for line in handle)}


def make_edit(clips: list[str], seconds: float, out: Path, *, size: tuple[int, int] | None = None,
              pns: bool = True) -> Path:
    """Join GRID ``clips`` (repeated as needed) into ``seconds`` of edit with sound, through ffmpeg."""
    listing = out.with_suffix(".txt")
    per_clip = 3.0
    names = [clips[i % len(clips)] for i in range(int(np.ceil(seconds / per_clip)))]
    listing.write_text("".join(f"file '{GRID_DIR / 'video' / f'{c}.mp4'}'\n" for c in names), encoding="utf-8")
    scale = [] if size is None else ["-vf", f"scale={size[0]}:{size[1]}:force_original_aspect_ratio=decrease,"
                                            f"pad={size[0]}:{size[1]}:(ow-iw)/2:(oh-ih)/2"]
    subprocess.run([FFMPEG, "-loglevel", "error", "-y", "-f", "concat", "-safe", "0", "-i", str(listing), *scale,
                    "-t", str(seconds), "-c:v", "libx264", "-preset", "veryfast", "-crf", "16", "-pix_fmt", "yuv420p",
                    "-c:a", "aac", "-b:a", "128k", *([] if pns else ["-aac_pns", "0"]), str(out)], check=True)
    return out


def subject_dir(clips: int) -> Path:
    from rewrite.pipeline import cached_subject

    text = transcripts()
    ids = train_ids()[::max(1, len(train_ids()) // clips)][:clips]
    return cached_subject([GRID_DIR / "video" / f"{c}.mp4" for c in ids], [text[c] for c in ids])


def psnr_outside(edit: Path, out: Path, windows: list[tuple[float, float]]) -> tuple[float, float, int]:
    """(min PSNR of frames outside the windows, mean PSNR inside, frames compared)."""
    outside, inside, n = np.inf, [], 0
    with VideoReader(edit) as a, VideoReader(out) as b:
        for i, (x, y) in enumerate(zip(a, b)):
            mse = float(np.mean((x.astype(np.float32) - y) ** 2))
            value = 10 * np.log10(255 ** 2 / max(mse, 1e-10))
            t = i / a.fps
            if any(start - 0.5 / a.fps <= t < stop + 0.5 / a.fps for start, stop in windows):
                inside.append(value)
            else:
                outside = min(outside, value)
            n += 1
    return float(outside), float(np.mean(inside)), n


def sound_outside(edit: Path, out: Path, windows: list[tuple[float, float]]) -> dict:
    """Decoded samples of the two files compared outside the windows (both on the file timeline)."""
    def decode(path: Path) -> tuple[np.ndarray, int]:
        blocks = list(decoded_audio(path))
        return np.concatenate([b for _, b in blocks], axis=1), blocks[0][0]

    a, rate = decode(edit)
    b, _ = decode(out)
    n = min(a.shape[1], b.shape[1])
    keep = np.ones(n, bool)
    for start, stop in windows:
        keep[round(start * rate):round(stop * rate)] = False
    diff = np.abs(a[:, :n] - b[:, :n]).max(axis=0)[keep]
    differing = np.flatnonzero(diff > 0)
    return {"samples_outside": int(keep.sum()), "differing": int(len(differing)),
            "max_abs_diff": float(diff.max()) if len(diff) else 0.0,
            "first_differing_s": round(float(np.flatnonzero(keep)[differing[0]] / rate), 3) if len(differing) else None,
            "lengths": [int(a.shape[1]), int(b.shape[1])]}


def lip_sync(out: Path, start: float, frames: int | None, clip: str) -> float:
    """Correlation of the inner lip height in the output's window with that of the clip's real footage."""
    real = track_video(GRID_DIR / "video" / f"{clip}.mp4")
    dubbed = track_video(out, start=start, frames=frames)
    n = min(len(real), len(dubbed))
    ok = real.present[:n] & dubbed.present[:n]
    return float(np.corrcoef(real.lip[:n][ok, INNER], dubbed.lip[:n][ok, INNER])[0, 1])


def insert(subject: Path, edit: Path, lines: list[tuple[str, float]], out: Path) -> dict:
    """``dub_lines`` of held-out clips' own audio at the given times."""
    from rewrite.pipeline import LineRequest, dub_lines

    text = transcripts()
    requests = [LineRequest(GRID_DIR / "video" / f"{c}.mp4", at, transcript=text[c]) for c, at in lines]
    started = time.perf_counter()
    result = dub_lines(subject, edit, requests, out)
    return {"seconds": time.perf_counter() - started, **result.insert}


def fidelity(subject: Path, work: Path) -> list[dict]:
    held = held_out_ids()
    line_clip, edit_clips = held[0], held[1:21]
    rows = []
    for pns in (True, False):
        edit = make_edit(edit_clips, 60.0, work / f"edit60_pns{int(pns)}.mp4", pns=pns)
        out = work / f"out60_pns{int(pns)}.mp4"
        done = insert(subject, edit, [(line_clip, 20.0)], out)
        window = done["windows"][0]
        span = [(window["start"], window["stop"])]
        worst, inside, frames = psnr_outside(edit, out, span)
        rows.append({"edit_aac": "ffmpeg default (PNS on)" if pns else "ffmpeg -aac_pns 0", "window": span[0],
                     "frames": frames, "psnr_outside_min": round(worst, 2), "psnr_inside_mean": round(inside, 2),
                     "duration_in": round(probe(edit).duration, 4), "duration_out": round(probe(out).duration, 4),
                     "sound": done["sound"], **sound_outside(edit, out, span),
                     "lip_r": round(lip_sync(out, window["start"], window["frames"], line_clip), 3),
                     "lip_r_edit_unchanged": round(lip_sync(edit, window["start"], window["frames"], line_clip), 3)})
        print(json.dumps(rows[-1]), flush=True)
    rows.append({"plain_dub_lip_r": round(plain_dub_sync(subject, line_clip, work), 3)})
    print(json.dumps(rows[-1]), flush=True)
    return rows


def plain_dub_sync(subject: Path, clip: str, work: Path) -> float:
    """The same line dubbed without insert mode (a background chosen from the footage), re-tracked:
    the sync the subject gives, to compare the insert with."""
    from rewrite.pipeline import dub

    out = work / "plain.mp4"
    dub(subject, GRID_DIR / "video" / f"{clip}.mp4", out, transcript=transcripts()[clip])
    return lip_sync(out, 0.0, None, clip)


def child_insert(subject: Path, edit: Path, lines: list[tuple[str, float]], out: Path) -> tuple[float, float]:
    """(wall seconds, peak RSS MB) of :func:`insert` in a fresh process."""
    started = time.perf_counter()
    code = ("import resource; from bench import insert as b; "
            f"b.insert({str(subject)!r}, {str(edit)!r}, {lines!r}, {str(out)!r}); "
            "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)")
    done = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True,
                          cwd=Path(__file__).resolve().parents[1])
    return time.perf_counter() - started, int(done.stdout.split()[-1]) / 1024


def plain_reencode(edit: Path, out: Path) -> float:
    started = time.perf_counter()
    subprocess.run([FFMPEG, "-loglevel", "error", "-y", "-i", str(edit), "-c:v", "libx264", "-preset", DEFAULT_PRESET,
                    "-crf", str(INSERT_CRF), "-pix_fmt", "yuv420p", "-c:a", "copy", str(out)], check=True)
    return time.perf_counter() - started


def scale(subject: Path, work: Path, minutes: list[float], size: tuple[int, int]) -> list[dict]:
    held = held_out_ids()
    rows = []
    for length in minutes:
        seconds = 60.0 * length
        edit = make_edit(held[10:40], seconds, work / f"edit{length:g}m.mp4", size=size)
        times = [seconds * (k + 0.5) / 5 for k in range(5)]
        lines = [(held[k], round(t, 2)) for k, t in enumerate(times)]
        ours, rss = child_insert(subject, edit, lines, work / f"out{length:g}m.mp4")
        ffmpeg = plain_reencode(edit, work / f"ffmpeg{length:g}m.mp4")
        rows.append({"minutes": length, "size": f"{size[0]}x{size[1]}", "insert_s": round(ours, 1),
                     "ffmpeg_s": round(ffmpeg, 1),
                     "ratio": round(ours / ffmpeg, 2), "peak_rss_mb": round(rss, 1)})
        print(json.dumps(rows[-1]), flush=True)
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--parts", default="fidelity,scale")
    parser.add_argument("--minutes", default="1,10")
    parser.add_argument("--size", default="1280x720", help="edit size for the scale part (GRID is 360x288)")
    parser.add_argument("--subject-clips", type=int, default=40)
    parser.add_argument("--work", type=Path)
    add_json_option(parser)
    args = parser.parse_args()
    subject = subject_dir(args.subject_clips)
    with tempfile.TemporaryDirectory(prefix="bench-insert-") as tmp:
        work = args.work or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        results = {}
        if "fidelity" in args.parts:
            results["fidelity"] = fidelity(subject, work)
        if "scale" in args.parts:
            size = tuple(int(v) for v in args.size.split("x"))
            results["scale"] = scale(subject, work, [float(m) for m in args.minutes.split(",")], size)
    print(json.dumps(results, indent=1))
    save("insert" if set(results) == {"fidelity", "scale"} else "insert-" + "-".join(sorted(results)), results, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
