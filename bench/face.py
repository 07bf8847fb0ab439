"""Face analysis measurements: tracking throughput, and jitter / lag of the smoothing.

``throughput``: tracking speed side by side with plain FFmpeg decoding of the same files.
Builds two test videos from GRID clips of the training split (``bench/grid_split.py``): the clips
as they are (360x288) and scaled to 1280x720 (the face then spans ~470 pixels, like HD footage of
a presenter), each ``--clips`` clips long. Then, in one run, alternating the contenders so the
shared machine's load hits them alike:

- ``ffmpeg``: the bundled ffmpeg binary decoding to raw BGR24 into /dev/null;
- ``track``: :func:`rewrite.face.track_video` (decode + detection, mesh, smoothing, M, lip shape);
- ``track+mouths``: the same writing the mouth images (what the subject build runs).

Prints frames/s and the ratio to ffmpeg. Goals: track >= 150 fps at 360x288, >= 60 fps at 1280x720.

``smoothing``: on GRID training clips, for no smoothing, the causal one-euro filter and the
default zero-phase one (and the head's setting used for the lips too), the landmark jitter on a
still head (the leading silence), the lag of the inner lip height behind the unsmoothed one
(cross-correlation peak), how shut /P B M/ closures stay (minimum inner height around the onset
of words starting with a closure, from the corpus alignments) and how open wide vowels stay
(maximum inner height within words such as "again", "now").

    python -m bench.face throughput [--clips 8] [--repeats 3] [--json PATH]   # bench/results/face-throughput.json
    python -m bench.face smoothing [--clips 60] [--json PATH]                 # bench/results/face-smoothing.json
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from bench.common import add_json_option, cpu_seconds, ffmpeg, save
from bench.grid_split import GRID_DIR, train_ids
from rewrite.face import reference, smooth, track_video
from rewrite.face.track import eye_distance, finish, follow
from rewrite.media import VideoReader, VideoWriter
from tools.corpus import read_grid_align

SIZES = ((360, 288), (1280, 720))


def make_video(ids: list[str], size: tuple[int, int], out: Path) -> int:
    """Concatenate GRID clips, scaled to ``size`` (letterboxed), into one mp4; returns frames."""
    frames = 0
    writer = VideoWriter(out, 25, *size)
    for clip in ids:
        with VideoReader(GRID_DIR / "video" / f"{clip}.mp4") as reader:
            for frame in reader:
                h, w = frame.shape[:2]
                scale = min(size[0] / w, size[1] / h)
                scaled = cv2.resize(frame, (round(w * scale), round(h * scale)), interpolation=cv2.INTER_LINEAR)
                canvas = np.zeros((size[1], size[0], 3), np.uint8)
                y0, x0 = (size[1] - scaled.shape[0]) // 2, (size[0] - scaled.shape[1]) // 2
                canvas[y0:y0 + scaled.shape[0], x0:x0 + scaled.shape[1]] = scaled
                writer.write(canvas)
                frames += 1
    writer.close()
    return frames


def ffmpeg_decode(path: Path) -> None:
    ffmpeg("-i", path, "-f", "rawvideo", "-pix_fmt", "bgr24", "/dev/null")


def throughput(clips: int, repeats: int) -> list[dict]:
    """Print and return frames/s (wall and per CPU second) of each contender and size."""
    ids = train_ids()[:clips]
    with tempfile.TemporaryDirectory() as tmp:
        tmp_dir = Path(tmp)
        videos = {}
        for size in SIZES:
            path = tmp_dir / f"grid_{size[0]}x{size[1]}.mp4"
            videos[size] = (path, make_video(ids, size, path))
        contenders = {
            "ffmpeg": lambda p: ffmpeg_decode(p),
            "track": lambda p: track_video(p),
            "track+mouths": lambda p: track_video(p, mouth_images=tmp_dir / "mouths.npy"),
        }
        track_video(videos[SIZES[0]][0])  # warm-up: load models, page in libraries
        best: dict[tuple[tuple[int, int], str], float] = {}
        cpu: dict[tuple[tuple[int, int], str], float] = {}
        for _ in range(repeats):
            for size, (path, _) in videos.items():
                for name, run in contenders.items():
                    cpu_start = cpu_seconds()
                    start = time.perf_counter()
                    run(path)
                    elapsed = time.perf_counter() - start
                    key = (size, name)
                    best[key] = min(best.get(key, float("inf")), elapsed)
                    cpu[key] = min(cpu.get(key, float("inf")), cpu_seconds() - cpu_start)
        print(f"{clips} GRID clips per video, best of {repeats} rounds")
        print("frames/s: wall clock; per CPU s: frames per second of CPU time used (all threads, less "
              "sensitive to other load)")
        print(f"{'size':>10} {'contender':>14} {'frames/s':>10} {'x ffmpeg':>9} {'per CPU s':>10} {'x ffmpeg':>9}")
        rows = []
        for size, (path, frames) in videos.items():
            decode_fps = frames / best[(size, "ffmpeg")]
            decode_cpu = frames / cpu[(size, "ffmpeg")]
            for name in contenders:
                fps, per_cpu = frames / best[(size, name)], frames / cpu[(size, name)]
                print(f"{size[0]:>5}x{size[1]:<4} {name:>14} {fps:>10.1f} {fps / decode_fps:>9.3f} "
                      f"{per_cpu:>10.1f} {per_cpu / decode_cpu:>9.3f}")
                rows.append({"size": f"{size[0]}x{size[1]}", "contender": name, "frames": frames,
                             "fps": round(fps, 1), "fps_over_ffmpeg": round(fps / decode_fps, 3),
                             "frames_per_cpu_s": round(per_cpu, 1),
                             "per_cpu_over_ffmpeg": round(per_cpu / decode_cpu, 3)})
    return rows


CLOSURE_WORDS = {"bin", "blue", "by", "place", "please", "b", "p"}
"""GRID words starting with a lip closure /P B M/ (the letter m is 'em')."""
OPEN_WORDS = {"again", "now", "set", "lay", "at", "red", "white"}
"""GRID words with a wide-open vowel, whose peak inner lip height smoothing should keep."""


def noise(series: np.ndarray, unit: float, *, points: bool = False) -> float:
    """RMS second difference / sqrt(6) along axis 0, in units of ``unit``: the standard deviation
    of white noise, blind to slow real motion. ``points``: the last axis holds (x, y)."""
    accel = np.diff(series, n=2, axis=0)
    if points:
        accel = np.linalg.norm(accel, axis=-1)
    return float(np.sqrt((accel ** 2).mean() / 6) / unit)


def lag_ms(signal: np.ndarray, reference_signal: np.ndarray, fps: float) -> float:
    """Delay of ``signal`` behind ``reference_signal`` at the cross-correlation peak (parabolic)."""
    x, y = reference_signal - reference_signal.mean(), signal - signal.mean()
    c = [float(np.dot(np.roll(y, -shift)[3:-3], x[3:-3])) for shift in (-1, 0, 1)]
    return 1000 / fps * 0.5 * (c[0] - c[2]) / (c[0] - 2 * c[1] + c[2])


def smoothing(clips: int) -> list[dict]:
    """Print and return jitter, lag, closure and vowel-peak figures of each smoothing variant."""
    variants = {
        "none": dict(head=None, lips=None),
        "causal one-euro": dict(zero_phase=False),
        "zero-phase (default)": dict(),
        "zero-phase, lips as head": dict(lips=smooth.HEAD),
    }
    rows: dict[str, dict[str, list[float]]] = {name: {} for name in variants}
    for clip in train_ids()[:clips]:
        with VideoReader(GRID_DIR / "video" / f"{clip}.mp4") as reader:
            raw = follow(reader, reader.fps)
            fps, width, height = reader.fps, reader.width, reader.height
        words = [(round(w.start * fps), round(w.end * fps), w.label)
                 for w in read_grid_align(GRID_DIR / "align" / f"{clip}.align").words]
        tracks = {name: finish(raw, fps, width, height, **options) for name, options in variants.items()}
        unsmoothed = tracks["none"]
        if not unsmoothed.present.all():
            continue
        silence_end = words[0][0] - 3
        for name, track in tracks.items():
            row = rows[name]
            inner = track.lip[:, 2].astype(np.float64)
            if silence_end - 2 >= 8:
                still = track.landmarks[2:silence_end]
                iod = float(eye_distance(still).mean())
                head = noise(still[:, reference.STABLE_POINTS], iod, points=True)
                row.setdefault("head jitter %IOD", []).append(100 * head)
                row.setdefault("lip jitter %IOD", []).append(100 * noise(inner[2:silence_end], 1.0))
            row.setdefault("lip lag ms", []).append(lag_ms(inner, unsmoothed.lip[:, 2].astype(np.float64), fps))
            for first, end, word in words:
                if word in CLOSURE_WORDS:
                    window = slice(max(0, first - 3), first + 3)
                    row.setdefault("closure inner %IOD", []).append(100 * float(inner[window].min()))
                if word in OPEN_WORDS and end > first:
                    row.setdefault("vowel peak %IOD", []).append(100 * float(inner[first:end].max()))
    print(f"{clips} GRID training clips; medians (lag: mean) over clips / closures")
    columns = ["head jitter %IOD", "lip jitter %IOD", "lip lag ms", "closure inner %IOD", "vowel peak %IOD"]
    print(f"{'smoothing':>26} " + " ".join(f"{c:>19}" for c in columns))
    table = []
    for name, row in rows.items():
        values = [float(np.mean(row[c]) if c == "lip lag ms" else np.median(row[c])) for c in columns]
        print(f"{name:>26} " + " ".join(f"{v:>19.3f}" for v in values))
        table.append({"smoothing": name, **{c: round(v, 4) for c, v in zip(columns, values)}})
    return table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="what", required=True)
    speed = sub.add_parser("throughput", help="frames/s of tracking beside ffmpeg decoding")
    speed.add_argument("--clips", type=int, default=8, help="GRID clips per test video (75 frames each)")
    speed.add_argument("--repeats", type=int, default=3, help="timed rounds; the best of each is reported")
    smoothness = sub.add_parser("smoothing", help="jitter and lag of the landmark smoothing")
    smoothness.add_argument("--clips", type=int, default=60, help="GRID training clips to measure on")
    for command in (speed, smoothness):
        add_json_option(command)
    args = parser.parse_args()
    if args.what == "throughput":
        save("face-throughput", throughput(args.clips, args.repeats), args.json)
    else:
        save("face-smoothing", smoothing(args.clips), args.json)


if __name__ == "__main__":
    main()
