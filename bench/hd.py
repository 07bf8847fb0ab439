"""Mouth sharpness, subject size and build/dub speed on HD footage: a baseline tree against this one.

GRID has no HD footage and none is bundled, so the HD material is made here, and what it can show
is limited (docs/BENCHMARKS.md says how): ``--clips`` held-out GRID clips of speaker s1 joined
(their audio too) and upscaled with Lanczos to 1280x720 and 1920x1080 (full frame height,
pillarboxed: the face is 2.5x / 3.75x GRID's, inter-ocular ~120 / ~175 px), plus fine grain
(Gaussian noise of ``--grain`` grey levels, blurred with a 0.6 px Gaussian, fresh every frame,
luminance only): natural-looking pixel-scale detail that every resampling softens, which the
upscaled GRID frames alone would not have. The 360x288 row uses the clips as they are.

Per size and per code tree (``--baseline DIR``, e.g. a checkout of the main branch, then this
tree), in one run, each a separate process as a user runs it:

1. ``rewrite subject build FOOTAGE --transcripts`` (timed: frames per wall s and per CPU s), subject size against
   the footage's (the footage copy, mouths, tracks, segmentations; index and landmark tables apart);
2. ``rewrite dub SUBJECT FOOTAGE --transcript --background FOOTAGE`` (the identity setting: its own
   audio dubbed back onto itself; timed, whole process);
3. sharpness: per output frame with a face, the variance of the Laplacian of the grey image in
   the lips box (reference x 92-164, y 152-200, mapped into the frame by the footage's own pose)
   of the dub, divided by the same of the footage's same frame; and the footage's detail kept
   (:func:`_detail_kept`), which the coding noise that raises that variance does not raise;
4. the bundled ffmpeg re-encoding the footage with VideoWriter's x264 settings, timed between the
   two trees' runs: absolute speeds on this shared machine vary, the ratios less;
5. controls: the footage passed through our reader and writer (:data:`PASSTHROUGHS`: the writer's
   default CRF, the dub's CRF with x264's default options, the dub's settings ``render.OUTPUT_CRF``
   and ``OUTPUT_X264_PARAMS``; the output encoder alone, which softens every frame of a dub, pasted
   or not, so the last is the ceiling of a dub): their sharpness, and the dub's over them;
   this tree's tracking and mouth store in-process, timed.

``--factors SUBJECT FOOTAGE TRANSCRIPT`` instead splits the identity dub's loss step by step on
the same frames (:func:`factors`; ``bench/results/hd-factors.json``).

    python -m bench.hd --baseline /path/to/main [--clips 8] [--sizes 360x288,1280x720,1920x1080] [--json PATH]

Figures go to ``bench/results/hd.json``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from bench.common import add_json_option, run_measured, save
from bench.composite import run_ffmpeg, transcripts
from bench.grid_split import GRID_DIR, held_out_ids
from rewrite.composite.render import OUTPUT_CRF
from rewrite.face import track_video
from rewrite.face.reference import apply
from rewrite.media import VideoReader, VideoWriter, load_audio
from rewrite.media.writer import DEFAULT_CRF
from rewrite.subject.mouths import write_store

HERE = Path(__file__).resolve().parent.parent
OUTPUT_X264_PARAMS = getattr(importlib.import_module("rewrite.composite.render"), "OUTPUT_X264_PARAMS", "")
"""The dub's x264 options (none before they existed: ``--factors`` also runs on older trees' code)."""
GRAIN_BLUR = 0.6
"""Width (pixels) of the Gaussian that shapes the grain: detail at the scale of one or two pixels."""
LIPS_BOX = (92, 152, 164, 200)
"""Reference-space box of the lips (the canonical mouth corners are at x 103/153, y 172)."""


def make_footage(clips: list[str], size: tuple[int, int] | None, grain: float, out: Path, *, crf: int = 12) -> int:
    """The clips joined into one video (with their audio), upscaled and grained to ``size``, encoded at
    x264 ``crf``; returns frames."""
    rng = np.random.default_rng(0)
    audio = [load_audio(GRID_DIR / "video" / f"{c}.mp4", sr=48000) for c in clips]
    samples = np.concatenate(audio).astype(np.float32)
    first = GRID_DIR / "video" / f"{clips[0]}.mp4"
    with VideoReader(first) as reader:
        width, height = size or (reader.width, reader.height)
    written = 0
    with VideoWriter(out, 25, width, height, audio=(samples, 48000), crf=crf) as writer:
        for clip, sound in zip(clips, audio):
            with VideoReader(GRID_DIR / "video" / f"{clip}.mp4") as reader:
                n = int(round(len(sound) / 48000 * 25))  # as many frames as the clip's audio lasts: in sync
                for _, frame in zip(range(n), reader):
                    writer.write(frame if size is None else hd_frame(frame, size, grain, rng))
                    written += 1
    return written


def hd_frame(frame: np.ndarray, size: tuple[int, int], grain: float, rng: np.random.Generator) -> np.ndarray:
    width, height = size
    scale = height / frame.shape[0]
    w = int(round(frame.shape[1] * scale))
    big = cv2.resize(frame, (w, height), interpolation=cv2.INTER_LANCZOS4).astype(np.float32)
    noise = cv2.GaussianBlur(rng.normal(0, 1, (height, w)).astype(np.float32), (0, 0), GRAIN_BLUR)
    noise *= grain / noise.std()
    big += noise[..., None]
    left = (width - w) // 2
    out = np.zeros((height, width, 3), np.uint8)
    out[:, left:left + w] = np.clip(big + 0.5, 0, 255).astype(np.uint8)
    return out


def cli(tree: Path, *args: str) -> tuple[float, float, float]:
    """Run ``rewrite ARGS`` with the code of ``tree``; returns its wall time, peak resident MB and CPU
    seconds (user + system, its worker processes included)."""
    env = dict(os.environ, PYTHONPATH=str(tree), OMP_NUM_THREADS="1")
    code = "import sys, rewrite; from rewrite.cli import main; assert rewrite.__file__.startswith(sys.argv[1]); sys.exit(main(sys.argv[2:]))"
    run = run_measured([sys.executable, "-c", code, str(tree), "-q", *args], env=env, cwd=tree)
    return run.wall_s, run.peak_mb, run.cpu_s


def directory_bytes(path: Path, *, tables: bool) -> int:
    files = [p for p in path.rglob("*") if p.is_file()]
    if not tables:
        files = [p for p in files if not (p.name.startswith(("index-", "landmarks-")) and p.parent == path)]
    return sum(p.stat().st_size for p in files)


def sharpness(footage: Path, dub: Path, track) -> tuple[np.ndarray, np.ndarray]:
    """Per frame with a face: Laplacian variance of the dub's lips box over the footage's, and the
    footage's detail found in the dub (:func:`_detail_kept`)."""
    ratios, kept = [], []
    with VideoReader(footage) as a, VideoReader(dub) as b:
        for n, (original, result) in enumerate(zip(a, b)):
            if track.present[n]:
                ratios.append(_lips_energy(result, track, n) / max(_lips_energy(original, track, n), 1e-9))
                box = _lips_box(track, n)
                kept.append(_detail_kept(result[box], original[box]))
    return np.array(ratios), np.array(kept)


def factors(subject_dir: Path, footage: Path, transcript: Path) -> dict[str, float]:
    """Where sharpness goes, step by step, on the same frames of the identity dub of ``footage``
    (the subject built from it alone): the median over frames with a face of the lips box's
    Laplacian variance after each step over the footage's decoded frame's.

    - ``store``: the stored crops decoded and put back where they were cut (the store's coding);
    - ``warp (own frame, exact crops)``: output frame ``n`` showing its own frame ``n`` cut from
      the decoded footage (no store): the one resampling at the offsets the pose smoothing leaves,
      the mask and the light match;
    - ``store + warp (own frame)``: the same from the store;
    - ``plan (exact crops)`` / ``plan (store)``: the dub's own mouth plan (its timing, cross-fades
      and morphs), before any encoding;
    - ``dub``: ``plan (store)`` through the dub's output encoder (``OUTPUT_CRF``).
    """
    from rewrite.composite.render import (Background, Footage, library_from_tracks, pick_background, render_frames,
                                          selection_pose)
    from rewrite.select import select
    from rewrite.subject import Subject
    from rewrite.subject.clips import phone_timeline
    from rewrite.subject.mouths import CropGeometry, cut
    from rewrite.timing import plan

    subject = Subject.load(subject_dir)
    track = subject.track(0)
    geometry = CropGeometry.load(subject.root / Path(subject.videos[0].mouths).with_suffix(".npz"))
    decoded, exact, boxes = [], [], []
    with VideoReader(footage) as reader:
        for index, frame in zip(range(len(track.present)), reader):
            decoded.append(_lips_energy(frame, track, index) if track.present[index] else 0.0)
            boxes.append(frame[_lips_box(track, index)].copy() if track.present[index] else None)
            exact.append(cut(frame, geometry, index))
    reference = np.array(decoded)
    n = len(exact)

    def exact_crops(frames: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
        return [exact[int(f)] for f in frames], geometry.to_crop(np.asarray(frames))

    out: dict[str, float] = {}
    store_ratio, store_kept = [], []
    crops, _ = subject.mouth_crops(np.arange(n))
    with VideoReader(footage) as reader:
        for index, frame in zip(range(n), reader):
            if track.present[index]:
                x, y = geometry.origin[index]
                w, h = geometry.size
                frame[y:y + h, x:x + w] = crops[index]
                store_ratio.append(_lips_energy(frame, track, index) / reference[index])
                store_kept.append(_detail_kept(frame[_lips_box(track, index)], boxes[index]))
    out["store"] = round(float(np.median(store_ratio)), 3)
    out["store: detail kept"] = round(float(np.median(store_kept)), 3)

    # the identity dub's plan, as `rewrite dub SUBJECT FOOTAGE --background FOOTAGE` makes it, from
    # the build's segmentation of the same audio (identical to the dub's) and the build's track
    segmentation = subject.segmentation(0)
    shown = pick_background(subject, Footage(footage, track), n, track.fps)
    chosen = select(subject, segmentation, pose=selection_pose(subject, shown, phone_timeline(segmentation).bounds,
                                                                 track.fps))
    mouth_plan = plan(subject, chosen, segmentation, track.fps)
    n = min(n, len(mouth_plan.sources))
    plan_sources, plan_weights = mouth_plan.sources[:n], mouth_plan.weights[:n]
    own = np.stack([np.arange(n)] * 4, axis=1)
    own_weights = np.tile(np.array([[1.0, 0.0, 0.0, 0.0]], np.float32), (n, 1))
    variants = {"warp (own frame, exact crops)": (exact_crops, own, own_weights),
                "store + warp (own frame)": (subject.mouth_crops, own, own_weights),
                "plan (exact crops)": (exact_crops, plan_sources, plan_weights),
                "plan (store)": (subject.mouth_crops, plan_sources, plan_weights)}
    for name, (reader_of, sources, weights) in variants.items():
        library = library_from_tracks(reader_of, [track], [0], sources)
        background = Background(Footage(footage, track), np.arange(len(sources)))
        ratios, kept, psnr = [], [], []
        started = time.process_time()
        encoded = tempfile.NamedTemporaryFile(suffix=".mp4")
        dubbed = name == "plan (store)"  # the dub: this through the output encoder
        options = {"x264_params": OUTPUT_X264_PARAMS} if OUTPUT_X264_PARAMS else {}  # older writers lack it
        writer = VideoWriter(encoded.name, track.fps, track.width, track.height, crf=OUTPUT_CRF,
                             **options) if dubbed else None
        for k, (_, frame, composite) in enumerate(render_frames(background, library, sources, weights,
                                                                keep_original=False)):
            if composite.roi is not None:
                ratios.append(_lips_energy(frame, track, k) / reference[k])
                kept.append(_detail_kept(frame[_lips_box(track, k)], boxes[k]))
                psnr.append(cv2.PSNR(frame[_lips_box(track, k)], boxes[k]))
            if writer is not None:
                writer.write(frame)
        if writer is not None:
            writer.close()
            with VideoReader(encoded.name) as reader:
                pairs = [(k, frame) for k, frame in zip(range(n), reader) if boxes[k] is not None]
            out["output_crf"] = OUTPUT_CRF
            out["output_x264_params"] = OUTPUT_X264_PARAMS
            out["dub (output encoder)"] = round(float(np.median(
                [_lips_energy(frame, track, k) / reference[k] for k, frame in pairs])), 3)
            out["dub: detail kept"] = round(float(np.median(
                [_detail_kept(frame[_lips_box(track, k)], boxes[k]) for k, frame in pairs])), 3)
            out["dub: lips PSNR mean / min (dB)"] = [
                round(float(np.mean([cv2.PSNR(frame[_lips_box(track, k)], boxes[k]) for k, frame in pairs])), 2),
                round(float(np.min([cv2.PSNR(frame[_lips_box(track, k)], boxes[k]) for k, frame in pairs])), 2)]
        out[name] = round(float(np.median(ratios)), 3)
        out[f"{name}: detail kept"] = round(float(np.median(kept)), 3)
        out[f"{name}: lips PSNR mean / min (dB), CPU ms/frame"] = [
            round(float(np.mean(psnr)), 2), round(float(np.min(psnr)), 2),
            round(1000 * (time.process_time() - started) / len(sources), 1)]
    blended = plan_weights.max(axis=1) < 0.999
    out["plan frames cross-faded"] = round(float(blended.mean()), 3)
    return out


def _lips_box(track, n: int) -> tuple[slice, slice]:
    """Rows and columns of the lips box in frame ``n`` (mapped by the footage's own pose)."""
    corners = np.array([[LIPS_BOX[0], LIPS_BOX[1]], [LIPS_BOX[2], LIPS_BOX[3]],
                        [LIPS_BOX[0], LIPS_BOX[3]], [LIPS_BOX[2], LIPS_BOX[1]]], np.float64)
    box = apply(np.linalg.inv(track.to_reference[n].astype(np.float64)), corners)
    x0, y0 = np.floor(box.min(axis=0)).astype(int)
    x1, y1 = np.ceil(box.max(axis=0)).astype(int)
    return slice(y0, y1), slice(x0, x1)


def _lips_energy(image: np.ndarray, track, n: int) -> float:
    grey = cv2.cvtColor(image[_lips_box(track, n)], cv2.COLOR_BGR2GRAY)
    return float(cv2.Laplacian(grey, cv2.CV_64F).var())


def _detail_kept(result: np.ndarray, original: np.ndarray) -> float:
    """The regression gain of a result's Laplacian on the original's (two crops of the lips box): how
    much of the original's own fine detail is there (1: all of it), which coding noise does not
    raise, unlike the variance ratio (a coder that keeps small coefficients adds high-frequency error)."""
    a, b = (cv2.Laplacian(cv2.cvtColor(x, cv2.COLOR_BGR2GRAY), cv2.CV_64F) for x in (result, original))
    b = b - b.mean()
    return float((a * b).mean() / max((b * b).mean(), 1e-9))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", type=Path, help="another source tree (e.g. main) to compare")
    parser.add_argument("--clips", type=int, default=8)
    parser.add_argument("--grain", type=float, default=4.0)
    parser.add_argument("--sizes", default="360x288,1280x720,1920x1080")
    add_json_option(parser)
    parser.add_argument("--keep", type=Path, help="keep footage and dubs here (to look at them)")
    parser.add_argument("--factors", nargs=3, type=Path, metavar=("SUBJECT_DIR", "FOOTAGE", "TRANSCRIPT"),
                        help="only: where sharpness goes, step by step, on a subject (of this tree) built from FOOTAGE")
    args = parser.parse_args()
    if args.factors:
        figures = factors(*args.factors)
        print(json.dumps(figures))
        save("hd-factors", figures, args.json)
        return 0
    clips = held_out_ids()[: args.clips]
    text = transcripts(clips)
    trees = {"baseline": args.baseline.resolve(), "this": HERE}
    rows = []
    with tempfile.TemporaryDirectory(prefix="rewrite-bench-hd-") as tmp:
        work = args.keep or Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        for label in args.sizes.split(","):
            width, height = (int(v) for v in label.split("x"))
            footage = work / f"footage_{label}.mp4"
            grid = (width, height) == (360, 288)
            n = make_footage(clips, None if grid else (width, height), args.grain, footage)
            transcript = work / f"footage_{label}.txt"
            transcript.write_text(" ".join(text[c] for c in clips) + "\n")
            (work / "transcripts").mkdir(exist_ok=True)
            (work / "transcripts" / f"footage_{label}.txt").write_text(transcript.read_text())
            started = time.perf_counter()
            track = track_video(footage)
            track_s = time.perf_counter() - started
            started = time.perf_counter()
            write_store(footage, track.to_reference, track.present, track.fps, work / "store.mp4", work / "store.npz")
            store_s = time.perf_counter() - started
            # the output encoder alone (its loss is in every dub): the writer's default, the dub's CRF
            # with x264's default options, and the dub's settings (the ceiling of this tree's dub)
            encoded = {}
            for key, crf, params in PASSTHROUGHS:
                passed = work / f"passthrough_{label}_{key}.mp4"
                passthrough(footage, passed, crf, params)
                encoded[key] = sharpness(footage, passed, track)
            row: dict = {"size": label, "frames": n, "footage_bytes": footage.stat().st_size,
                         "track_fps": round(n / track_s, 1), "store_fps": round(n / store_s, 1),
                         "track_store_fps": round(n / (track_s + store_s), 1),
                         "passthrough": {key: {"crf": crf, "x264_params": params,
                                               "sharpness_median": round(float(np.median(encoded[key][0])), 3),
                                               "detail_kept_median": round(float(np.median(encoded[key][1])), 3)}
                                         for key, crf, params in PASSTHROUGHS}}
            row["ffmpeg_s"] = []
            for name, tree in trees.items():
                subject = work / f"subject_{label}_{name}"
                dub = work / f"dub_{label}_{name}.mp4"
                row["ffmpeg_s"].append(_timed_ffmpeg(footage, work / "ffmpeg.mp4"))
                build_s, _, build_cpu = cli(tree, "subject", "build", str(footage), "--transcripts", str(work / "transcripts"),
                              "-o", str(subject))
                dub_s, dub_mb, dub_cpu = cli(tree, "dub", str(subject), str(footage), "--transcript", str(transcript),
                                             "--background", str(footage), "-o", str(dub))
                ratio, kept = sharpness(footage, dub, track)
                row[name] = {"build_s": round(build_s, 1), "build_fps": round(n / build_s, 1),
                             "build_frames_per_cpu_s": round(n / build_cpu, 1),
                             "dub_s": round(dub_s, 1), "dub_fps": round(n / dub_s, 1), "dub_peak_mb": round(dub_mb),
                             "dub_cpu_ms_per_frame": round(1000 * dub_cpu / n, 1), "dub_bytes": dub.stat().st_size,
                             "subject_bytes": directory_bytes(subject, tables=False),
                             "tables_bytes": directory_bytes(subject, tables=True) - directory_bytes(subject, tables=False),
                             "sharpness_median": round(float(np.median(ratio)), 3),
                             "sharpness_mean": round(float(ratio.mean()), 3),
                             "sharpness_p10": round(float(np.percentile(ratio, 10)), 3),
                             "detail_kept_median": round(float(np.median(kept)), 3),
                             "detail_kept_p10": round(float(np.percentile(kept, 10)), 3),
                             **{f"sharpness_vs_passthrough_{key}": round(float(np.median(ratio / encoded[key][0])), 3)
                                for key, _, _ in PASSTHROUGHS}}
                tracks = sum(p.stat().st_size for p in (subject / "tracks").iterdir())
                row[name]["size_ratio"] = round(row[name]["subject_bytes"] / row["footage_bytes"], 2)
                row[name]["size_ratio_without_tracks"] = round((row[name]["subject_bytes"] - tracks) / row["footage_bytes"], 2)
                print(f"  {label} {name}: {row[name]}", file=sys.stderr)
            row["ffmpeg_fps"] = round(n / min(row["ffmpeg_s"]), 1)
            rows.append(row)
    print_table(rows)
    save("hd", rows, args.json)
    return 0


PASSTHROUGHS = (("crf18", DEFAULT_CRF, ""), ("output_crf", OUTPUT_CRF, ""), ("output", OUTPUT_CRF, OUTPUT_X264_PARAMS))
"""The passthrough controls: (key, CRF, x264 options)."""


def passthrough(footage: Path, out: Path, crf: int, x264_params: str = "") -> None:
    """The footage through our reader and writer at ``crf``: what the output encoder alone keeps."""
    with VideoReader(footage) as reader, VideoWriter(out, reader.fps, reader.width, reader.height, crf=crf,
                                                     x264_params=x264_params) as writer:
        for frame in reader:
            writer.write(frame)


def _timed_ffmpeg(footage: Path, out: Path) -> float:
    start = time.perf_counter()
    run_ffmpeg(footage, out)
    return time.perf_counter() - start


def print_table(rows: list[dict]) -> None:
    print("\n| size | tree | sharpness median (p10) | detail kept median (p10) | over passthrough (dub's settings) | "
          "subject / footage | dub CPU ms/frame | dub frames/s (whole process) | ffmpeg re-encode frames/s |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for row in rows:
        for key, crf, params in PASSTHROUGHS:
            p = row["passthrough"][key]
            print(f"| {row['size']} | passthrough CRF {crf} {params or '(x264 defaults)'} | {p['sharpness_median']:.3f} | "
                  f"{p['detail_kept_median']:.3f} | | | | | |")
        for name in ("baseline", "this"):
            r = row[name]
            print(f"| {row['size']} | {name} | {r['sharpness_median']:.3f} ({r['sharpness_p10']:.3f}) | "
                  f"{r['detail_kept_median']:.3f} ({r['detail_kept_p10']:.3f}) | "
                  f"{r['sharpness_vs_passthrough_output']:.3f} | {r['size_ratio']:.2f} | {r['dub_cpu_ms_per_frame']} | "
                  f"{r['dub_fps']} | {row['ffmpeg_fps']} |")
    print("\n| size | track frames/s | mouth store frames/s | track + store frames/s |")
    print("| --- | ---: | ---: | ---: |")
    for row in rows:
        print(f"| {row['size']} | {row['track_fps']} | {row['store_fps']} | {row['track_store_fps']} |")


if __name__ == "__main__":
    sys.exit(main())
