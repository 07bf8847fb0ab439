"""Reconstruction benchmark: does the selected and time-aligned mouth move like the real one?

A subject is built from the GRID s1 training clips (``bench/grid_split.py``) minus a validation
set. Each held-out clip is then dubbed with its *own* real audio and transcript onto that subject
(which never saw the clip), and the synthesized lip track is compared with the clip's real one:

- ``r``: Pearson correlation of the inner lip height over the clip's frames;
- ``lip err``: mean Euclidean error of the 4-element lip vector (inter-ocular distances);
- ``mouth lm``: mean distance of the 40 mouth landmarks in reference space, divided by the
  reference inter-ocular distance.

Methods, in the same run on the same clips:

- ``background``: the unchanged background footage the compositor would pick (no lip sync);
- ``random``: a random usable clip per target phone, with the same time alignment;
- ``D_p only``: the selection with ``alpha = 1`` (phoneme context and stretch, no lip-shape term);
- ``full, paper cost``: the selection with the default alpha and the paper's two terms only
  (``beta = 0``: no stretch term);
- ``full``: the shipped selection (``rewrite.select.DEFAULT_ALPHA`` and ``DEFAULT_BETA``).

The alpha curve is measured on the validation clips (training clips left out of the subject), not
on the test clips. The first ``--render-clips`` test clips are also rendered through
``rewrite.composite.render`` and the output videos tracked again with ``rewrite.face.track_video``
(the same tracker), so the table has figures for what users see, too.

Speed: the subject build's wall time (extrapolated to 45 minutes of footage), loading the subject,
and selection + time alignment of concatenated held-out segmentations of 30, 60 and 120 s.

    .venv/bin/python bench/reconstruct.py [--subject-clips N] [--test-clips N] [--render-clips N]
        [--workers 2] [--rebuild] [--work out/bench/reconstruct] [--plots docs/img]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from grid_split import GRID_DIR, held_out_ids, train_ids  # noqa: E402

from rewrite.audio import segment  # noqa: E402
from rewrite.audio.segmentation import Interval, Segmentation, read  # noqa: E402
from rewrite.composite import render  # noqa: E402
from rewrite.errors import UserError  # noqa: E402
from rewrite.composite.render import choose_background, subject_footage  # noqa: E402
from rewrite.face import FaceTrack, track_video  # noqa: E402
from rewrite.face.lips import MOUTH_POINTS  # noqa: E402
from rewrite.face.reference import REFERENCE_IOD  # noqa: E402
from rewrite.select import DEFAULT_ALPHA, evaluate, select  # noqa: E402
from rewrite.subject import Subject, build, reindex  # noqa: E402
from rewrite.subject.clips import phone_timeline  # noqa: E402
from rewrite.timing import plan  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
METHODS = ("background", "random", "D_p only", "full, paper cost", "full")
INNER = 2  # index of the inner lip height in the lip vector


# ------------------------------------------------------------------------------------ data

def transcripts() -> dict[str, str]:
    lines = (GRID_DIR / "manifest.tsv").read_text().splitlines()
    header = lines[0].split("\t")
    return {row[0]: row[header.index("transcript")] for row in (line.split("\t") for line in lines[1:])}


def video(clip: str) -> Path:
    return GRID_DIR / "video" / f"{clip}.mp4"


def split(n_subject: int | None, n_validation: int, n_test: int | None) -> tuple[list[str], list[str], list[str]]:
    """Subject clips, validation clips (training clips not in the subject), test clips (held out)."""
    train = train_ids()
    validation = train[::len(train) // n_validation][:n_validation]
    subject = [c for c in train if c not in set(validation)]
    return subject[:n_subject] if n_subject else subject, validation, held_out_ids()[:n_test] if n_test else held_out_ids()


def subject_of(work: Path, clips: list[str], workers: int, rebuild: bool, resegment: bool = False) -> tuple[Subject, dict]:
    """The benchmark subject, built (timed) unless a build of the same clips is cached in ``work``.

    ``resegment`` re-segments a cached subject's footage with the current acoustic models
    (``rewrite.subject.reindex``) and forgets the cached target segmentations.
    """
    directory, stats_path = work / "subject", work / "build.json"
    if not rebuild and stats_path.is_file() and (directory / "subject.json").is_file():
        stats = json.loads(stats_path.read_text())
        if stats["clips"] == clips:
            if resegment:
                print("re-segmenting the cached subject with the current acoustic models ...", flush=True)
                reindex(directory, resegment=True, workers=workers)
                for path in (work / "targets").glob("*.json"):
                    path.unlink()
            return Subject.load(directory), stats
    if directory.exists():
        import shutil
        shutil.rmtree(directory)
    text = transcripts()
    stage_start: dict[str, float] = {}

    def progress(stage: str, fraction: float) -> None:
        stage_start.setdefault(stage, time.perf_counter())

    print(f"building the subject from {len(clips)} clips with {workers} workers ...", flush=True)
    start, load_start = time.perf_counter(), os.getloadavg()[0]
    subject = build([video(c) for c in clips], directory, transcripts=[text[c] for c in clips],
                    progress=progress, workers=workers)
    wall = time.perf_counter() - start
    stages = sorted(stage_start.items(), key=lambda kv: kv[1]) + [("end", start + wall)]
    stats = {"clips": clips, "wall_s": wall, "workers": workers,
             "load_average": [load_start, os.getloadavg()[0]],
             "footage_s": float(sum(v.frames / v.fps for v in subject.videos)), "frames": len(subject.frames),
             "stages_s": {a[0]: b[1] - a[1] for a, b in zip(stages, stages[1:])}}
    stats_path.write_text(json.dumps(stats, indent=1))
    return subject, stats


def timed_build(minutes: float, workers: int) -> dict:
    """Build a throw-away subject from ``minutes`` of GRID footage (any clips: it is only timed)."""
    import shutil
    import tempfile

    from grid_split import all_ids

    text = transcripts()
    clips = all_ids()[: int(round(minutes * 60 / 3.0))]
    with tempfile.TemporaryDirectory(prefix="rewrite-build-", dir=ROOT / "out") as tmp:
        print(f"timing a build of {len(clips)} clips ({minutes:g} min of footage) with {workers} workers ...", flush=True)
        start, load = time.perf_counter(), os.getloadavg()[0]
        subject = build([video(c) for c in clips], Path(tmp) / "subject", transcripts=[text[c] for c in clips],
                        workers=workers)
        wall = time.perf_counter() - start
        footage = float(sum(v.frames / v.fps for v in subject.videos))
        shutil.rmtree(Path(tmp) / "subject")
    return {"clips": len(clips), "footage_s": footage, "wall_s": wall, "workers": workers,
            "load_average": [load, os.getloadavg()[0]]}


def target(work: Path, clip: str) -> tuple[Segmentation, FaceTrack] | None:
    """The clip's segmentation (from its audio and transcript) and its real face track, cached;
    None when the audio stage refuses the clip (it is then left out of the benchmark, and said so)."""
    seg_path, track_path = work / "targets" / f"{clip}.json", work / "real" / f"{clip}.npz"
    seg_path.parent.mkdir(parents=True, exist_ok=True)
    track_path.parent.mkdir(parents=True, exist_ok=True)
    if not seg_path.is_file():
        try:
            segment(video(clip), transcripts()[clip]).write(seg_path)
        except UserError as error:
            print(f"  {clip}: left out, the audio stage refused it ({error})", flush=True)
            return None
    if not track_path.is_file():
        track_video(video(clip)).save(track_path)
    return read(seg_path), FaceTrack.load(track_path)


# ------------------------------------------------------------------------------------ geometry

def reference_mouth(track: FaceTrack) -> np.ndarray:
    """``float32[N, 40, 2]`` mouth landmarks of every frame in reference pixels (via M)."""
    points = track.landmarks[:, MOUTH_POINTS].astype(np.float64)
    homogeneous = np.concatenate([points, np.ones((*points.shape[:2], 1))], axis=2)
    mapped = np.einsum("nij,npj->npi", track.to_reference.astype(np.float64), homogeneous)
    return (mapped[..., :2] / np.where(np.abs(mapped[..., 2:]) > 1e-9, mapped[..., 2:], 1)).astype(np.float32)


def metrics(lip: np.ndarray, mouth: np.ndarray, real: FaceTrack, real_mouth: np.ndarray) -> dict:
    """Correlation of inner lip height, lip-vector error and mouth-landmark error on the real clip's
    frames that have a face."""
    n = min(len(lip), len(real.lip))
    ok = real.present[:n]
    a, b = lip[:n][ok], real.lip[:n][ok]
    r = float(np.corrcoef(a[:, INNER], b[:, INNER])[0, 1]) if a[:, INNER].std() > 0 and b[:, INNER].std() > 0 else 0.0
    return {"r": r, "lip_err": float(np.linalg.norm(a - b, axis=1).mean()),
            "mouth_lm": float(np.linalg.norm(mouth[:n][ok] - real_mouth[:n][ok], axis=2).mean() / REFERENCE_IOD)}


# ------------------------------------------------------------------------------------ methods

class Bench:
    def __init__(self, subject: Subject, seed: int = 0):
        self.subject = subject
        self.tracks = [subject.track(v) for v in range(len(subject.videos))]
        self.mouth = np.concatenate([reference_mouth(t) for t in self.tracks])
        self.footage = subject_footage(subject, self.tracks)
        self.pool = np.flatnonzero(subject.clips.usable)
        self.rng = np.random.default_rng(seed)
        self.fps = self.tracks[0].fps

    def selection(self, method: str, seg: Segmentation, alpha: float):
        if method == "random":
            n = len(phone_timeline(seg))
            return evaluate(self.subject, seg, self.rng.choice(self.pool, n), alpha=alpha)
        if method == "full, paper cost":
            return select(self.subject, seg, alpha=alpha, beta=0.0)
        return select(self.subject, seg, alpha=1.0 if method == "D_p only" else alpha)

    def synthesize(self, method: str, seg: Segmentation, n_frames: int, alpha: float):
        """(lip, mouth landmarks, plan or None, selection or None) of one method."""
        if method == "background":
            chosen = choose_background(self.footage, n_frames, self.fps)
            v = next(i for i, f in enumerate(self.footage) if f is chosen.footage)
            frames = self.subject.videos[v].offset + chosen.frames
            return self.subject.frames.lip[frames], self.mouth[frames], None, None
        chosen = self.selection(method, seg, alpha)
        mouth_plan = plan(self.subject, chosen, seg, self.fps)
        mouth = np.einsum("nk,nkpd->npd", mouth_plan.weights, self.mouth[mouth_plan.sources])
        return mouth_plan.lip, mouth, mouth_plan, chosen


def concatenated(segs: list[Segmentation], seconds: float) -> Segmentation:
    """Segmentations laid end to end (repeating) until ``seconds`` long: a long real-speech target."""
    words, phones, t = [], [], 0.0
    while t < seconds:
        for seg in segs:
            words += [Interval(w.label, w.start + t, w.end + t) for w in seg.words]
            phones += [Interval(p.label, p.start + t, p.end + t) for p in seg.phones]
            t += seg.duration
            if t >= seconds:
                break
    return Segmentation(words, phones, t)


# ------------------------------------------------------------------------------------ report

def table(rows: dict[str, list[dict]], keys=("r", "lip_err", "mouth_lm")) -> str:
    out = ["| method | clips | inner-lip r (mean) | lip-vector error | mouth-landmark error |", "| --- | --- | --- | --- | --- |"]
    for method, items in rows.items():
        if not items:
            continue
        means = [np.mean([m[k] for m in items]) for k in keys]
        out.append(f"| {method} | {len(items)} | {means[0]:.3f} | {means[1]:.4f} | {means[2]:.4f} |")
    return "\n".join(out)


def plot_lips(path: Path, examples: list[tuple[str, np.ndarray, dict[str, np.ndarray], float]]) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(examples), 1, figsize=(9, 2.2 * len(examples)), sharex=True)
    for ax, (clip, real, synth, fps) in zip(np.atleast_1d(axes), examples):
        t = np.arange(len(real)) / fps
        ax.plot(t, real, color="black", lw=2, label="real")
        for method, style in (("full", "-"), ("D_p only", "--"), ("random", ":")):
            n = min(len(real), len(synth[method]))
            r = np.corrcoef(real[:n], synth[method][:n])[0, 1]
            ax.plot(t[:n], synth[method][:n], style, lw=1.4, label=f"{method} (r={r:.2f})")
        ax.set_ylabel("inner lip\nheight (IOD)")
        ax.set_title(f"held-out clip {clip}: \"{transcripts()[clip]}\"", fontsize=9)
        ax.legend(fontsize=7, loc="upper right", ncol=4)
    np.atleast_1d(axes)[-1].set_xlabel("seconds")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_alpha(path: Path, alphas: list[float], validation: list[float], test: list[float], chosen: float) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.4))
    ax.plot(alphas, validation, "o-", label="validation clips (chooses alpha)")
    ax.plot(alphas, test, "s--", label="held-out test clips")
    ax.axvline(chosen, color="grey", lw=1, ls=":")
    ax.set_xlabel("alpha (weight of D_p; 1 - alpha weighs D_s)")
    ax.set_ylabel("mean inner-lip-height r")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ------------------------------------------------------------------------------------ main

def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--subject-clips", type=int, help="training clips in the subject (default: all but validation)")
    parser.add_argument("--validation-clips", type=int, default=40)
    parser.add_argument("--test-clips", type=int, help="held-out clips to dub (default: all 90)")
    parser.add_argument("--render-clips", type=int, default=12, help="test clips also rendered and re-tracked")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--rebuild", action="store_true", help="build the subject again even if cached")
    parser.add_argument("--resegment", action="store_true",
                        help="re-segment the cached subject and targets with the current acoustic models (no re-tracking)")
    parser.add_argument("--time-build", type=float, metavar="MINUTES",
                        help="only time a build of this many minutes of footage (e.g. 45) and exit")
    parser.add_argument("--alphas", default="0,0.1,0.2,0.3,0.4,0.5,0.6,0.7,0.8,0.9,1")
    parser.add_argument("--work", type=Path, default=ROOT / "out" / "bench" / "reconstruct")
    parser.add_argument("--plots", type=Path, default=ROOT / "docs" / "img")
    args = parser.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    args.plots.mkdir(parents=True, exist_ok=True)
    if args.time_build:
        stats = timed_build(args.time_build, args.workers)
        print(f"build of {stats['footage_s'] / 60:.1f} min of footage ({stats['clips']} clips): {stats['wall_s'] / 60:.1f} min wall "
              f"(goal < 15), {stats['workers']} workers, load average "
              f"{stats['load_average'][0]:.1f} -> {stats['load_average'][1]:.1f} on 2 cores")
        (args.work / "build-timing.json").write_text(json.dumps(stats, indent=1))
        return

    subject_clips, validation, test = split(args.subject_clips, args.validation_clips, args.test_clips)
    subject, build_stats = subject_of(args.work, subject_clips, args.workers, args.rebuild, args.resegment)
    start = time.perf_counter()
    Subject.load(subject.root)
    load_s = time.perf_counter() - start
    bench = Bench(subject)
    targets = {clip: target(args.work, clip) for clip in validation + test}
    left_out = sorted(clip for clip, t in targets.items() if t is None)
    validation = [c for c in validation if targets[c] is not None]
    test = [c for c in test if targets[c] is not None]

    # alpha: chosen on the validation clips; the test clips' curve is shown for comparison only
    alphas = [float(a) for a in args.alphas.split(",")]
    curves = {}
    for name, clips in (("validation", validation), ("test", test)):
        curves[name] = []
        for alpha in alphas:
            rs = []
            for clip in clips:
                seg, real = targets[clip]
                lip, mouth, _, _ = bench.synthesize("full", seg, len(real.lip), alpha)
                rs.append(metrics(lip, mouth, real, reference_mouth(real))["r"])
            curves[name].append(float(np.mean(rs)))
    best_alpha = alphas[int(np.argmax(curves["validation"]))]
    alpha = DEFAULT_ALPHA
    print("alpha curve (mean inner-lip r):")
    for a, v, t in zip(alphas, curves["validation"], curves["test"]):
        print(f"  alpha {a:.2f}: validation {v:.3f}  test {t:.3f}")
    print(f"best alpha on validation: {best_alpha}; code default DEFAULT_ALPHA = {alpha}")
    plot_alpha(args.plots / "alpha-curve.png", alphas, curves["validation"], curves["test"], best_alpha)

    # the four methods on the test clips, internal tracks and (first clips) rendered video
    internal = {m: [] for m in METHODS}
    rendered = {m: [] for m in METHODS}
    examples = []
    details = []
    render_dir = args.work / "rendered"
    render_dir.mkdir(exist_ok=True)
    for k, clip in enumerate(test):
        seg, real = targets[clip]
        real_mouth = reference_mouth(real)
        synth_inner = {}
        for method in METHODS:
            lip, mouth, mouth_plan, chosen = bench.synthesize(method, seg, len(real.lip), alpha)
            scores = metrics(lip, mouth, real, real_mouth)
            internal[method].append(scores)
            synth_inner[method] = lip[:, INNER]
            if chosen is not None:
                scores |= {"fallbacks": int(chosen.fallback.sum()), "positions": len(chosen),
                           "d_p": float(chosen.d_p.mean()), "d_s": float(chosen.d_s.mean())}
            details.append({"clip": clip, "method": method} | scores)
            if k < args.render_clips:
                if mouth_plan is None:  # the background is shown unchanged: its track is the rendered one
                    rendered[method].append(metrics(lip, mouth, real, real_mouth))
                    continue
                out = render_dir / f"{clip}-{method.replace(' ', '_')}.mp4"
                render(subject, mouth_plan, video(clip), out)
                retracked = track_video(out)
                rendered[method].append(metrics(retracked.lip, reference_mouth(retracked), real, real_mouth))
        if len(examples) < 4:
            examples.append((clip, real.lip[:, INNER], synth_inner, real.fps))
        print(f"  {clip}: " + "  ".join(f"{m} r={internal[m][-1]['r']:.2f}" for m in METHODS), flush=True)
    plot_lips(args.plots / "reconstruct-lip.png", examples)

    # speed: selection + alignment of long real-speech targets
    segs = [targets[c][0] for c in test]
    speed = {}
    for seconds in (30.0, 60.0, 120.0):
        long_seg = concatenated(segs, seconds)
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            chosen = select(subject, long_seg, alpha=alpha)
            plan(subject, chosen, long_seg, 25.0)
            times.append(time.perf_counter() - t0)
        speed[seconds] = {"audio_s": long_seg.duration, "seconds": float(np.median(times)), "positions": len(chosen)}

    print()
    print(f"subject: {len(subject.videos)} clips, {build_stats['footage_s'] / 60:.1f} min of footage, "
          f"{len(subject.clips)} triphone clips ({int(subject.clips.usable.sum())} usable); load {load_s * 1000:.0f} ms")
    build_45 = build_stats["wall_s"] * 45 * 60 / build_stats["footage_s"]
    print(f"build: {build_stats['wall_s']:.0f} s wall with {build_stats['workers']} workers "
          f"({build_stats['footage_s'] / build_stats['wall_s']:.2f}x real time; stages "
          + ", ".join(f"{k} {v:.0f} s" for k, v in build_stats["stages_s"].items())
          + f"); extrapolated to 45 min of footage: {build_45 / 60:.1f} min (goal < 15)")
    if "load_average" in build_stats:
        print(f"  load average {build_stats['load_average'][0]:.1f} -> {build_stats['load_average'][1]:.1f} on 2 cores")
    for seconds, s in speed.items():
        print(f"select + align {s['audio_s']:.0f} s of audio ({s['positions']} phones): {s['seconds'] * 1000:.0f} ms "
              f"({s['audio_s'] / s['seconds']:.0f}x real time)")
    if left_out:
        print(f"clips left out (the audio stage refused them): {', '.join(left_out)}")
    print(f"\nheld-out test clips, alpha = {alpha} (internal lip tracks):")
    print(table(internal))
    print(f"\nrendered through rewrite.composite and re-tracked ({args.render_clips} clips):")
    print(table(rendered))
    (args.work / "results.json").write_text(json.dumps({
        "alpha": alpha, "best_alpha_validation": best_alpha, "left_out": left_out, "alphas": alphas, "curves": curves,
        "build": build_stats | {"extrapolated_45min_s": build_45}, "load_s": load_s,
        "speed": {str(k): v for k, v in speed.items()}, "details": details,
        "rendered": {m: v for m, v in rendered.items()},
    }, indent=1))


if __name__ == "__main__":
    main()
