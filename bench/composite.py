"""Compositing quality and speed, ours side by side with a naive paste in the same run.

Quality: a subject is built from GRID training clips (``bench/grid_split.py``); every held-out clip
is then re-rendered *into itself* (its own footage as background, so the real frames are the ground
truth) from two sources of mouths:

- ``selected``: what a dub shows: its own audio and transcript segmented, clips selected from the
  subject, time-aligned (the whole pipeline);
- ``own``: the clip's own frames as mouths at the same frames (an oracle selection: what is left
  is the compositing's own loss: one resampling, colour matching, the mask).

Each with two compositors: ``ours`` (feathered jaw mask, jaw warp, illumination matching, smoothed
transforms) and ``naive`` (the same geometry, a hard mask, no jaw warp, no illumination matching).
Per variant, over all frames with a face:

- ``psnr``/``ssim`` of the mouth region (the background's own jaw region, identical for every
  variant) against the real frames (composited frames before encoding);
- ``seam``: mean squared luminance gradient on each variant's own mask boundary (the 0.5 contour
  +-2 px, plus the soft edge for ours), divided by the same pixels' value in the untouched
  frame: 1.0 means the boundary is as smooth as the real face there;
- ``flicker``: RMS frame-to-frame change of the mean luminance of the mouth region, and the
  background's own value on the same pixels.

Speed: backgrounds of ``--speed-seconds`` at 360x288, 1280x720 and 1920x1080 (held-out clips joined, scaled,
letterboxed, tracked beforehand), mouths from the subject. In one run, alternating contenders so
load hits them alike: ``ffmpeg`` (the bundled ffmpeg CLI decoding and re-encoding the background
with the same x264 settings as :class:`rewrite.media.VideoWriter`), ``passthrough`` (our reader
straight into our writer) and ``render`` (decode + composite + encode); with ``--baseline TREE``
also ``baseline``, the render of another source tree (main's, from ``git archive``) on the same
inputs in a child process, timed inside it. Goals: render >= 150 fps at 360x288, >= 34 fps at
1280x720 and >= 20 fps at 1920x1080.

    python -m bench.composite [--subject-clips 40] [--held-out 8] [--speed-seconds 8] [--repeats 2]
        [--baseline TREE] [--json PATH]

Figures go to ``bench/results/composite.json`` (other ``--parts``: ``composite-<parts>.json``).

Identity test (``--parts identity``) on the in-the-wild-like corpus of ``bench/wild.py`` (head
motion, 224 and 512 crops, 22-30 fps, turning heads): a subject is built from each clip alone, the
clip's own audio and transcript are dubbed onto the clip itself (the clip as ``--background``),
and every frame's mouth region (the background's own jaw region) is compared with the real frame
before encoding: PSNR per frame (mean, worst), the fraction of positions that chose the clip's
own rendition, and the plausibility check (frames passed through, the worst ratio among the
frames pasted: must stay <= 1).
"""

from __future__ import annotations

import argparse
import json
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
from skimage.metrics import structural_similarity

from bench.common import add_json_option, cpu_seconds, ffmpeg, save
from bench.grid_split import GRID_DIR, held_out_ids, manifest_transcripts, train_ids
from rewrite.audio import segment
from rewrite.composite import mask
from rewrite.composite.blend import landmarks_in_mouth, mouth_to_image
from rewrite.composite.render import (Background, Footage, library_from_tracks, prepare,
                                      render_frames, subject_library, user_background, write_rendered)
from rewrite.face import MOUTH_SIZE, track_video
from rewrite.media import VideoReader, VideoWriter
from rewrite.media.writer import DEFAULT_CRF, DEFAULT_PRESET
from rewrite.pipeline import cached_subject
from rewrite.select import select
from rewrite.subject import Subject
from rewrite.timing import plan

COMPOSITORS = {"ours": {}, "naive": {"match_light": False, "feathered": False}}
SPEED_SIZES = ((360, 288), (1280, 720), (1920, 1080))


def transcripts(ids: list[str]) -> dict[str, str]:
    """GRID transcripts from the corpus manifest."""
    text = manifest_transcripts()
    return {i: text[i] for i in ids}


# --- metrics -----------------------------------------------------------------------------------------

def region_mask(to_reference: np.ndarray, landmarks: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """The background frame's own jaw region (hard, image pixels): where every variant is measured."""
    in_mouth = landmarks_in_mouth(to_reference, landmarks)
    soft = mask.mouth_mask((MOUTH_SIZE[1], MOUTH_SIZE[0]), in_mouth, None)
    warped = cv2.warpPerspective(soft, mouth_to_image(to_reference), (shape[1], shape[0]), flags=cv2.INTER_LINEAR)
    return warped > 0.5


def boundary_band(alpha_full: np.ndarray) -> np.ndarray:
    """The mask boundary of a variant: its 0.5 contour +-2 px, plus its soft edge if it has one."""
    hard = (alpha_full > 0.5).astype(np.uint8)
    kernel = np.ones((5, 5), np.uint8)
    band = cv2.dilate(hard, kernel) != cv2.erode(hard, kernel)
    return band | ((alpha_full > 0.02) & (alpha_full < 0.98))


def gradient_energy(gray: np.ndarray) -> np.ndarray:
    gx = cv2.Sobel(gray, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(gray, cv2.CV_32F, 0, 1, ksize=3)
    return gx * gx + gy * gy


class Scores:
    """Accumulates one variant's metrics over frames and clips."""

    def __init__(self) -> None:
        self.sq_error = 0.0
        self.pixels = 0
        self.ssim: list[float] = []
        self.seam_result = 0.0
        self.seam_original = 0.0
        self.flicker_terms: list[list[float]] = []  # squared frame-to-frame change: [result, background]
        self._means: list[tuple[float, float]] = []

    def add(self, original: np.ndarray, result: np.ndarray, region: np.ndarray, band: np.ndarray) -> None:
        ys, xs = np.nonzero(region | band)
        y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
        o = cv2.cvtColor(original[y0:y1, x0:x1], cv2.COLOR_BGR2GRAY).astype(np.float32)
        r = cv2.cvtColor(result[y0:y1, x0:x1], cv2.COLOR_BGR2GRAY).astype(np.float32)
        reg, bnd = region[y0:y1, x0:x1], band[y0:y1, x0:x1]
        diff = original[y0:y1, x0:x1][reg].astype(np.float64) - result[y0:y1, x0:x1][reg]
        self.sq_error += float(np.sum(diff * diff))
        self.pixels += diff.size
        _, ssim_map = structural_similarity(o, r, data_range=255.0, full=True)
        self.ssim.append(float(ssim_map[reg].mean()))
        self.seam_result += float(gradient_energy(r)[bnd].mean())
        self.seam_original += float(gradient_energy(o)[bnd].mean())
        self._means.append((float(r[reg].mean()), float(o[reg].mean())))

    def end_clip(self) -> None:
        """Close a clip: its luminance means become flicker terms (no difference across clips)."""
        if len(self._means) > 1:
            change = np.diff(np.array(self._means), axis=0)
            self.flicker_terms += (change * change).tolist()
        self._means = []

    def merge(self, other: Scores) -> None:
        self.sq_error += other.sq_error
        self.pixels += other.pixels
        self.ssim += other.ssim
        self.seam_result += other.seam_result
        self.seam_original += other.seam_original
        self.flicker_terms += other.flicker_terms

    def summary(self) -> dict[str, float]:
        terms = np.array(self.flicker_terms).reshape(-1, 2)
        mse = self.sq_error / max(self.pixels, 1)
        return {
            "psnr": round(10 * np.log10(255.0 ** 2 / max(mse, 1e-9)), 2),
            "ssim": round(float(np.mean(self.ssim)), 4),
            "seam": round(self.seam_result / max(self.seam_original, 1e-9), 3),
            "flicker": round(float(np.sqrt(terms[:, 0].mean())), 3),
            "flicker_background": round(float(np.sqrt(terms[:, 1].mean())), 3),
            "frames": len(self.ssim),
        }


def score_variant(footage: Footage, library, sources: np.ndarray, weights: np.ndarray, options: dict) -> Scores:
    """Re-render ``footage`` into itself with one mouth source and compositor; score every frame."""
    scores = Scores()
    track = footage.track
    frames = np.arange(len(sources))
    background = Background(footage, frames)
    for n, (original, result, composite) in enumerate(render_frames(background, library, sources, weights, **options)):
        if composite.roi is None:
            continue
        region = region_mask(track.to_reference[n], track.landmarks[n], original.shape[:2])
        alpha = np.zeros(original.shape[:2], np.float32)
        x0, y0, x1, y1 = composite.roi
        alpha[y0:y1, x0:x1] = composite.alpha
        scores.add(original, result, region, boundary_band(alpha))
    scores.end_clip()
    return scores


# --- quality -----------------------------------------------------------------------------------------

def quality(subject: Subject, held: list[str], text: dict[str, str], work: Path) -> dict[str, dict[str, float]]:
    tracks = [subject.track(v) for v in range(len(subject.videos))]
    totals = {f"{source}/{name}": Scores() for source in ("selected", "own") for name in COMPOSITORS}
    for clip in held:
        video = GRID_DIR / "video" / f"{clip}.mp4"
        track = track_video(video)
        footage = Footage(video, track)
        n = len(track.present)
        segmentation = segment(video, text[clip])
        selection = select(subject, segmentation)
        mouth_plan = plan(subject, selection, segmentation, track.fps)
        sources = np.asarray(mouth_plan.sources)[np.minimum(np.arange(n), len(mouth_plan.sources) - 1)]
        weights = np.asarray(mouth_plan.weights, np.float32)[np.minimum(np.arange(n), len(mouth_plan.sources) - 1)]
        selected = subject_library(subject, tracks, sources)
        with VideoReader(video) as reader:
            own_frames = [frame for _, frame in zip(range(n), reader)]
        own = library_from_tracks(lambda f, m=own_frames: ([m[i] for i in f], np.tile(np.eye(3), (len(f), 1, 1))),
                                  [track], [0], np.arange(n))
        own_sources = np.stack([np.arange(n)] * 2, axis=1)
        own_weights = np.tile(np.array([[1.0, 0.0]], np.float32), (n, 1))
        for name, options in COMPOSITORS.items():
            totals[f"selected/{name}"].merge(score_variant(footage, selected, sources, weights, options))
            totals[f"own/{name}"].merge(score_variant(footage, own, own_sources, own_weights, options))
        print(f"  {clip}: scored", file=sys.stderr)
    return {name: scores.summary() for name, scores in totals.items()}


# --- speed ---------------------------------------------------------------------------------------------

def make_background(ids: list[str], size: tuple[int, int], seconds: float, out: Path) -> int:
    """Join GRID clips (scaled and letterboxed to ``size``) into ``seconds`` of background; returns frames."""
    width, height = size
    target = int(round(seconds * 25))
    written = 0
    with VideoWriter(out, 25, width, height) as writer:
        while written < target:
            for clip in ids:
                with VideoReader(GRID_DIR / "video" / f"{clip}.mp4") as reader:
                    for frame in reader:
                        scale = min(width / frame.shape[1], height / frame.shape[0])
                        w, h = int(round(frame.shape[1] * scale)), int(round(frame.shape[0] * scale))
                        big = cv2.resize(frame, (w, h), interpolation=cv2.INTER_CUBIC)
                        left, top = (width - w) // 2, (height - h) // 2
                        writer.write(cv2.copyMakeBorder(big, top, height - h - top, left, width - w - left,
                                                        cv2.BORDER_REPLICATE))
                        written += 1
                        if written == target:
                            return written
    return written


def timed(run) -> tuple[float, float]:
    """``(wall seconds, CPU seconds)`` of ``run()``: this process's threads plus waited-for children."""
    wall, used = time.perf_counter(), cpu_seconds()
    run()
    return time.perf_counter() - wall, cpu_seconds() - used


def run_ffmpeg(path: Path, out: Path) -> None:
    ffmpeg("-i", path, "-an", "-c:v", "libx264", "-preset", DEFAULT_PRESET, "-crf", DEFAULT_CRF, "-pix_fmt", "yuv420p", out)


def run_passthrough(path: Path, out: Path) -> None:
    with VideoReader(path) as reader, VideoWriter(out, reader.fps, reader.width, reader.height) as writer:
        for frame in reader:
            writer.write(frame)


def run_render(background: Background, library, sources, weights, out: Path) -> None:
    track = background.footage.track
    with VideoWriter(out, track.fps, track.width, track.height) as writer:
        write_rendered(writer, background, library, sources, weights)


def speed_inputs(subject: Subject, footage: Footage) -> tuple[Background, object, np.ndarray, np.ndarray]:
    """What the render contender renders: every frame of ``footage``, mouths the subject's frames in
    order, each cross-faded with the next (as a plan does)."""
    n = len(footage.track.present)
    tracks = [subject.track(v) for v in range(len(subject.videos))]
    frames = np.arange(n) % len(subject.frames.present)
    sources = np.stack([frames, (frames + 1) % len(subject.frames.present)], axis=1)
    weights = np.tile(np.array([[0.7, 0.3]], np.float32), (n, 1))
    return Background(footage, np.arange(n)), subject_library(subject, tracks, sources), sources, weights


_BASELINE_WORKER = """
import importlib.util, json, sys
sys.path.insert(0, sys.argv[1])  # the baseline tree's rewrite (and bench) before this one's
spec = importlib.util.spec_from_file_location("composite_speed_worker", sys.argv[2])
bench = importlib.util.module_from_spec(spec)
spec.loader.exec_module(bench)
print(json.dumps(bench.baseline_worker(*sys.argv[3:])))
"""


def baseline_worker(subject_dir: str, background: str, track_file: str, out: str) -> list[float]:
    """Run in a process on the baseline tree's code (:func:`run_baseline`): its render of the same
    inputs, timed inside (the process's start, imports and subject loading are not counted)."""
    with open(track_file, "rb") as handle:
        track = pickle.load(handle)
    inputs = speed_inputs(Subject.load(Path(subject_dir)), Footage(Path(background), track))
    return list(timed(lambda: run_render(*inputs, Path(out))))


def run_baseline(tree: Path, subject_dir: Path, background: Path, track_file: Path, out: Path) -> tuple[float, float]:
    """``(wall, CPU seconds)`` of the render of the baseline tree ``tree`` (e.g. main's, from
    ``git archive``) on the same inputs, in a child process (one Python cannot load two trees)."""
    own = tree / "bench" / "composite.py"  # its own run_render: the render API it has
    done = subprocess.run([sys.executable, "-c", _BASELINE_WORKER, str(tree), str(own), str(subject_dir),
                           str(background), str(track_file), str(out)], check=True, capture_output=True, text=True)
    wall, cpu = json.loads(done.stdout.strip().splitlines()[-1])
    return wall, cpu


def speed(subject: Subject, subject_dir: Path, held: list[str], seconds: float, repeats: int, work: Path,
          baseline: Path | None = None) -> list[dict]:
    rows = []
    for size in SPEED_SIZES:
        path = work / f"background_{size[0]}x{size[1]}.mp4"
        n = make_background(held, size, seconds, path)
        footage = Footage(path, track_video(path))
        track_file = work / f"track_{size[0]}x{size[1]}.pickle"
        track_file.write_bytes(pickle.dumps(footage.track))
        inputs = speed_inputs(subject, footage)
        contenders = {"ffmpeg": lambda: timed(lambda: run_ffmpeg(path, work / "ffmpeg.mp4")),
                      "passthrough": lambda: timed(lambda: run_passthrough(path, work / "pass.mp4")),
                      "render": lambda: timed(lambda: run_render(*inputs, work / "render.mp4"))}
        if baseline is not None:
            contenders["baseline"] = lambda: run_baseline(baseline, subject_dir, path, track_file, work / "base.mp4")
        times: dict[str, list[tuple[float, float]]] = {name: [] for name in contenders}
        for repeat in range(repeats):  # alternate the order, so drifting load hits all alike
            for name in (list(contenders) if repeat % 2 == 0 else list(contenders)[::-1]):
                times[name].append(contenders[name]())
        wall = {name: min(w for w, _ in values) for name, values in times.items()}
        cpu = {name: float(np.median([c for _, c in values])) for name, values in times.items()}
        rows.append({"size": f"{size[0]}x{size[1]}", "frames": n,
                     **{f"{name}_fps": round(n / t, 1) for name, t in wall.items()},
                     **{f"{name}_cpu_ms": round(1000 * c / n, 2) for name, c in cpu.items()},
                     "render_vs_ffmpeg": round(wall["ffmpeg"] / wall["render"], 2),
                     "render_vs_passthrough": round(wall["passthrough"] / wall["render"], 2),
                     "render_cpu_vs_ffmpeg": round(cpu["ffmpeg"] / cpu["render"], 2),
                     **({"render_cpu_vs_baseline": round(cpu["baseline"] / cpu["render"], 2)} if baseline else {})})
        print(f"  speed {size}: {rows[-1]}", file=sys.stderr)
    return rows


# --- identity test on the wild corpus --------------------------------------------------------------

def identity(corpus_dir: Path, cache_dir: Path, sheets: Path | None, only: set[str] | None = None) -> list[dict]:
    """The identity test of every clip (or those named in ``only``) of the ``bench/wild.py`` corpus
    (made in ``corpus_dir``)."""
    from bench import wild  # noqa: PLC0415  (the corpus generator needs the GRID corpus; only this part does)
    from rewrite.composite.debug import DebugOutputs  # noqa: PLC0415

    rows = []
    for spec, video in wild.build_corpus(corpus_dir):
        if only and spec.name not in only:
            continue
        text = (corpus_dir / f"{spec.name}.txt").read_text(encoding="utf-8").strip()
        subject = Subject.load(cached_subject([video], [text], cache_dir=cache_dir))
        segmentation = segment(video, text)
        stored = subject.segmentation(0)
        same = [(p.label, round(p.start, 3), round(p.end, 3)) for p in segmentation.phones] == \
               [(p.label, round(p.start, 3), round(p.end, 3)) for p in stored.phones]
        selection = select(subject, segmentation)
        track = subject.track(0)
        mouth_plan = plan(subject, selection, segmentation, track.fps)
        n = len(track.present)
        rows_of = np.minimum(np.arange(n), len(mouth_plan.sources) - 1)
        sources = np.asarray(mouth_plan.sources)[rows_of]
        weights = np.asarray(mouth_plan.weights, np.float32)[rows_of]
        library = subject_library(subject, [track], sources)
        background = user_background(Footage(video, track), n, track.fps)
        prepared = prepare(background, library, sources, weights)
        psnr, scored = [], []
        paths = {"contact_sheet": sheets / f"{spec.name}.contact_sheet.png"} if sheets else {}
        with DebugOutputs(paths, track.fps, track.width, track.height, n, None) as outputs:
            for i, (original, result, composite) in enumerate(render_frames(background, library, sources, weights,
                                                                              prepared=prepared)):
                outputs.add(i, original, result, composite)
                if composite.roi is None:
                    continue
                region = region_mask(track.to_reference[i], track.landmarks[i], original.shape[:2])
                diff = original[region].astype(np.float64) - result[region]
                psnr.append(10 * np.log10(255.0 ** 2 / max(float(np.mean(diff * diff)), 1e-9)))
                scored.append(i)
        check = prepared.report()["plausibility"]
        psnr_array = np.array(psnr) if psnr else np.array([np.nan])
        rows.append({"clip": spec.name, "size": spec.size, "fps": spec.fps, "frames": n,
                     "same_segmentation": same,
                     "own_rendition": round(float(np.mean(selection.clips == np.arange(len(selection)))), 3),
                     "psnr_mean": round(float(np.mean(psnr_array)), 2), "psnr_min": round(float(np.min(psnr_array)), 2),
                     "frames_below_24": int(np.count_nonzero(psnr_array < 24)),
                     "below_24": [[scored[k], round(float(psnr[k]), 2)] for k in np.flatnonzero(psnr_array < 24)],
                     "pasted": len(psnr), "passed_through": check["passed_through"],
                     "max_worst_shown": check["max_worst_shown"]})
        print(f"  {spec.name}: {rows[-1]}", file=sys.stderr)
    return rows


def turned_dubs(corpus_dir: Path, cache_dir: Path, sheets: Path | None, donor: str = "closeup512_motion") -> list[dict]:
    """Every corpus clip with a head turn as ``--background``, its own audio, mouths from the subject
    of another clip (``donor``, no turn): a frontal mouth offered to a turning head, through
    ``rewrite.pipeline.dub``; the plausibility part of its ``selection.json``."""
    from bench import wild  # noqa: PLC0415

    from rewrite.pipeline import dub  # noqa: PLC0415

    specs = dict((spec.name, (spec, path)) for spec, path in wild.build_corpus(corpus_dir))
    donor_text = (corpus_dir / f"{donor}.txt").read_text(encoding="utf-8").strip()
    subject_dir = cached_subject([specs[donor][1]], [donor_text], cache_dir=cache_dir)
    rows = []
    for name, (spec, video) in specs.items():
        if not spec.turns:
            continue
        out = (sheets or Path(tempfile.mkdtemp(prefix="rewrite-turned-"))) / f"{name}.turned.mp4"
        text = (corpus_dir / f"{name}.txt").read_text(encoding="utf-8").strip()
        result = dub(subject_dir, video, out, transcript=text, background=video,
                     debug=("contact_sheet",) if sheets else ())
        report = json.loads(result.artifacts["selection.json"].read_text())
        check = report["render"]["plausibility"]
        frames = check["frames"]
        rows.append({"clip": name, "frames": report["render"]["frames"], "passed_through": check["passed_through"],
                     "by_reason": {k: v for k, v in check["passed_through_by_reason"].items() if v},
                     "max_worst_shown": check["max_worst_shown"],
                     "shown_beyond_limit": sum(1 for f in frames if f["worst"] > 1.0) - check["passed_through"],
                     "max_yaw": max((f["yaw"] for f in frames), default=None),
                     "mean_d_v": round(float(np.mean([r.get("d_v", 0.0) for r in report["selection"]])), 3),
                     "warnings": [w for w in report["warnings"] if "passed through" in w]})
        print(f"  turned {name}: {rows[-1]}", file=sys.stderr)
    return rows


def print_turned(rows: list[dict]) -> None:
    print("\nTurning heads as background, mouths from a subject of another (frontal) clip\n")
    print("| background | frames | max yaw (deg) | passed through (reasons) | shown beyond the limit | "
          "worst plausibility shown |")
    print("| --- | ---: | ---: | --- | ---: | ---: |")
    for r in rows:
        reasons = ", ".join(f"{k} {v}" for k, v in r["by_reason"].items()) or "-"
        print(f"| {r['clip']} | {r['frames']} | {r['max_yaw']} | {r['passed_through']} ({reasons}) | "
              f"{r['shown_beyond_limit']} | {r['max_worst_shown']} |")


def print_identity(rows: list[dict]) -> None:
    print("\nIdentity test: each wild-corpus clip dubbed with its own audio onto itself (subject = the clip)\n")
    print("| clip | size | fps | frames | own rendition | PSNR mouth mean (dB) | worst (dB) | frames < 24 dB | "
          "passed through | worst plausibility shown |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for r in rows:
        print(f"| {r['clip']} | {r['size']} | {r['fps']:g} | {r['frames']} | {r['own_rendition']:.2f} | "
              f"{r['psnr_mean']:.2f} | {r['psnr_min']:.2f} | {r['frames_below_24']} | {r['passed_through']} | "
              f"{r['max_worst_shown']} |")
    means = [r["psnr_mean"] for r in rows]
    print(f"\nmean over clips {np.mean(means):.2f} dB, worst frame {min(r['psnr_min'] for r in rows):.2f} dB")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--subject-clips", type=int, default=40)
    parser.add_argument("--held-out", type=int, default=8)
    parser.add_argument("--speed-seconds", type=float, default=8.0)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--cache-dir", type=Path, default=Path(tempfile.gettempdir()) / "rewrite-bench-subjects")
    parser.add_argument("--parts", default="quality,speed", help="comma-separated: quality, speed, identity")
    parser.add_argument("--corpus", type=Path, default=Path(tempfile.gettempdir()) / "rewrite-wild-corpus",
                        help="where bench/wild.py's corpus is made (identity)")
    parser.add_argument("--sheets", type=Path, help="write a contact sheet per identity dub here")
    parser.add_argument("--clips", help="comma-separated corpus clip names (identity; default: all)")
    parser.add_argument("--baseline", type=Path, help="speed: also render with this source tree's code "
                        "(e.g. main's, from git archive), interleaved with the others, in a child process")
    add_json_option(parser)
    args = parser.parse_args()
    if args.parts == "identity":
        if args.sheets:
            args.sheets.mkdir(parents=True, exist_ok=True)
        rows = identity(args.corpus, args.cache_dir, args.sheets, set(args.clips.split(",")) if args.clips else None)
        turned = turned_dubs(args.corpus, args.cache_dir, args.sheets)
        print_identity(rows)
        print_turned(turned)
        save("composite-identity", {"identity": rows, "turned": turned,
                                    "mean_psnr": float(np.mean([r["psnr_mean"] for r in rows])),
                                    "worst_psnr": min(r["psnr_min"] for r in rows)}, args.json)
        return 0

    train = train_ids()[:: max(1, len(train_ids()) // args.subject_clips)][: args.subject_clips]
    held = held_out_ids()[: args.held_out]
    text = transcripts(train + held)
    started = time.perf_counter()
    subject_dir = cached_subject([GRID_DIR / "video" / f"{i}.mp4" for i in train], [text[i] for i in train],
                                 cache_dir=args.cache_dir)
    subject = Subject.load(subject_dir)
    print(f"subject of {len(train)} clips ready in {time.perf_counter() - started:.0f} s", file=sys.stderr)
    with tempfile.TemporaryDirectory(prefix="rewrite-bench-composite-") as tmp:
        work = Path(tmp)
        parts = set(args.parts.split(","))
        figures = {"quality": quality(subject, held, text, work) if "quality" in parts else {},
                   "speed": (speed(subject, subject_dir, held[:4], args.speed_seconds, args.repeats, work,
                                   args.baseline)
                             if "speed" in parts else [])}

    if figures["quality"]:
        print_quality(figures["quality"], len(held), len(train))
    if figures["speed"]:
        print_speed(figures["speed"])
    save("composite" if parts == {"quality", "speed"} else "composite-" + "-".join(sorted(parts)), figures, args.json)
    return 0


def print_quality(rows: dict[str, dict[str, float]], n_held: int, n_train: int) -> None:
    print(f"\nQuality: {n_held} held-out GRID clips re-rendered into themselves; subject of {n_train} training clips\n")
    print("| mouths | compositor | PSNR mouth (dB) | SSIM mouth | seam (1 = invisible) | flicker (background) |")
    print("| --- | --- | ---: | ---: | ---: | ---: |")
    for name, row in rows.items():
        source, compositor = name.split("/")
        print(f"| {source} | {compositor} | {row['psnr']:.2f} | {row['ssim']:.3f} | {row['seam']:.2f} | "
              f"{row['flicker']:.2f} ({row['flicker_background']:.2f}) |")


def print_speed(rows: list[dict]) -> None:
    print("\nSpeed (frames/s: best of the repeats; CPU ms/frame: median, all threads and child processes)\n")
    print("| size | frames | contender | frames/s | CPU ms/frame | one idle core: 1000 / CPU ms |")
    print("| --- | ---: | --- | ---: | ---: | ---: |")
    names = {"ffmpeg": "ffmpeg CLI decode + encode", "passthrough": "our reader + writer",
             "render": "render (decode + composite + encode)"}
    for row in rows:
        for name, label in names.items():
            cpu = row[f"{name}_cpu_ms"]
            print(f"| {row['size']} | {row['frames']} | {label} | {row[f'{name}_fps']} | {cpu} | {1000 / cpu:.0f} |")
    print("\n| size | render / ffmpeg (wall) | render / passthrough (wall) | ffmpeg CPU / render CPU |")
    print("| --- | ---: | ---: | ---: |")
    for row in rows:
        print(f"| {row['size']} | {row['render_vs_ffmpeg']} | {row['render_vs_passthrough']} | "
              f"{row['render_cpu_vs_ffmpeg']} |")


if __name__ == "__main__":
    sys.exit(main())
