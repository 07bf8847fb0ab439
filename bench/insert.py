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
- ``scale``: edits of ``--minutes`` (``--size``, default 1280x720), ``--lines`` lines each (3 s,
  spread evenly); the insert in a child process (its peak RSS from ``getrusage``) and a plain
  ffmpeg re-encode of the same edit at the same x264 settings with the sound copied
  (``-c:a copy``), ``--rounds`` times each, alternating which goes first, in the same run. Each
  run's wall time and CPU time (user + system of the process and its children, ``getrusage``:
  what a loaded machine inflates least) and the load average at its start are kept; the ratios
  are of the totals. Edits are made once per ``--work`` directory and reused.

    python -m bench.insert [--parts fidelity,scale] [--minutes 1,10] [--size 1280x720] [--lines 5]
        [--rounds 1] [--first insert|ffmpeg] [--work DIR] [--json PATH]

Figures go to ``bench/results/insert.json`` (one part alone: ``insert-<part>.json``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from functools import partial
from pathlib import Path

import numpy as np

from bench.common import FFMPEG, ROOT, add_json_option, cpu_seconds, save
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
    listing, partial = out.with_suffix(".txt"), out.with_suffix(".partial.mp4")
    per_clip = 3.0
    names = [clips[i % len(clips)] for i in range(int(np.ceil(seconds / per_clip)))]
    listing.write_text("".join(f"file '{GRID_DIR / 'video' / f'{c}.mp4'}'\n" for c in names), encoding="utf-8")
    scale = [] if size is None else ["-vf", f"scale={size[0]}:{size[1]}:force_original_aspect_ratio=decrease,"
                                            f"pad={size[0]}:{size[1]}:(ow-iw)/2:(oh-ih)/2"]
    subprocess.run([FFMPEG, "-loglevel", "error", "-y", "-f", "concat", "-safe", "0", "-i", str(listing), *scale,
                    "-t", str(seconds), "-c:v", "libx264", "-preset", "veryfast", "-crf", "16", "-pix_fmt", "yuv420p",
                    "-c:a", "aac", "-b:a", "128k", *([] if pns else ["-aac_pns", "0"]), str(partial)], check=True)
    partial.replace(out)  # only a finished edit is ever reused (``scale``)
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


def run_timed(command: list[str]) -> dict:
    """Run ``command`` to completion: wall seconds, CPU seconds (user + system of it and its children,
    from ``getrusage``) and the 1-minute load average when it started; its stdout."""
    load, wall, used = os.getloadavg()[0], time.perf_counter(), cpu_seconds()
    done = subprocess.run(command, check=True, capture_output=True, text=True, cwd=ROOT)
    return {"wall_s": round(time.perf_counter() - wall, 1), "cpu_s": round(cpu_seconds() - used, 1),
            "load": round(load, 2), "stdout": done.stdout}


def child_insert(subject: Path, edit: Path, lines: list[tuple[str, float]], out: Path) -> dict:
    """:func:`insert` in a fresh process: :func:`run_timed`'s figures and the child's peak RSS (MB)."""
    code = ("import resource; from bench import insert as b; "
            f"b.insert({str(subject)!r}, {str(edit)!r}, {lines!r}, {str(out)!r}); "
            "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)")
    run = run_timed([sys.executable, "-c", code])
    rss_kb = int(run.pop("stdout").split()[-1])
    return {**run, "peak_rss_mb": round(rss_kb / 1024, 1)}


def plain_reencode(edit: Path, out: Path) -> dict:
    """The bundled ffmpeg re-encoding ``edit`` at insert mode's x264 settings, the sound copied."""
    run = run_timed([FFMPEG, "-loglevel", "error", "-y", "-i", str(edit), "-c:v", "libx264",
                     "-preset", DEFAULT_PRESET, "-crf", str(INSERT_CRF), "-pix_fmt", "yuv420p", "-c:a", "copy",
                     str(out)])
    run.pop("stdout")
    return run


def scale(subject: Path, work: Path, minutes: list[float], size: tuple[int, int], n_lines: int,
          rounds: int, first: str = "insert") -> Iterator[dict]:
    """Per edit length, a row: ``rounds`` runs of the insert and of the plain re-encode, the first
    of each pair alternating from one pair to the next (across the lengths too), ``first`` first."""
    held = held_out_ids()
    pairs = 0
    for length in minutes:
        seconds = 60.0 * length
        edit = work / f"edit{length:g}m_{size[0]}x{size[1]}.mp4"
        if not edit.exists():  # an edit made by an earlier run with the same --work is reused
            make_edit(held[10:40], seconds, edit, size=size)
        lines = [(held[k % 10], round(seconds * (k + 0.5) / n_lines, 2)) for k in range(n_lines)]
        contenders = [("insert", partial(child_insert, subject, edit, lines, work / f"out{length:g}m.mp4")),
                      ("ffmpeg", partial(plain_reencode, edit, work / f"ffmpeg{length:g}m.mp4"))]
        if first == "ffmpeg":
            contenders.reverse()
        runs = []
        for r in range(rounds):
            for name, run in contenders[::1 if pairs % 2 == 0 else -1]:
                runs.append({"round": r + 1, "contender": name, **run(), "load_after": round(os.getloadavg()[0], 2)})
                print(json.dumps(runs[-1]), flush=True)
            pairs += 1
        total = {name: {key: sum(x[key] for x in runs if x["contender"] == name) for key in ("wall_s", "cpu_s")}
                 for name in ("insert", "ffmpeg")}
        row = {"minutes": length, "size": f"{size[0]}x{size[1]}", "lines": n_lines, "rounds": rounds,
               "insert_cpu_s": round(total["insert"]["cpu_s"] / rounds, 1),
               "ffmpeg_cpu_s": round(total["ffmpeg"]["cpu_s"] / rounds, 1),
               "ratio_cpu": round(total["insert"]["cpu_s"] / total["ffmpeg"]["cpu_s"], 2),
               "insert_wall_s": round(total["insert"]["wall_s"] / rounds, 1),
               "ffmpeg_wall_s": round(total["ffmpeg"]["wall_s"] / rounds, 1),
               "ratio_wall": round(total["insert"]["wall_s"] / total["ffmpeg"]["wall_s"], 2),
               "peak_rss_mb": max(x["peak_rss_mb"] for x in runs if x["contender"] == "insert")}
        print(json.dumps(row), flush=True)
        yield {**row, "runs": runs}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--parts", default="fidelity,scale")
    parser.add_argument("--minutes", default="1,10")
    parser.add_argument("--size", default="1280x720", help="edit size for the scale part (GRID is 360x288)")
    parser.add_argument("--lines", type=int, default=5, help="lines put into each scale edit, spread evenly")
    parser.add_argument("--rounds", type=int, default=1,
                        help="scale: runs of each contender per edit, alternating which goes first")
    parser.add_argument("--first", choices=("insert", "ffmpeg"), default="insert",
                        help="scale: the contender that goes first in the first pair")
    parser.add_argument("--subject-clips", type=int, default=40)
    parser.add_argument("--work", type=Path)
    add_json_option(parser)
    args = parser.parse_args()
    subject = subject_dir(args.subject_clips)
    with tempfile.TemporaryDirectory(prefix="bench-insert-") as tmp:
        work = args.work or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        results: dict[str, list[dict]] = {}
        parts = sorted({"fidelity", "scale"} & set(args.parts.split(",")))
        name = "insert" if len(parts) == 2 else "insert-" + "-".join(parts)
        if "fidelity" in parts:
            results["fidelity"] = fidelity(subject, work)
            save(name, results, args.json)
        if "scale" in parts:
            size = tuple(int(v) for v in args.size.split("x"))
            results["scale"] = []
            for row in scale(subject, work, [float(m) for m in args.minutes.split(",")], size, args.lines,
                             args.rounds, args.first):
                results["scale"].append(row)
                save(name, results, args.json)  # after each edit: a long run keeps what it measured
    print(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
