"""Reconstruction benchmark: does the selected and time-aligned mouth move like the real one?

A subject is built from the GRID s1 training clips (``bench/grid_split.py``) minus 40 validation
clips. Each held-out test clip is then dubbed with its *own* real audio and transcript onto that
subject (which never saw the clip), and the synthesized lip track is compared with the clip's real
one, on the frames where the real clip has a face:

- ``r``: Pearson correlation of the inner lip height over the clip;
- ``lip err``: mean Euclidean error of the 4-element lip vector (inter-ocular distances);
- ``mouth lm``: mean distance of the 40 mouth landmarks in reference space, divided by the
  reference inter-ocular distance;
- ``xfade``: cross-fade mismatch, the mean absolute difference (grey levels) between the two
  mouth images a cross-fade blends, weighted by the blend weight and averaged over all output
  frames: how much of a double mouth the video shows where one clip fades into the next (what
  D_s is there to prevent; the lip metrics cannot see it, since a blend of two lip shapes is
  itself a plausible lip shape).

Methods, in the same run on the same clips (docs/selection.md explains the terms):

- ``background``: the unchanged background footage the compositor would pick (no lip sync);
- ``random``: a random usable clip per target phone, with the same time alignment;
- ``D_p only``: ``alpha = 1``, ``beta = gamma = 0``: the phoneme context alone;
- ``paper cost``: ``alpha * D_p + (1 - alpha) * D_s`` (``beta = gamma = 0``) at its own
  validation-best alpha;
- ``full - D_c``: the previous release (``alpha 0.95``, ``beta 0.2``, no consensus term);
- ``full - D_s``: the shipped per-clip cost alone (``alpha = 1``): no lip-shape continuity;
- ``full``: the shipped selection (``DEFAULT_ALPHA``, ``DEFAULT_BETA``, ``DEFAULT_GAMMA``).

Each mean comes with a 95 % bootstrap interval over clips, and ``full`` is compared with every
other method clip by clip (mean paired difference with its 95 % bootstrap interval, and the share
of clips where ``full`` is better).

Validation (everything chosen here is chosen on it, never on the test clips): the 40 validation
clips plus ``--loo-clips`` training clips of the subject, each dubbed with the clips of its *own*
video left out of the subject. The alpha curve on it (``--alphas``, at ``DEFAULT_GAMMA``) chooses
``DEFAULT_ALPHA`` by the one-standard-error rule: the smallest alpha (the most weight on
lip-shape continuity) whose mean validation r lies within one standard error (paired, over
validation clips) of the best alpha's. The gamma curve (``--gammas``, at ``DEFAULT_ALPHA``)
chooses ``DEFAULT_GAMMA`` by the same rule: the smallest gamma (the cost closest to the paper's)
within one standard error of the best. The defaults are right when each curve chooses the other's
default (a fixed point, checked by the printout). ``--consensus`` compares numbers of clips in the
consensus (``CONSENSUS_CLIPS``; no direction is simpler there, so the default stays unless another
count beats it by more than one standard error). The test clips' curves are shown for
comparison only.

``--variants`` only compares the shipped selection and time alignment with the variants of
:data:`VARIANTS` (each undoes one rule of the code) on the same validation and test clips, clip by
clip, and exits; a variant is chosen on the validation clips only, and only if it beats the
shipped code by more than one paired standard error.

The first ``--render-clips`` test clips are also rendered through ``rewrite.composite.render`` and
the output videos tracked again with ``rewrite.face.track_video`` (the same tracker), so the table
has figures for what users see, too.

Speed: the subject build's wall time (or ``--time-build MINUTES`` for a timed throw-away build),
loading the subject, selection + time alignment of concatenated held-out segmentations of 30, 60
and 120 s, and dub start-up (everything before the first frame is composited: the subject's face
tracks for the mouths and the background choice) from the subject's frame table against reading
every video's track file as before format version 2, side by side.

    python -m bench.reconstruct [--test-clips N] [--loo-clips 200]
        [--render-clips 6] [--alphas ...] [--gammas ...] [--consensus ...] [--variants] [--workers 2] [--rebuild]
        [--mouth-cache-mb 1024] [--work out/bench/reconstruct] [--plots docs/img] [--json PATH]

The cross-fade mismatch of every score needs the mouth images of the frames it blends; they are
decoded from the subject's mouth store once per run and kept (:class:`MouthCache`, at most
``--mouth-cache-mb``; 0 decodes them for every score, as before the cache).

Figures go to ``bench/results/reconstruct.json`` (``reconstruct-build.json`` with ``--time-build``,
``reconstruct-small-subjects.json`` with ``--small-subjects``, ``reconstruct-variants.json`` with
``--variants``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from collections import OrderedDict
from pathlib import Path

import numpy as np

from bench.common import add_json_option, cpu_seconds, save
from bench.grid_split import GRID_DIR, held_out_ids, train_ids
from rewrite.audio import segment
from rewrite.audio.segmentation import Interval, Segmentation, read
from rewrite.composite import render
from rewrite.composite.render import choose_background, subject_footage, subject_library
from rewrite.errors import Canceled, SubjectError, UserError
from rewrite.face import FaceTrack, track_video
from rewrite.face.lips import MOUTH_POINTS
from rewrite.face.reference import REFERENCE_IOD
from rewrite.select import CONSENSUS_CLIPS, DEFAULT_ALPHA, DEFAULT_BETA, DEFAULT_GAMMA, evaluate, select
from rewrite.subject import Subject, build, reindex
from rewrite.subject.clips import phone_timeline
from rewrite.timing import MouthPlan, plan

ROOT = Path(__file__).resolve().parents[1]
INNER = 2  # index of the inner lip height in the lip vector
METRICS = ("r", "lip_err", "mouth_lm", "xfade")
BETTER = {"r": 1, "lip_err": -1, "mouth_lm": -1, "xfade": -1}  # sign of "better"
PREVIOUS_RELEASE = {"alpha": 0.95, "beta": 0.2, "gamma": 0.0}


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
    (``rewrite.subject.reindex``) and forgets the cached target segmentations. A cached subject of
    an older format version is re-indexed (no tracking).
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
            try:
                return Subject.load(directory), stats
            except SubjectError as error:
                print(f"re-indexing the cached subject ({error})", flush=True)
                return reindex(directory, workers=workers), stats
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
    """Build a throw-away subject from ``minutes`` of GRID footage (any clips: it is only timed).

    Wall time, and CPU time when ``workers`` is 1 (the build then runs in this process; worker
    processes come from a forkserver, whose CPU time this process cannot see); both extrapolated
    linearly to 45 minutes of footage, the CPU time spread over 2 cores (the build's two workers)."""
    import shutil
    import tempfile

    from bench.grid_split import all_ids

    text = transcripts()
    clips = all_ids()[: int(round(minutes * 60 / 3.0))]
    (ROOT / "out").mkdir(exist_ok=True)  # a fresh checkout has none
    with tempfile.TemporaryDirectory(prefix="rewrite-build-", dir=ROOT / "out") as tmp:
        print(f"timing a build of {len(clips)} clips ({minutes:g} min of footage) with {workers} workers ...", flush=True)
        start, load, cpu = time.perf_counter(), os.getloadavg()[0], cpu_seconds()
        subject = build([video(c) for c in clips], Path(tmp) / "subject", transcripts=[text[c] for c in clips],
                        workers=workers)
        wall, cpu = time.perf_counter() - start, cpu_seconds() - cpu
        footage = float(sum(v.frames / v.fps for v in subject.videos))
        frames = int(sum(v.frames for v in subject.videos))
        shutil.rmtree(Path(tmp) / "subject")
    scale = 45 * 60 / footage
    stats = {"clips": len(clips), "footage_s": footage, "frames": frames, "wall_s": wall, "workers": workers,
             "extrapolated_45min_wall_s": wall * scale, "load_average": [load, os.getloadavg()[0]]}
    if workers == 1:
        stats |= {"cpu_s": cpu, "frames_per_cpu_s": frames / cpu, "extrapolated_45min_cpu_s": cpu * scale,
                  "extrapolated_45min_on_2_cores_s": cpu * scale / 2}
    return stats


@dataclasses.dataclass(frozen=True)
class Target:
    """A clip to reconstruct: its segmentation, its real face track and the subject to dub it from."""

    name: str
    segmentation: Segmentation
    real: FaceTrack
    subject: Subject


def held_out_target(work: Path, clip: str, subject: Subject) -> Target | None:
    """A clip outside the subject: its segmentation (from its audio and transcript) and its real face
    track, cached; None when the audio stage refuses the clip (it is then left out, and said so)."""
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
    return Target(clip, read(seg_path), FaceTrack.load(track_path), subject)


def without_video(subject: Subject, v: int) -> Subject:
    """The subject with video ``v``'s clips made unusable: a training clip becomes a clip it never saw."""
    clips = subject.clips
    return dataclasses.replace(subject, clips=dataclasses.replace(clips, usable=clips.usable & (clips.video != v)))


def only_videos(subject: Subject, videos: np.ndarray) -> Subject:
    """The subject with only the clips of ``videos`` usable: a small subject without a new build."""
    clips = subject.clips
    return dataclasses.replace(subject, clips=dataclasses.replace(clips, usable=clips.usable & np.isin(clips.video, videos)))


def leave_one_out_targets(subject: Subject, n: int, seed: int = 1) -> list[Target]:
    """``n`` training clips of the subject, each to be dubbed from the subject without its own video."""
    chosen = np.random.default_rng(seed).choice(len(subject.videos), size=min(n, len(subject.videos)), replace=False)
    return [Target(subject.videos[v].id, subject.segmentation(int(v)), subject.track(int(v)), without_video(subject, int(v)))
            for v in chosen]


# ------------------------------------------------------------------------------------ geometry

def reference_mouth(landmarks: np.ndarray, to_reference: np.ndarray) -> np.ndarray:
    """``float32[N, 40, 2]`` mouth landmarks of every frame in reference pixels (via M), from a face
    track's ``landmarks[N, 468, 2]`` and ``to_reference[N, 3, 3]``."""
    points = np.asarray(landmarks[:, MOUTH_POINTS], dtype=np.float64)
    homogeneous = np.concatenate([points, np.ones((*points.shape[:2], 1))], axis=2)
    mapped = np.einsum("nij,npj->npi", np.asarray(to_reference, dtype=np.float64), homogeneous)
    return (mapped[..., :2] / np.where(np.abs(mapped[..., 2:]) > 1e-9, mapped[..., 2:], 1)).astype(np.float32)


def lip_metrics(lip: np.ndarray, real: FaceTrack) -> dict:
    """Correlation of inner lip height, lip-vector error and the inner lip height's standard
    deviation over the real one's (below 1: the dub articulates less) on the real clip's frames
    that have a face."""
    n = min(len(lip), len(real.lip))
    ok = real.present[:n]
    a, b = lip[:n][ok], real.lip[:n][ok]
    r = float(np.corrcoef(a[:, INNER], b[:, INNER])[0, 1]) if a[:, INNER].std() > 0 and b[:, INNER].std() > 0 else 0.0
    return {"r": r, "lip_err": float(np.linalg.norm(a - b, axis=1).mean()),
            "std_ratio": float(a[:, INNER].std() / max(b[:, INNER].std(), 1e-9))}


def metrics(lip: np.ndarray, mouth: np.ndarray, real: FaceTrack) -> dict:
    """:func:`lip_metrics` and the mouth-landmark error."""
    n = min(len(lip), len(real.lip))
    ok = real.present[:n]
    real_mouth = reference_mouth(real.landmarks[:n], real.to_reference[:n])[ok]
    return lip_metrics(lip, real) | {
        "mouth_lm": float(np.linalg.norm(mouth[:n][ok] - real_mouth, axis=2).mean() / REFERENCE_IOD)}


MOUTH_CACHE_MB = 1024
"""Default memory for :class:`MouthCache` (about 18 000 mouth images of ``MOUTH_SIZE``)."""


class MouthCache:
    """A subject's pose-normalised mouth images (:meth:`Subject.mouth_images`) by global frame,
    decoded once per run and kept, least recently used out first, within ``max_bytes``.

    Why: every score's cross-fade mismatch needs the mouth images of the frames it blends, and
    decoding them from the mouth store (seek, decode a GOP, warp) was most of a score's time;
    the curves score the same targets again and again, and popular clips recur across targets.
    The images are the same ones :meth:`Subject.mouth_images` returns, so scores are unchanged.
    The subjects a benchmark derives from one (``without_video``, ``only_videos``) share its
    frames and store, so one cache serves them all.
    """

    def __init__(self, subject: Subject, max_bytes: int = MOUTH_CACHE_MB << 20) -> None:
        self.subject = subject
        self.max_bytes = max_bytes
        self._images: OrderedDict[int, np.ndarray] = OrderedDict()
        self._bytes = 0
        self.hits = self.misses = 0

    def images(self, frames: np.ndarray) -> np.ndarray:
        """``uint8[..., H, W, 3]`` mouth images of global ``frames`` ``int[...]``."""
        frames = np.asarray(frames, dtype=np.int64)
        unique, inverse = np.unique(frames, return_inverse=True)
        found = {f: self._images.get(f) for f in unique.tolist()}
        missing = np.array([f for f, image in found.items() if image is None], dtype=np.int64)
        self.hits += len(unique) - len(missing)
        self.misses += len(missing)
        for f in found:
            if found[f] is not None:
                self._images.move_to_end(f)
        if len(missing):
            for f, image in zip(missing.tolist(), self.subject.mouth_images(missing)):
                found[f] = image
                self._images[f] = image
                self._bytes += image.nbytes
            while self._bytes > self.max_bytes and self._images:
                self._bytes -= self._images.popitem(last=False)[1].nbytes
        stacked = np.stack([found[f] for f in unique.tolist()])
        return stacked[inverse.reshape(frames.shape)]


def crossfade_mismatch(mouths: MouthCache, mouth_plan: MouthPlan) -> float:
    """Mean over output frames of the neighbour's blend weight times the mean absolute difference
    (grey levels) of the two clips' mouth images it is blended with, each image less its mean
    colour (the compositor matches colour; what it cannot hide is two mouth shapes at once)."""
    weights = mouth_plan.weights.astype(np.float64)
    own, near = weights[:, :2].sum(axis=1), weights[:, 2:].sum(axis=1)
    rows = np.flatnonzero(near > 0)
    if len(rows) == 0:
        return 0.0
    images = mouths.images(mouth_plan.sources[rows]).astype(np.float32)  # (n, 4, H, W, 3)
    w = (weights[rows] / np.where(np.arange(4) < 2, own[rows, None], near[rows, None])).astype(np.float32)
    centre = np.einsum("nk,nkhwc->nhwc", w[:, :2], images[:, :2])
    neighbour = np.einsum("nk,nkhwc->nhwc", w[:, 2:], images[:, 2:])
    difference = (centre - centre.mean(axis=(1, 2), keepdims=True)) - (neighbour - neighbour.mean(axis=(1, 2), keepdims=True))
    return float((near[rows] * np.abs(difference).mean(axis=(1, 2, 3))).sum() / len(weights))


# ------------------------------------------------------------------------------------ methods

class Bench:
    def __init__(self, subject: Subject, paper_alpha: float, seed: int = 0,
                 mouth_cache_bytes: int = MOUTH_CACHE_MB << 20):
        self.subject = subject
        self.mouths = MouthCache(subject, mouth_cache_bytes)
        self.mouth = reference_mouth(subject.landmarks, subject.frames.to_reference)
        self.footage = subject_footage(subject, [subject.track(v) for v in range(len(subject.videos))])
        self.rng = np.random.default_rng(seed)
        self.fps = subject.videos[0].fps
        self.methods: dict[str, dict | None] = {
            "background": None, "random": None,
            "D_p only": {"alpha": 1.0, "beta": 0.0, "gamma": 0.0},
            "paper cost": {"alpha": paper_alpha, "beta": 0.0, "gamma": 0.0},
            "full - D_c": dict(PREVIOUS_RELEASE),
            "full - D_s": {"alpha": 1.0},
            "full": {},
        }

    def selection(self, method: str, target: Target, **weights):
        if method == "random":
            pool = np.flatnonzero(target.subject.clips.usable)
            return evaluate(target.subject, target.segmentation, self.rng.choice(pool, len(phone_timeline(target.segmentation))))
        return select(target.subject, target.segmentation, **(self.methods.get(method) or {}) | weights)

    def synthesize(self, method: str, target: Target, timing: dict | None = None,
                   **weights) -> tuple[np.ndarray, np.ndarray, MouthPlan | None]:
        """(lip track, mouth landmarks, plan or None) of one method; ``timing``: keywords of
        :func:`rewrite.timing.plan`, ``weights``: of :func:`rewrite.select.select`."""
        if method == "background":
            chosen = choose_background(self.footage, len(target.real.lip), self.fps)
            v = next(i for i, f in enumerate(self.footage) if f is chosen.footage)
            frames = self.subject.videos[v].offset + chosen.frames
            return self.subject.frames.lip[frames], self.mouth[frames], None
        mouth_plan = plan(target.subject, self.selection(method, target, **weights), target.segmentation, self.fps,
                          **(timing or {}))
        mouth = np.einsum("nk,nkpd->npd", mouth_plan.weights, self.mouth[mouth_plan.sources])
        return mouth_plan.lip, mouth, mouth_plan

    def score(self, method: str, target: Target, timing: dict | None = None, **weights) -> dict:
        lip, mouth, mouth_plan = self.synthesize(method, target, timing, **weights)
        xfade = crossfade_mismatch(self.mouths, mouth_plan) if mouth_plan is not None else 0.0
        return metrics(lip, mouth, target.real) | {"xfade": xfade}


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


# ------------------------------------------------------------------------------------ statistics

def bootstrap_mean(values: np.ndarray, resamples: int = 2000, seed: int = 0) -> tuple[float, float, float]:
    """Mean and its 95 % bootstrap interval over clips."""
    values = np.asarray(values, dtype=np.float64)
    rng = np.random.default_rng(seed)
    means = values[rng.integers(0, len(values), (resamples, len(values)))].mean(axis=1)
    return float(values.mean()), float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def paired(full: np.ndarray, other: np.ndarray, better: int) -> dict:
    """``full - other`` clip by clip: mean, 95 % bootstrap interval, share of clips where full is better."""
    diff = np.asarray(full, dtype=np.float64) - np.asarray(other, dtype=np.float64)
    mean, low, high = bootstrap_mean(diff)
    return {"mean": mean, "low": low, "high": high, "win": float(np.mean(better * diff > 0)),
            "ties": float(np.mean(diff == 0))}


def one_se_choice(values: list[float], per_clip: np.ndarray) -> tuple[float, float, np.ndarray]:
    """The one-standard-error rule on ``per_clip[value, clip]`` validation r: the best value, the
    chosen one (the smallest within one paired standard error of the best: for alpha the most
    weight on D_s, which the lip metrics cannot see; for gamma the cost closest to the paper's)
    and each value's standard error against the best."""
    means = per_clip.mean(axis=1)
    best = int(np.argmax(means))
    diff = per_clip - per_clip[best]
    se = diff.std(axis=1, ddof=1) / np.sqrt(per_clip.shape[1])
    within = [i for i in range(len(values)) if means[i] >= means[best] - se[i]]
    return values[best], min(values[i] for i in within), se


# ------------------------------------------------------------------------------------ report

def table(rows: dict[str, list[dict]], keys=METRICS) -> str:
    names = {"r": "inner-lip r", "lip_err": "lip-vector error", "mouth_lm": "mouth-landmark error",
             "xfade": "cross-fade mismatch"}
    out = ["| method | clips | " + " | ".join(names[k] for k in keys) + " |", "| --- | ---: |" + " ---: |" * len(keys)]
    digits = {"r": 3, "lip_err": 4, "mouth_lm": 4, "xfade": 2}
    for method, items in rows.items():
        if not items:
            continue
        cells = []
        for k in keys:
            mean, low, high = bootstrap_mean([m[k] for m in items])
            d = digits[k]
            cells.append(f"{mean:.{d}f} [{low:.{d}f}, {high:.{d}f}]")
        out.append(f"| {method} | {len(items)} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def paired_table(rows: dict[str, list[dict]], keys=METRICS) -> str:
    out = ["| full against | " + " | ".join(f"{k}: diff [95 %], full better" for k in keys) + " |",
           "| --- |" + " ---: |" * len(keys)]
    digits = {"r": 4, "lip_err": 5, "mouth_lm": 5, "xfade": 3}
    for method, items in rows.items():
        if method == "full" or not items:
            continue
        cells = []
        for k in keys:
            p = paired([m[k] for m in rows["full"]], [m[k] for m in items], BETTER[k])
            d = digits[k]
            cells.append(f"{p['mean']:+.{d}f} [{p['low']:+.{d}f}, {p['high']:+.{d}f}], {100 * p['win']:.0f} %")
        out.append(f"| {method} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def plot_lips(path: Path, examples: list[tuple[str, np.ndarray, dict[str, np.ndarray], float]]) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(examples), 1, figsize=(9, 2.2 * len(examples)), sharex=True)
    for ax, (clip, real, synth, fps) in zip(np.atleast_1d(axes), examples):
        t = np.arange(len(real)) / fps
        ax.plot(t, real, color="black", lw=2, label="real")
        for method, style in (("full", "-"), ("full - D_s", "--"), ("D_p only", ":")):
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


def plot_curve(path: Path, weight: str, values: list[float], curves: dict, chosen: float, best: float,
               xlabel: str) -> None:
    """Validation r (with its paired standard error against the best value) and cross-fade
    mismatch against one weight; the test clips' r for comparison (and the paper cost's, if given)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = np.arange(len(values))  # the values crowd (alpha near 1): equal spacing, labelled
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 5.4), sharex=True)
    top.errorbar(x, curves["validation_r"], yerr=curves["validation_se"], fmt="o-", capsize=3,
                 label=f"validation ({curves['validation_clips']} clips; bars: paired SE against the best)")
    top.plot(x, curves["test_r"], "s--", label=f"held-out test ({curves['test_clips']} clips, not used to choose)")
    if "paper_r" in curves:
        top.plot(x, curves["paper_r"], "^:", color="grey", label="paper cost (beta = gamma = 0), validation")
    top.set_ylabel("mean inner-lip r")
    top.legend(fontsize=7, loc="best")  # where it covers the fewest points
    bottom.plot(x, curves["validation_xfade"], "o-", label="validation")
    bottom.plot(x, curves["test_xfade"], "s--", label="held-out test")
    bottom.set_ylabel("cross-fade mismatch\n(grey levels)")
    bottom.set_xticks(x, [f"{v:g}" for v in values])
    bottom.set_xlabel(xlabel)
    bottom.legend(fontsize=7)
    for ax in (top, bottom):
        ax.axvline(values.index(chosen), color="green", lw=1, ls=":")
        ax.axvline(values.index(best), color="grey", lw=1, ls=":")
        ax.grid(alpha=0.3)
    top.set_title(f"{weight} chosen on validation: {chosen:g} (one-SE rule; best mean r at {best:g})", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ------------------------------------------------------------------------------------ speed

def startup(subject: Subject, target: Target, audio: Path, repeats: int = 3) -> dict:
    """Dub start-up in seconds: everything before the first frame is composited.

    ``frame table``: :func:`rewrite.composite.render` itself (subject load included) up to its
    first frame, with the face tracks served by the subject's frame table; ``track files``: the
    same preparation (tracks, mouth library, background choice) reading every video's track file,
    as the renderer did before format version 2. Alternated, ``repeats`` times each.
    """
    mouth_plan = plan(subject, select(subject, target.segmentation), target.segmentation, subject.videos[0].fps)

    def stop(stage: str, fraction: float) -> None:
        if stage == "render" and fraction == 0.0:
            raise Canceled("measured up to the first frame")

    def frame_table() -> None:
        try:
            render(Subject.load(subject.root), mouth_plan, audio, ROOT / "out" / "startup.mp4", progress=stop)
        except Canceled:
            pass

    def track_files() -> None:
        loaded = Subject.load(subject.root)
        tracks = [FaceTrack.load(loaded.path(v.track)) for v in loaded.videos]
        subject_library(loaded, tracks, mouth_plan.sources)
        choose_background(subject_footage(loaded, tracks), len(mouth_plan), mouth_plan.fps)

    times: dict[str, list[float]] = {"frame table": [], "track files": []}
    for _ in range(repeats):
        for name, run in (("frame table", frame_table), ("track files", track_files)):
            start = time.perf_counter()
            run()
            times[name].append(time.perf_counter() - start)
    return {name: float(np.median(values)) for name, values in times.items()}


def selection_speed(subject: Subject, segs: list[Segmentation]) -> dict:
    """Median of 3 of selection + time alignment of long real-speech targets, wall and CPU time
    (the CPU time says what the wall time would be on an idle core of this machine)."""
    speed = {}
    for seconds in (30.0, 60.0, 120.0):
        long_seg = concatenated(segs, seconds)
        wall, cpu = [], []
        for _ in range(3):
            t0, c0 = time.perf_counter(), time.process_time()
            chosen = select(subject, long_seg)
            plan(subject, chosen, long_seg, 25.0)
            wall.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        speed[seconds] = {"audio_s": long_seg.duration, "seconds": float(np.median(wall)),
                          "cpu_seconds": float(np.median(cpu)), "positions": len(chosen)}
    return speed


# ------------------------------------------------------------------------------------ small subjects

CONSENSUS_VARIANTS = {
    "gamma 0": {"gamma": 0.0},
    "consensus of all 32 (gamma 0.1)": {"gamma": 0.1, "margin": 1.0},
    "full (best fit class)": {},
}
"""The consensus term compared on small subjects: none, the previous release's (the mean of the 32
best-ranked clips, whatever their context) and the shipped one (``CONSENSUS_MARGIN``)."""


def small_subject_comparison(subject: Subject, held: list[Target], sizes: list[int], seeds: int,
                             others: int) -> dict:
    """Validation lip metrics of :data:`CONSENSUS_VARIANTS` on subjects of ``sizes`` clips.

    Each small subject is ``seeds`` random draws of the big subject's videos (only their clips
    usable); it is validated on the 40 validation clips plus ``others`` random subject videos it
    does not hold. A size at least the big subject's is the big subject with its usual validation
    (the 40 clips and ``others`` leave-own-video-out clips). Returns the per-clip metrics by size
    and variant.
    """
    fps = subject.videos[0].fps
    out: dict[int, dict[str, list[dict]]] = {}
    for size in sizes:
        out[size] = {name: [] for name in CONSENSUS_VARIANTS}
        for seed in range(seeds if size < len(subject.videos) else 1):
            if size >= len(subject.videos):
                targets = held + leave_one_out_targets(subject, others)
            else:
                rng = np.random.default_rng(100 + seed)
                videos = rng.choice(len(subject.videos), size=size, replace=False)
                small = only_videos(subject, videos)
                rest = rng.choice(np.setdiff1d(np.arange(len(subject.videos)), videos), size=others, replace=False)
                targets = [dataclasses.replace(t, subject=small) for t in held] + [
                    Target(subject.videos[v].id, subject.segmentation(int(v)), subject.track(int(v)), small) for v in rest]
            for name, weights in CONSENSUS_VARIANTS.items():
                for t in targets:
                    mouth_plan = plan(t.subject, select(t.subject, t.segmentation, **weights), t.segmentation, fps)
                    out[size][name].append(lip_metrics(mouth_plan.lip, t.real))
    return out


def print_small_subjects(results: dict) -> None:
    keys = ("r", "lip_err", "std_ratio")
    print("consensus term by subject size (validation clips; internal lip tracks), mean and, against "
          "the previous consensus of all 32, mean paired difference [95 %] and share of clips better:")
    print("| subject clips | variant | clips | inner-lip r | lip-vector error | inner std / real | "
          "r vs all 32 | error vs all 32 |")
    print("| ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for size, by_variant in results.items():
        previous = by_variant["consensus of all 32 (gamma 0.1)"]
        for name, rows in by_variant.items():
            means = [np.mean([m[k] for m in rows]) for k in keys]
            cells = ["(reference)", "(reference)"] if rows is previous else []
            for k, d in (("r", 4), ("lip_err", 5)) if rows is not previous else ():
                p = paired([m[k] for m in rows], [m[k] for m in previous], BETTER[k])
                cells.append(f"{p['mean']:+.{d}f} [{p['low']:+.{d}f}, {p['high']:+.{d}f}], {100 * p['win']:.0f} %")
            print(f"| {size} | {name} | {len(rows)} | {means[0]:.4f} | {means[1]:.4f} | {means[2]:.3f} | " + " | ".join(cells) + " |")


# ------------------------------------------------------------------------------------ variants

VARIANTS: dict[str, tuple[dict, dict]] = {
    "shipped": ({}, {}),
    "exact context alone": ({"exact_run": 1}, {}),
    "fit-class consensus": ({"exact_run": None}, {}),
    "no registered cut": ({}, {"registered": None}),
    "fit-class consensus, no registered cut": ({"exact_run": None}, {"registered": None}),
}
"""The shipped selection and time alignment against the rules that reach the lip metrics, each
undone (decisions/2026-12-17-reconstruction-r.md, -paired.md): the consensus of the renditions of
the exact five-phone context alone wherever the subject has them (``exact_run=1``, the rule of
d14d3b0), of the best fit class always (``exact_run=None``, the rule of 2026-12-12), and
cross-fades never cut (``registered=None``). Each is (keywords of :func:`rewrite.select.select`,
keywords of :func:`rewrite.timing.plan`) on top of ``full``."""


def variant_comparison(bench: Bench, validation: list[Target], test: list[Target]) -> dict:
    """The scores (:meth:`Bench.score` of ``full``) of every :data:`VARIANTS` entry on the same
    validation and test targets: ``{variant: {"validation": [...], "test": [...]}}``."""
    return {name: {split: [bench.score("full", t, timing, **weights) for t in targets]
                   for split, targets in (("validation", validation), ("test", test))}
            for name, (weights, timing) in VARIANTS.items()}


def chosen_variant(results: dict) -> tuple[str, str, dict]:
    """The variant of best mean validation r, the one chosen (the shipped one unless the best beats
    it by more than the paired standard error of their difference), and every variant's standard
    error against the best."""
    names = list(results)
    per_clip = np.array([[m["r"] for m in results[n]["validation"]] for n in names])
    best, _, se = one_se_choice(list(range(len(names))), per_clip)
    means, shipped = per_clip.mean(axis=1), names.index("shipped")
    chosen = best if means[best] - means[shipped] > se[shipped] else shipped
    return names[best], names[chosen], dict(zip(names, se.tolist()))


def print_variants(results: dict) -> None:
    """Per split: every variant's mean and, against the shipped one, the paired difference."""
    for split in ("validation", "test"):
        shipped = results["shipped"][split]
        print(f"\n{split} clips (internal lip tracks), mean [95 %] and, against the shipped code, "
              "mean paired difference [95 %] and share of clips better:")
        print("| variant | clips | inner-lip r | lip-vector error | cross-fade mismatch | r vs shipped | "
              "lip error vs shipped | mismatch vs shipped |")
        print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
        for name, by_split in results.items():
            rows = by_split[split]
            cells = []
            for k, d in (("r", 3), ("lip_err", 4), ("xfade", 2)):
                mean, low, high = bootstrap_mean([m[k] for m in rows])
                cells.append(f"{mean:.{d}f} [{low:.{d}f}, {high:.{d}f}]")
            for k, d in (("r", 4), ("lip_err", 5), ("xfade", 3)):
                if rows is shipped:
                    cells.append("(reference)")
                    continue
                p = paired([m[k] for m in rows], [m[k] for m in shipped], BETTER[k])
                cells.append(f"{p['mean']:+.{d}f} [{p['low']:+.{d}f}, {p['high']:+.{d}f}], {100 * p['win']:.0f} %")
            print(f"| {name} | {len(rows)} | " + " | ".join(cells) + " |")


# ------------------------------------------------------------------------------------ main

def curve(bench: Bench, weight: str, values: list[float], validation: list[Target], test: list[Target]) -> dict:
    """Per value of one weight of the full cost (the others at their defaults): validation and
    test r and cross-fade mismatch, and the per-clip validation r (for the standard errors)."""
    def run(targets: list[Target], **weights) -> np.ndarray:
        return np.array([[bench.score("full", t, **weights)[k] for k in ("r", "xfade")] for t in targets])

    val = np.stack([run(validation, **{weight: v}) for v in values])  # (value, clip, 2)
    test_scores = np.stack([run(test, **{weight: v}) for v in values])
    return {"per_clip_r": val[..., 0], "validation_r": val[..., 0].mean(axis=1).tolist(),
            "validation_xfade": val[..., 1].mean(axis=1).tolist(),
            "test_r": test_scores[..., 0].mean(axis=1).tolist(), "test_xfade": test_scores[..., 1].mean(axis=1).tolist(),
            "validation_clips": len(validation), "test_clips": len(test)}


def chosen_on_validation(name: str, values: list[float], curves: dict, default: float, *,
                         keep_default: bool = False) -> tuple[float, float]:
    """Apply the one-SE rule to a curve, print it, and return (best, chosen) value.

    ``keep_default``: the rule for a setting with no simpler direction (the consensus count):
    the default stays unless the best value beats it by more than the default's standard error.
    """
    best, chosen, se = one_se_choice(values, curves.pop("per_clip_r"))
    curves["validation_se"] = se.tolist()
    rule = "one-SE choice"
    if keep_default:
        rule = "choice (the default unless beaten by more than one SE)"
        at = values.index(default) if default in values else None
        r = curves["validation_r"]
        chosen = default if at is not None and r[values.index(best)] - r[at] <= se[at] else best
    print(f"{name} curve (mean inner-lip r; cross-fade mismatch):")
    for i, v in enumerate(values):
        paper = f" | paper cost validation r {curves['paper_r'][i]:.4f}" if "paper_r" in curves else ""
        print(f"  {name} {v:<6g} validation r {curves['validation_r'][i]:.4f} (SE vs best {se[i]:.4f}) "
              f"xfade {curves['validation_xfade'][i]:.2f} | test r {curves['test_r'][i]:.4f} "
              f"xfade {curves['test_xfade'][i]:.2f}{paper}")
    print(f"validation: best {name} {best:g}, {rule} {chosen:g}; code default {default:g}")
    return best, chosen


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--subject-clips", type=int, help="training clips in the subject (default: all but validation)")
    parser.add_argument("--validation-clips", type=int, default=40)
    parser.add_argument("--loo-clips", type=int, default=200,
                        help="training clips of the subject also used for validation, each without its own video")
    parser.add_argument("--test-clips", type=int, help="held-out clips to dub (default: all 90)")
    parser.add_argument("--render-clips", type=int, default=6, help="test clips also rendered and re-tracked")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--rebuild", action="store_true", help="build the subject again even if cached")
    parser.add_argument("--resegment", action="store_true",
                        help="re-segment the cached subject and targets with the current acoustic models (no re-tracking)")
    parser.add_argument("--time-build", type=float, metavar="MINUTES",
                        help="only time a build of this many minutes of footage (e.g. 45) and exit")
    parser.add_argument("--alphas", default="0.8,0.9,0.95,0.97,0.98,0.99,0.995,1")
    parser.add_argument("--gammas", default="0,0.025,0.05,0.1,0.2,0.4")
    parser.add_argument("--consensus", default="8,16,32,64",
                        help="numbers of best-fitting clips whose mean is the consensus, to compare on validation")
    parser.add_argument("--small-subjects", metavar="SIZES",
                        help="only compare the consensus variants on subjects of these many clips (e.g. 32,100,770) and exit")
    parser.add_argument("--seeds", type=int, default=3, help="random small subjects per size (--small-subjects)")
    parser.add_argument("--variants", action="store_true",
                        help="only compare the shipped selection and alignment with the variants of VARIANTS "
                             "on the same validation and test clips, paired, and exit")
    parser.add_argument("--mouth-cache-mb", type=int, default=MOUTH_CACHE_MB,
                        help="memory for decoded mouth images kept across scores (0: decode every time)")
    parser.add_argument("--work", type=Path, default=ROOT / "out" / "bench" / "reconstruct")
    parser.add_argument("--plots", type=Path, default=ROOT / "docs" / "img")
    add_json_option(parser)
    args = parser.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    args.plots.mkdir(parents=True, exist_ok=True)
    if args.time_build:
        stats = timed_build(args.time_build, args.workers)
        print(f"build of {stats['footage_s'] / 60:.1f} min of footage ({stats['clips']} clips): {stats['wall_s'] / 60:.1f} min wall "
              f"(goal < 15), {stats['workers']} workers, load average "
              f"{stats['load_average'][0]:.1f} -> {stats['load_average'][1]:.1f} on 2 cores; 45 min extrapolated: "
              f"{stats['extrapolated_45min_wall_s'] / 60:.1f} min wall"
              + (f", {stats['extrapolated_45min_on_2_cores_s'] / 60:.1f} min of CPU on 2 cores" if "cpu_s" in stats else ""))
        save("reconstruct-build", stats, args.json)
        return

    subject_clips, validation_clips, test_clips = split(args.subject_clips, args.validation_clips, args.test_clips)
    subject, build_stats = subject_of(args.work, subject_clips, args.workers, args.rebuild, args.resegment)
    start = time.perf_counter()
    Subject.load(subject.root)
    load_s = time.perf_counter() - start
    held = {c: held_out_target(args.work, c, subject) for c in validation_clips + test_clips}
    left_out = sorted(c for c, t in held.items() if t is None)
    if args.small_subjects:
        results = small_subject_comparison(subject, [held[c] for c in validation_clips if held[c]],
                                           [int(k) for k in args.small_subjects.split(",")], args.seeds, args.loo_clips)
        print_small_subjects(results)
        save("reconstruct-small-subjects", {str(k): v for k, v in results.items()}, args.json)
        return
    validation = [held[c] for c in validation_clips if held[c]] + leave_one_out_targets(subject, args.loo_clips)
    test = [held[c] for c in test_clips if held[c]]
    if args.variants:
        results = variant_comparison(Bench(subject, paper_alpha=1.0, mouth_cache_bytes=args.mouth_cache_mb << 20),
                                     validation, test)
        print_variants(results)
        best, chosen, se = chosen_variant(results)
        print(f"\nvalidation: best variant {best!r}, chosen {chosen!r} (the shipped one unless beaten by more than one SE)")
        save("reconstruct-variants", {"variants": {name: [weights, timing] for name, (weights, timing) in VARIANTS.items()},
                                      "results": results, "best_validation": best, "chosen_validation": chosen,
                                      "validation_se": se, "left_out": left_out}, args.json)
        return

    # alpha and gamma: chosen on the validation clips (each curve with the other weights at their
    # defaults); the test clips' curves are shown for comparison only
    alphas = sorted(float(a) for a in args.alphas.split(","))
    gammas = sorted(float(g) for g in args.gammas.split(","))
    bench = Bench(subject, paper_alpha=1.0, mouth_cache_bytes=args.mouth_cache_mb << 20)
    curves = curve(bench, "alpha", alphas, validation, test)
    curves["paper_r"] = [float(np.mean([bench.score("full", t, alpha=a, beta=0.0, gamma=0.0)["r"] for t in validation]))
                         for a in alphas]
    best_alpha, chosen_alpha = chosen_on_validation("alpha", alphas, curves, DEFAULT_ALPHA)
    paper_alpha = alphas[int(np.argmax(curves["paper_r"]))]
    bench.methods["paper cost"]["alpha"] = paper_alpha
    print(f"paper cost's best alpha {paper_alpha:g}; beta {DEFAULT_BETA:g}")
    plot_curve(args.plots / "alpha-curve.png", "alpha", alphas, curves, chosen_alpha, best_alpha,
               "alpha (weight of the per-clip cost; 1 - alpha weighs D_s)")
    gamma_curves = curve(bench, "gamma", gammas, validation, test)
    best_gamma, chosen_gamma = chosen_on_validation("gamma", gammas, gamma_curves, DEFAULT_GAMMA)
    plot_curve(args.plots / "gamma-curve.png", "gamma", gammas, gamma_curves, chosen_gamma, best_gamma,
               "gamma (weight of the consensus term D_c in the per-clip cost)")
    counts = sorted(int(k) for k in args.consensus.split(","))
    consensus_curves = curve(bench, "consensus", counts, validation, test)
    best_consensus, chosen_consensus = chosen_on_validation("consensus", counts, consensus_curves, CONSENSUS_CLIPS,
                                                            keep_default=True)

    # every method on the test clips: internal tracks and (first clips) the rendered video
    internal: dict[str, list[dict]] = {m: [] for m in bench.methods}
    rendered: dict[str, list[dict]] = {m: [] for m in bench.methods}
    examples, details = [], []
    render_dir = args.work / "rendered"
    render_dir.mkdir(exist_ok=True)
    for k, target in enumerate(test):
        inner = {}
        for method in bench.methods:
            lip, mouth, mouth_plan = bench.synthesize(method, target)
            scores = metrics(lip, mouth, target.real)
            scores["xfade"] = crossfade_mismatch(bench.mouths, mouth_plan) if mouth_plan is not None else 0.0
            internal[method].append(scores)
            inner[method] = lip[:, INNER]
            details.append({"clip": target.name, "method": method} | scores)
            if k < args.render_clips:
                if mouth_plan is None:  # the background is shown unchanged: its track is the rendered one
                    rendered[method].append(scores)
                    continue
                out = render_dir / f"{target.name}-{method.replace(' ', '_')}.mp4"
                render(subject, mouth_plan, video(target.name), out)
                retracked = track_video(out)
                again = metrics(retracked.lip, reference_mouth(retracked.landmarks, retracked.to_reference), target.real)
                rendered[method].append(again | {"xfade": scores["xfade"]})
        if len(examples) < 4:
            examples.append((target.name, target.real.lip[:, INNER], inner, target.real.fps))
        print(f"  {target.name}: " + "  ".join(f"{m} r={internal[m][-1]['r']:.2f}" for m in bench.methods), flush=True)
    plot_lips(args.plots / "reconstruct-lip.png", examples)

    speed = selection_speed(subject, [t.segmentation for t in test])
    start_up = startup(subject, test[0], video(test[0].name))

    print()
    print(f"subject: {len(subject.videos)} clips, {build_stats['footage_s'] / 60:.1f} min of footage, "
          f"{len(subject.clips)} triphone clips ({int(subject.clips.usable.sum())} usable); load {load_s * 1000:.0f} ms")
    build_45 = build_stats["wall_s"] * 45 * 60 / build_stats["footage_s"]
    print(f"build: {build_stats['wall_s']:.0f} s wall with {build_stats['workers']} workers "
          f"({build_stats['footage_s'] / build_stats['wall_s']:.2f}x real time); extrapolated to 45 min of footage: "
          f"{build_45 / 60:.1f} min (goal < 15)")
    for seconds, s in speed.items():
        print(f"select + align {s['audio_s']:.0f} s of audio ({s['positions']} phones): {s['seconds'] * 1000:.0f} ms "
              f"wall, {s['cpu_seconds'] * 1000:.0f} ms CPU ({s['audio_s'] / s['seconds']:.0f}x real time)")
    print(f"dub start-up (before the first frame, median of 3, alternated): frame table {start_up['frame table']:.2f} s, "
          f"reading every track file {start_up['track files']:.2f} s "
          f"({start_up['track files'] / start_up['frame table']:.1f}x); load average {os.getloadavg()[0]:.1f}")
    cache = bench.mouths
    print(f"mouth images for the cross-fade mismatch: {cache.hits} from the cache, {cache.misses} decoded "
          f"({args.mouth_cache_mb} MB cache)")
    if left_out:
        print(f"clips left out (the audio stage refused them): {', '.join(left_out)}")
    print(f"\nheld-out test clips (internal lip tracks), mean [95 % bootstrap interval]; "
          f"full = alpha {DEFAULT_ALPHA:g}, beta {DEFAULT_BETA:g}, gamma {DEFAULT_GAMMA:g}; paper cost alpha {paper_alpha:g}:")
    print(table(internal))
    print("\nfull against each method, clip by clip:")
    print(paired_table(internal))
    print(f"\nrendered through rewrite.composite and re-tracked ({args.render_clips} clips):")
    print(table(rendered))
    print(paired_table(rendered))
    save("reconstruct", {
        "alpha": DEFAULT_ALPHA, "beta": DEFAULT_BETA, "gamma": DEFAULT_GAMMA, "best_alpha_validation": best_alpha,
        "one_se_alpha_validation": chosen_alpha, "best_gamma_validation": best_gamma,
        "one_se_gamma_validation": chosen_gamma, "paper_alpha": paper_alpha, "left_out": left_out, "alphas": alphas,
        "gammas": gammas, "curves": curves, "gamma_curves": gamma_curves, "consensus": counts,
        "consensus_curves": consensus_curves, "best_consensus_validation": best_consensus,
        "chosen_consensus_validation": chosen_consensus, "build": build_stats | {"extrapolated_45min_s": build_45}, "load_s": load_s,
        "speed": {str(k): v for k, v in speed.items()}, "startup_s": start_up,
        "mouth_cache": {"mb": args.mouth_cache_mb, "hits": cache.hits, "decoded": cache.misses}, "details": details,
        "rendered": rendered,
        "test_internal": {method: {k: list(bootstrap_mean([m[k] for m in items])) for k in METRICS}
                          for method, items in internal.items() if items},
    }, args.json)


if __name__ == "__main__":
    main()
