"""Media I/O throughput: our VideoReader / VideoWriter against the bundled ffmpeg CLI doing the same work.

Inputs are real GRID footage (``REWRITE_GRID_DIR``, see ``bench/grid_split.py``): 40 clips joined
into one 360x288 file (stream copy, 3000 frames), and the first 20 s of it upscaled to 1280x720.

Decode: frames/s of ``VideoReader`` (BGR ndarrays in Python) against ``ffmpeg -f rawvideo -pix_fmt
bgr24`` read from a pipe into ndarrays (the same work) and ``ffmpeg -f null`` (decode only, no
conversion or transfer: an upper bound). Encode: ``VideoWriter`` against ffmpeg encoding the same
BGR frames with the same x264 preset and CRF, fed through a pipe from Python (the same work) and
read from a raw file (no Python at all). Runs are interleaved and repeated; the table gives the
median frames/s, the median of the per-repeat ratios, and CPU ms per frame (user+system of this
process and its children, less sensitive to a busy machine than wall time).

Also prints, for the writer's default settings, how x264 presets trade speed for size and quality
(PSNR of the decoded output against the frames written).

Usage: ``python -m bench.media [--repeats 3] [--preset veryfast] [--crf 18] [--json PATH]``
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from bench.common import FFMPEG, add_json_option, cpu_seconds, ffmpeg, save
from bench.grid_split import GRID_DIR, all_ids
from rewrite.media import VideoReader, VideoWriter, probe

CLIPS = 40
SECONDS_720P = 20
DISTINCT_ENCODE_FRAMES = 100  # frames held in memory and cycled through for the encode runs


def make_inputs(work: Path) -> dict[str, Path]:
    """A 360x288 file of real GRID footage and its 1280x720 upscale."""
    clips = [GRID_DIR / "video" / f"{clip}.mp4" for clip in all_ids()[:CLIPS]]
    if len(clips) < CLIPS:
        sys.exit(f"need {CLIPS} GRID clips in {GRID_DIR}/video (set REWRITE_GRID_DIR)")
    listing = work / "clips.txt"
    listing.write_text("".join(f"file '{clip}'\n" for clip in clips))
    small, large = work / "grid_360x288.mp4", work / "grid_1280x720.mp4"
    ffmpeg("-f", "concat", "-safe", "0", "-i", listing, "-an", "-c", "copy", small)
    ffmpeg("-i", small, "-t", str(SECONDS_720P), "-vf", "scale=1280:720:flags=bicubic,setsar=1",
           "-c:v", "libx264", "-preset", "veryfast", "-crf", "18", large)
    return {"360x288": small, "1280x720": large}


def timed(work: Callable[[], int]) -> tuple[float, float]:
    """Run ``work`` (returns the number of frames); frames/s on the wall clock and CPU ms per frame."""
    cpu, wall = cpu_seconds(), time.perf_counter()
    frames = work()
    wall, cpu = time.perf_counter() - wall, cpu_seconds() - cpu
    return frames / wall, 1000 * cpu / frames


# --- decode ---------------------------------------------------------------------------------------

def decode_ours(path: Path) -> int:
    frames = 0
    with VideoReader(path) as reader:
        for _ in reader:
            frames += 1
    return frames


def decode_ffmpeg_pipe(path: Path) -> int:
    video = probe(path).video
    size = video.width * video.height * 3
    process = subprocess.Popen([FFMPEG, "-loglevel", "error", "-i", str(path), "-an", "-f", "rawvideo",
                                "-pix_fmt", "bgr24", "-"], stdout=subprocess.PIPE, bufsize=size)
    frames = 0
    while len(data := process.stdout.read(size)) == size:
        np.frombuffer(data, np.uint8).reshape(video.height, video.width, 3)
        frames += 1
    if process.wait() != 0:
        raise RuntimeError("ffmpeg decode failed")
    return frames


def decode_ffmpeg_null(path: Path) -> int:
    ffmpeg("-i", path, "-an", "-f", "null", "-")
    return probe(path).video.frame_count


# --- encode ---------------------------------------------------------------------------------------

def distinct_frames(path: Path) -> list[np.ndarray]:
    with VideoReader(path) as reader:
        return [frame for _, frame in zip(range(DISTINCT_ENCODE_FRAMES), reader)]


def encode_ours(frames: list[np.ndarray], count: int, out: Path, preset: str, crf: int) -> int:
    height, width = frames[0].shape[:2]
    with VideoWriter(out, 25, width, height, preset=preset, crf=crf) as writer:
        for index in range(count):
            writer.write(frames[index % len(frames)])
    return count


def _x264_args(width: int, height: int, preset: str, crf: int, out: Path) -> list[str]:
    return ["-f", "rawvideo", "-pix_fmt", "bgr24", "-s", f"{width}x{height}", "-r", "25", "-i", "-",
            "-c:v", "libx264", "-preset", preset, "-crf", str(crf), "-pix_fmt", "yuv420p",
            "-movflags", "+faststart", str(out)]


def encode_ffmpeg_pipe(frames: list[np.ndarray], count: int, out: Path, preset: str, crf: int) -> int:
    height, width = frames[0].shape[:2]
    process = subprocess.Popen([FFMPEG, "-hide_banner", "-loglevel", "error", "-y",
                                *_x264_args(width, height, preset, crf, out)], stdin=subprocess.PIPE)
    for index in range(count):
        process.stdin.write(memoryview(frames[index % len(frames)]).cast("B"))
    process.stdin.close()
    if process.wait() != 0:
        raise RuntimeError("ffmpeg encode failed")
    return count


def encode_ffmpeg_file(raw: Path, shape: tuple[int, int], count: int, out: Path, preset: str, crf: int) -> int:
    height, width = shape
    args = _x264_args(width, height, preset, crf, out)
    args[args.index("-i") + 1] = str(raw)
    ffmpeg("-stream_loop", "-1", *args[:-1], "-frames:v", str(count), out)
    return count


# --- reporting ------------------------------------------------------------------------------------

def compare(label: str, contenders: dict[str, Callable[[], int]], repeats: int) -> list[dict]:
    """Run the contenders interleaved ``repeats`` times; print markdown table rows (the first is ours)
    and return them."""
    runs: dict[str, list[tuple[float, float]]] = {name: [] for name in contenders}
    for _ in range(repeats):
        for name, work in contenders.items():
            runs[name].append(timed(work))
    ours = next(iter(contenders))
    rows = []
    for name, results in runs.items():
        row = {"size": label, "contender": name, "fps": round(statistics.median(r[0] for r in results), 1),
               "ours_over_it": round(statistics.median(o[0] / r[0] for o, r in zip(runs[ours], results)), 3),
               "cpu_ms_per_frame": round(statistics.median(r[1] for r in results), 3)}
        print(f"| {label} | {name} | {row['fps']:.0f} | {row['ours_over_it']:.2f} | {row['cpu_ms_per_frame']:.2f} |",
              flush=True)
        rows.append(row)
    return rows


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float32) - b.astype(np.float32)) ** 2)
    return float(10 * np.log10(255.0**2 / max(mse, 1e-10)))


def preset_table(frames: list[np.ndarray], out: Path, crf: int) -> list[dict]:
    """Encode ``frames`` with each x264 preset; print and return speed, bit rate and PSNR."""
    rows = []
    for preset in ("ultrafast", "superfast", "veryfast", "faster", "medium"):
        fps, cpu = timed(lambda: encode_ours(frames, len(frames), out, preset, crf))
        with VideoReader(out) as reader:
            quality = statistics.mean(psnr(a, b) for a, b in zip(frames, reader))
        kbps = out.stat().st_size * 8 / (len(frames) / 25) / 1000
        height, width = frames[0].shape[:2]
        print(f"| {width}x{height} | {preset} | {crf} | {fps:.0f} | {cpu:.2f} | {kbps:.0f} | {quality:.1f} |", flush=True)
        rows.append({"size": f"{width}x{height}", "preset": preset, "crf": crf, "fps": round(fps, 1),
                     "cpu_ms_per_frame": round(cpu, 3), "kbit_s": round(kbps), "psnr_db": round(quality, 2)})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--preset", default="veryfast", help="x264 preset for the encode comparison")
    parser.add_argument("--crf", type=int, default=18)
    add_json_option(parser)
    args = parser.parse_args()
    figures: dict[str, list[dict]] = {"decode": [], "encode": [], "presets": []}
    with tempfile.TemporaryDirectory(prefix="bench_media_") as tmp:
        work = Path(tmp)
        inputs = make_inputs(work)
        header = "| size | contender | frames/s | ours / it | CPU ms/frame |\n|---|---|---|---|---|"
        print("## decode\n" + header)
        for size, path in inputs.items():
            figures["decode"] += compare(size, {
                "VideoReader (BGR ndarray)": lambda p=path: decode_ours(p),
                "ffmpeg -> bgr24 pipe -> ndarray": lambda p=path: decode_ffmpeg_pipe(p),
                "ffmpeg -f null (decode only)": lambda p=path: decode_ffmpeg_null(p),
            }, args.repeats)
        print(f"## encode (libx264 -preset {args.preset} -crf {args.crf}, yuv420p, faststart)\n" + header)
        for size, path in inputs.items():
            frames = distinct_frames(path)
            count = probe(path).video.frame_count
            raw = work / f"frames_{size}.bgr"
            raw.write_bytes(b"".join(frame.tobytes() for frame in frames))
            out = work / f"out_{size}.mp4"
            figures["encode"] += compare(size, {
                "VideoWriter (BGR ndarray)": lambda f=frames, n=count: encode_ours(f, n, out, args.preset, args.crf),
                "ffmpeg <- bgr24 pipe <- ndarray": lambda f=frames, n=count: encode_ffmpeg_pipe(
                    f, n, out, args.preset, args.crf),
                "ffmpeg <- raw file (no Python)": lambda r=raw, s=frames[0].shape[:2], n=count: encode_ffmpeg_file(
                    r, s, n, out, args.preset, args.crf),
            }, args.repeats)
            raw.unlink()
        print("## x264 presets (VideoWriter, 100 distinct frames)\n"
              "| size | preset | crf | frames/s | CPU ms/frame | kbit/s | PSNR dB |\n|---|---|---|---|---|---|---|")
        for size, path in inputs.items():
            figures["presets"] += preset_table(distinct_frames(path), work / "preset.mp4", args.crf)
    save("media", figures, args.json)


if __name__ == "__main__":
    main()
