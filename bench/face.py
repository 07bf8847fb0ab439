"""Face tracking throughput, side by side with plain FFmpeg decoding of the same files.

Builds two test videos from GRID clips of the training split (``bench/grid_split.py``): the clips
as they are (360x288) and scaled to 1280x720 (the face then spans ~470 pixels, like HD footage of
a presenter), each ``--clips`` clips long. Then, in one run, alternating the contenders so the
shared machine's load hits them alike:

- ``ffmpeg``: the bundled ffmpeg binary decoding to raw BGR24 into /dev/null;
- ``track``: :func:`rewrite.face.track_video` (decode + detection/mesh/M/lip, pass 1 only);
- ``track+mouths``: the same writing the mouth images (what the subject build runs, two passes).

Prints frames/s and the ratio to ffmpeg. Goals: track >= 150 fps at 360x288, >= 60 fps at 1280x720.

    .venv/bin/python bench/face.py [--clips 8] [--repeats 3]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import imageio_ffmpeg
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from grid_split import GRID_DIR, train_ids  # noqa: E402

from rewrite.face import track_video  # noqa: E402
from rewrite.media import VideoReader, VideoWriter  # noqa: E402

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
    subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-i", str(path), "-f", "rawvideo",
                    "-pix_fmt", "bgr24", "-y", "/dev/null"], check=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--clips", type=int, default=8, help="GRID clips per test video (75 frames each)")
    parser.add_argument("--repeats", type=int, default=3, help="timed rounds; the best of each is reported")
    args = parser.parse_args()
    ids = train_ids()[: args.clips]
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
        for _ in range(args.repeats):
            for size, (path, _) in videos.items():
                for name, run in contenders.items():
                    start = time.perf_counter()
                    run(path)
                    elapsed = time.perf_counter() - start
                    key = (size, name)
                    best[key] = min(best.get(key, float("inf")), elapsed)
        print(f"{args.clips} GRID clips per video, best of {args.repeats} rounds, {cv2.getNumThreads()} OpenCV threads")
        print(f"{'size':>10} {'contender':>14} {'frames/s':>10} {'x ffmpeg':>9}")
        for size, (path, frames) in videos.items():
            reference = frames / best[(size, "ffmpeg")]
            for name in contenders:
                fps = frames / best[(size, name)]
                print(f"{size[0]:>5}x{size[1]:<4} {name:>14} {fps:>10.1f} {fps / reference:>9.3f}")


if __name__ == "__main__":
    main()
