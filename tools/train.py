"""Train the phone HMMs: ``python -m tools.train --out models/acoustic``.

Recipe (HTK-style "Viterbi training" with hmmlearn doing the per-phone re-estimation):

1. **Data.** Utterances with time-labelled spans: GRID clips with the corpus' word alignments
   (a span per word, its phones from the lexicon, alternatives included; ``sil``/``sp`` spans
   are silence), and optionally synthetic speech whose phone times are exact (a span per phone).
   Features (:func:`rewrite.audio.features.features`) are cached as ``.npy``.
2. **Flat start.** Every word span is split evenly among the phones of its first pronunciation,
   every phone evenly among its three states.
3. **Re-estimation per phone** (:func:`estimate_phone`): each state's Gaussian mixture is
   initialised from the frames currently assigned to it, then hmmlearn's ``GMMHMM`` runs
   Baum-Welch on all of the phone's segments (left-to-right, three states).
4. **Re-alignment** (:func:`realign`): every span is re-aligned to its phones with the composite
   HMM (so pronunciation variants and phone boundaries move inside the corpus' word boundaries).
   Steps 3-4 repeat ``--iterations`` times.

Self-loop probabilities come from the mean state durations of the last alignment. Everything is
seeded, so the same data and options give the same model. Run it with ``nice`` and one thread
(``OMP_NUM_THREADS=1``): the GRID recipe takes a few minutes on one core.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import os
import sys
import warnings
from collections import defaultdict
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rewrite.audio import decode
from rewrite.audio.acoustic import STATES_PER_PHONE, AcousticModel
from rewrite.audio.features import HOP_SECONDS
from rewrite.audio.phones import PHONEMES, SIL

MODEL_PHONES: tuple[str, ...] = PHONEMES + (SIL,)

STAND_INS: dict[str, str] = {
    "ER": "R", "HH": "F", "NG": "N", "OY": "OW", "SH": "S", "UH": "UW", "ZH": "Z",
}
"""Phone whose parameters an unseen phone starts from (GRID lacks these seven)."""


@dataclass(frozen=True)
class Span:
    """A time-labelled stretch of an utterance: a word (with its pronunciations) or a phone."""

    label: str
    start: int                              # first frame
    end: int                                # end frame (exclusive)
    pronunciations: tuple[tuple[str, ...], ...]


@dataclass
class Utterance:
    name: str
    feats: np.ndarray
    spans: list[Span]
    audio: Path | None = None       # the recording, for perturbed copies (:func:`perturbed_copies`)


@dataclass(frozen=True)
class Perturbation:
    """How a perturbed training copy differs from its recording (see :func:`perturb`).

    ``speed`` > 1 plays faster: shorter phones and formants and pitch raised by the same factor
    (the vocal tract of a shorter speaker), as Kaldi's speed perturbation (Ko et al. 2015).
    ``snr_db`` adds coloured noise at that signal-to-noise ratio (None: none) whose power
    spectrum falls as ``f ** -noise_slope`` (0 white, 1 pink, 2 brown: hiss to rumble).
    """

    speed: float = 1.0
    snr_db: float | None = None
    noise_slope: float = 0.0
    seed: int = 0

    @property
    def key(self) -> str:
        noise = "clean" if self.snr_db is None else f"snr{self.snr_db:.0f}-slope{self.noise_slope:.1f}-{self.seed}"
        return f"speed{self.speed:.2f}-{noise}"


# ----------------------------------------------------------------------------- re-estimation


def estimate_phone(segments: Sequence[np.ndarray], state_frames: Sequence[np.ndarray], n_mix: int,
                   seed: int, bw_iterations: int = 4, max_frames: int = 15000, pad_to: int | None = None,
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gaussian mixtures of one phone's three states.

    Parameters
    ----------
    segments
        Feature frames of every occurrence of the phone, one array each (Baum-Welch data).
    state_frames
        Frames currently assigned to each of the three states (mixture initialisation).
    n_mix
        Mixture components per state; fewer when the phone has little data (about 40 frames per
        component at least), the unused ones get weight 0.

    pad_to
        Components in the returned arrays (default ``n_mix``; the model's widest state).

    Returns
    -------
    means, variances : (3, pad_to, n_dims); weights : (3, pad_to)
    """
    from hmmlearn.hmm import GMMHMM
    from sklearn.mixture import GaussianMixture

    rng = np.random.default_rng(seed)
    n_dims = segments[0].shape[1]
    fewest = min(len(f) for f in state_frames)
    k = int(max(1, min(n_mix, fewest // 40)))
    means = np.zeros((STATES_PER_PHONE, k, n_dims))
    covars = np.ones((STATES_PER_PHONE, k, n_dims))
    weights = np.full((STATES_PER_PHONE, k), 1.0 / k)
    for s, frames in enumerate(state_frames):
        if len(frames) > 5000:
            frames = frames[rng.choice(len(frames), 5000, replace=False)]
        gmm = GaussianMixture(k, covariance_type="diag", reg_covar=1e-2, random_state=seed, max_iter=50)
        gmm.fit(frames)
        means[s], covars[s], weights[s] = gmm.means_, gmm.covariances_, gmm.weights_

    order = rng.permutation(len(segments))
    chosen, total = [], 0
    for i in order:
        if total >= max_frames:
            break
        if len(segments[i]) >= STATES_PER_PHONE:
            chosen.append(segments[i])
            total += len(segments[i])
    if chosen:
        hmm = GMMHMM(n_components=STATES_PER_PHONE, n_mix=k, covariance_type="diag", min_covar=1e-2,
                     n_iter=bw_iterations, params="mcw", init_params="", random_state=seed, tol=1e-3)
        hmm.startprob_ = np.array([1.0, 0.0, 0.0])
        hmm.transmat_ = np.array([[0.6, 0.4, 0.0], [0.0, 0.6, 0.4], [0.0, 0.0, 1.0]])
        hmm.means_, hmm.covars_, hmm.weights_ = means, covars, weights
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            hmm.fit(np.concatenate(chosen), lengths=[len(c) for c in chosen])
        means, covars, weights = hmm.means_, hmm.covars_, hmm.weights_
    pad = (n_mix if pad_to is None else pad_to) - k
    return (np.pad(means, ((0, 0), (0, pad), (0, 0))),
            np.pad(covars, ((0, 0), (0, pad), (0, 0)), constant_values=1.0),
            np.pad(weights, ((0, 0), (0, pad))))


def estimate(utterances: Sequence[Utterance], paths: Sequence[np.ndarray], n_mix: int, seed: int,
             previous: AcousticModel | None = None, log: Callable[[str], None] = print,
             sil_mix: int | None = None) -> AcousticModel:
    """Re-estimate every phone from the current state alignment ``paths`` (one per utterance).

    ``sil_mix`` (default ``n_mix``) Gaussians per state model silence, which is far more varied
    than any phone (digital silence, room tone, hiss, rumble, breath) and has the most data;
    its Baum-Welch sees proportionally more frames.
    """
    sil_mix = n_mix if sil_mix is None else sil_mix
    widest = max(n_mix, sil_mix)
    n_states = STATES_PER_PHONE * len(MODEL_PHONES)
    n_dims = utterances[0].feats.shape[1]
    segments: dict[int, list[np.ndarray]] = defaultdict(list)
    state_frames: dict[int, list[np.ndarray]] = defaultdict(list)
    durations = np.zeros(n_states)
    visits = np.zeros(n_states)
    for utt, path in zip(utterances, paths):
        for phone, a, b in phone_runs(path):
            segments[phone].append(utt.feats[a:b])
        valid = path >= 0
        for s in np.unique(path[valid]):
            state_frames[int(s)].append(utt.feats[path == s])
        change = np.flatnonzero(np.r_[True, path[1:] != path[:-1]])
        for a, b in zip(change, np.r_[change[1:], path.size]):
            if path[a] >= 0:
                durations[path[a]] += b - a
                visits[path[a]] += 1

    means = np.zeros((n_states, widest, n_dims), dtype=np.float32)
    variances = np.ones((n_states, widest, n_dims), dtype=np.float32)
    weights = np.zeros((n_states, widest), dtype=np.float32)
    trained: set[int] = set()
    for p, phone in enumerate(MODEL_PHONES):
        states = range(STATES_PER_PHONE * p, STATES_PER_PHONE * (p + 1))
        frames = [np.concatenate(state_frames[s]) if state_frames[s] else np.zeros((0, n_dims)) for s in states]
        if min(len(f) for f in frames) < 10:
            continue
        mix = sil_mix if phone == SIL else n_mix
        m, v, w = estimate_phone(segments[p], frames, mix, seed + p, max_frames=15000 * mix // n_mix, pad_to=widest)
        means[states.start:states.stop], variances[states.start:states.stop], weights[states.start:states.stop] = m, v, w
        trained.add(p)
        log(f"  {phone:>3}: {len(segments[p]):5d} segments, {sum(len(f) for f in frames):6d} frames")
    for phone, stand_in in STAND_INS.items():
        p, q = MODEL_PHONES.index(phone), MODEL_PHONES.index(stand_in)
        if p not in trained:
            src = slice(STATES_PER_PHONE * q, STATES_PER_PHONE * (q + 1))
            dst = slice(STATES_PER_PHONE * p, STATES_PER_PHONE * (p + 1))
            if previous is not None and previous.weights[dst].sum() > 0:
                means[dst], variances[dst], weights[dst] = previous.means[dst], previous.variances[dst], previous.weights[dst]
            else:
                means[dst], variances[dst], weights[dst] = means[src], variances[src], weights[src]
            durations[dst], visits[dst] = durations[src], visits[src]
            log(f"  {phone:>3}: no data, starts from {stand_in}")
    mean_duration = np.where(visits > 0, durations / np.maximum(visits, 1), 3.0)
    self_loop = np.clip(1.0 - 1.0 / np.maximum(mean_duration, 1.0), 0.05, 0.95)
    return AcousticModel(MODEL_PHONES, means, variances, weights, self_loop.astype(np.float32))


def phone_runs(path: np.ndarray) -> list[tuple[int, int, int]]:
    """Phone occurrences ``(phone index, first frame, end frame)`` of a state path.

    A new occurrence starts where the path enters a phone's first state from anywhere else.
    """
    out: list[tuple[int, int, int]] = []
    phone = np.where(path >= 0, path // STATES_PER_PHONE, -1)
    entry = (path >= 0) & (path % STATES_PER_PHONE == 0)
    start = None
    for t in range(path.size):
        new = t == 0 or phone[t] != phone[t - 1] or (entry[t] and path[t] != path[t - 1])
        if new:
            if start is not None and phone[start] >= 0:
                out.append((int(phone[start]), start, t))
            start = t
    if start is not None and phone[start] >= 0:
        out.append((int(phone[start]), start, path.size))
    return out


# ----------------------------------------------------------------------------- alignment


def flat_start(utt: Utterance) -> np.ndarray:
    """State path splitting every span evenly among its first pronunciation's phones and states."""
    path = np.full(utt.feats.shape[0], -1, dtype=np.int32)
    for span in utt.spans:
        states = [STATES_PER_PHONE * MODEL_PHONES.index(p) + k
                  for p in span.pronunciations[0] for k in range(STATES_PER_PHONE)]
        n = span.end - span.start
        if n < len(states):
            continue
        cuts = np.linspace(0, n, len(states) + 1).round().astype(int)
        for s, a, b in zip(states, cuts[:-1], cuts[1:]):
            path[span.start + a:span.start + b] = s
    return path


def realign(model: AcousticModel, utt: Utterance, fallback: np.ndarray) -> np.ndarray:
    """Viterbi state path of every span given its pronunciations; ``fallback`` where none fits."""
    loglik = model.log_likelihoods(utt.feats)
    path = fallback.copy()
    for span in utt.spans:
        graph = _span_graph(model, span.pronunciations)
        sub = decode.viterbi(loglik[span.start:span.end], graph)
        if sub.size and sub[0] >= 0:
            path[span.start:span.end] = graph.node_state[sub]
    return path


_GRAPHS: dict[tuple[int, tuple], decode.Graph] = {}


def _span_graph(model: AcousticModel, prons: tuple[tuple[str, ...], ...]) -> decode.Graph:
    key = (id(model), prons)
    graph = _GRAPHS.get(key)
    if graph is None:
        builder = decode.GraphBuilder()
        for pron in prons:
            node, logp = decode.add_phone_chain(builder, model, pron, 0, [(-1, 0.0)])
            builder.final[node] = logp
        graph = _GRAPHS[key] = builder.build(forward_only=True)
    return graph


def train(utterances: Sequence[Utterance], *, n_mix: int = 8, iterations: int = 4, seed: int = 0,
          log: Callable[[str], None] = print, sil_mix: int | None = None) -> AcousticModel:
    """Flat start, then ``iterations`` rounds of re-estimation and re-alignment."""
    paths = [flat_start(u) for u in utterances]
    model = None
    for it in range(iterations + 1):
        log(f"iteration {it}: re-estimating")
        model = estimate(utterances, paths, n_mix, seed, previous=model, log=log, sil_mix=sil_mix)
        if it == iterations:
            break
        _GRAPHS.clear()
        paths = [realign(model, u, p) for u, p in zip(utterances, paths)]
    return model


# ----------------------------------------------------------------------------- perturbation


def coloured_noise(n: int, slope: float, rng: np.random.Generator) -> np.ndarray:
    """Gaussian noise of unit RMS whose power spectrum falls as ``f ** -slope`` (above 20 Hz)."""
    spectrum = np.fft.rfft(rng.standard_normal(n))
    freqs = np.maximum(np.fft.rfftfreq(n, 1.0 / 16000), 20.0)
    noise = np.fft.irfft(spectrum * freqs ** (-slope / 2.0), n)
    return noise / max(float(np.sqrt(np.mean(noise * noise))), 1e-12)


def speech_power(wave: np.ndarray) -> float:
    """Mean power of the louder half of the 10 ms frames: the level of the speech, not its pauses."""
    frames = wave[: wave.size // 160 * 160].reshape(-1, 160).astype(np.float64)
    power = np.sort((frames * frames).mean(axis=1))
    return float(power[power.size // 2:].mean()) if power.size else 0.0


def perturb(wave: np.ndarray, p: Perturbation) -> np.ndarray:
    """The recording played at ``p.speed`` with ``p``'s noise added (16 kHz mono float32)."""
    import librosa

    out = np.asarray(wave, dtype=np.float32)
    if p.speed != 1.0:
        # resampling to 16000 / speed Hz and playing at 16 kHz shortens time and raises frequencies
        out = librosa.resample(out, orig_sr=16000, target_sr=int(round(16000 / p.speed)), res_type="soxr_hq")
    if p.snr_db is not None:
        rng = np.random.default_rng(p.seed)
        level = np.sqrt(speech_power(out) / 10.0 ** (p.snr_db / 10.0))
        out = out + (level * coloured_noise(out.size, p.noise_slope, rng)).astype(np.float32)
    return out.astype(np.float32)


def draw_perturbations(count: int, rng: np.random.Generator) -> list[Perturbation]:
    """``count`` random perturbations: speed 0.9 / 1.0 / 1.1, noise at 5-30 dB SNR (most of them)."""
    out = []
    for _ in range(count):
        speed = float(rng.choice([0.9, 1.0, 1.1]))
        noisy = rng.random() < 0.8
        out.append(Perturbation(speed, float(rng.uniform(5.0, 30.0)) if noisy else None,
                                float(rng.uniform(0.0, 2.0)), int(rng.integers(1 << 31))))
    return out


def scale_spans(spans: Sequence[Span], speed: float, n_frames: int) -> list[Span]:
    """Span frames of a recording played at ``speed`` (frame i moves to i / speed)."""
    out = []
    for span in spans:
        a, b = int(round(span.start / speed)), min(int(round(span.end / speed)), n_frames)
        if b > a:
            out.append(dataclasses.replace(span, start=a, end=b))
    return out


def perturbed_copies(utterances: Sequence[Utterance], copies: int, cache_dir: Path, seed: int) -> list[Utterance]:
    """``copies`` perturbed versions of every utterance (speed and noise, see :func:`draw_perturbations`).

    More speakers and channels than the recordings have: speed changes the apparent vocal
    tract length and speaking rate, noise teaches ``sil`` what a real room's pauses sound like
    (digital silence in synthetic speech, a quiet studio in GRID). Features are cached per
    perturbation.
    """
    from rewrite.audio.features import features
    from rewrite.media import load_audio

    rng = np.random.default_rng(seed)
    out = []
    for utt in utterances:
        if utt.audio is None:
            continue
        wave = None
        for p in draw_perturbations(copies, rng):
            cache = cache_dir / "perturbed" / f"{utt.name}-{p.key}.npy"
            if cache.is_file():
                feats = np.load(cache)
            else:
                wave = load_audio(utt.audio) if wave is None else wave
                feats = features(perturb(wave, p))
                cache.parent.mkdir(parents=True, exist_ok=True)
                np.save(cache, feats)
            out.append(Utterance(f"{utt.name}-{p.key}", feats, scale_spans(utt.spans, p.speed, feats.shape[0])))
    return out


# ----------------------------------------------------------------------------- corpora


def cached_features(audio_path: Path, cache_dir: Path, key: str) -> np.ndarray:
    """Features of one recording, computed once and kept as ``<cache_dir>/<key>.npy``."""
    from rewrite.audio.features import features
    from rewrite.media import load_audio

    cache = cache_dir / f"{key}.npy"
    if cache.is_file():
        return np.load(cache)
    feats = features(load_audio(audio_path))
    cache.parent.mkdir(parents=True, exist_ok=True)
    np.save(cache, feats)
    return feats


def _frames(seconds: float) -> int:
    return int(round(seconds / HOP_SECONDS))


def grid_utterances(grid_dir: Path, ids: Iterable[str], cache_dir: Path) -> list[Utterance]:
    """GRID clips as word spans (lexicon pronunciations) with ``sil`` spans in the gaps."""
    from tools.corpus import grid_clips
    from rewrite.audio.lexicon import default_lexicon

    lexicon = default_lexicon()
    out = []
    for clip in grid_clips(grid_dir, ids):
        feats = cached_features(clip.audio, cache_dir / "grid", clip.id)
        n = feats.shape[0]
        spans, cursor = [], 0
        for word in clip.reference.words:
            a, b = _frames(word.start), min(_frames(word.end), n)
            if a > cursor:
                spans.append(Span(SIL, cursor, a, ((SIL,),)))
            entry = lexicon.entry(word.label)
            spans.append(Span(word.label, a, b, tuple(entry.pronunciations)))
            cursor = b
        if cursor < n:
            spans.append(Span(SIL, cursor, n, ((SIL,),)))
        out.append(Utterance(clip.id, feats, [s for s in spans if s.end > s.start], clip.audio))
    return out


def synthetic_utterances(synth_dir: Path, cache_dir: Path, gender: str | None = None,
                         per_voice: int | None = None) -> list[Utterance]:
    """Synthetic speech with exact phone times: one span per phone (``sp`` trained as ``sil``).

    ``per_voice`` keeps only the first N utterances (in name order) of each synthetic speaker.
    """
    from tools.corpus import textgrid_speech

    out = []
    taken: dict[str | None, int] = defaultdict(int)
    for utt in textgrid_speech(synth_dir, source="synthetic"):
        if gender is not None and utt.gender != gender:
            continue
        if per_voice is not None and taken[utt.speaker] >= per_voice:
            continue
        taken[utt.speaker] += 1
        feats = cached_features(utt.audio, cache_dir / "synth", f"{utt.speaker}-{utt.id}")
        n = feats.shape[0]
        spans = []
        for phone in utt.reference.phones:
            label = SIL if phone.label == "sp" else phone.label
            a, b = _frames(phone.start), min(_frames(phone.end), n)
            if b > a:
                spans.append(Span(label, a, b, ((label,),)))
        out.append(Utterance(f"synth-{utt.speaker}-{utt.id}", feats, spans, utt.audio))
    return out


def phone_sequences(utterances: Iterable[Utterance]) -> list[list[str]]:
    """First-pronunciation phone strings of the training utterances (for the phone bigram)."""
    seqs = []
    for utt in utterances:
        seq = [p for span in utt.spans for p in span.pronunciations[0]]
        collapsed = [p for i, p in enumerate(seq) if not (p == SIL and i > 0 and seq[i - 1] == SIL)]
        seqs.append(collapsed)
    return seqs


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.train", description=__doc__.splitlines()[0])
    parser.add_argument("--grid-dir", type=Path, default=None,
                        help="GRID corpus folder with video/*.mp4 and align/*.align (default: $REWRITE_GRID_DIR); its "
                             "held-out clips (bench/grid_split.py rule: every 10th id) are never used")
    parser.add_argument("--synth-dir", type=Path, default=None,
                        help="synthetic corpus (python -m tools.synth) to add, per gender")
    parser.add_argument("--synth-per-voice", type=int, default=None,
                        help="use only the first N utterances of each synthetic speaker")
    parser.add_argument("--voices", default="male", help="comma-separated voices to train: male, female")
    parser.add_argument("--name", default=None,
                        help="file and model name to save a single voice under (default: the voice, e.g. male)")
    parser.add_argument("--grid-voice", default="male", help="the voice the GRID speaker trains (s1 is male)")
    parser.add_argument("--cache", type=Path, default=Path(os.environ.get("REWRITE_FEATURE_CACHE", Path.home() / ".cache" / "video-rewrite" / "audio-features")),
                        help="feature cache folder, a subfolder per front end, features.FRONT_END (default: "
                             "$REWRITE_FEATURE_CACHE or ~/.cache/video-rewrite/audio-features)")
    parser.add_argument("--out", type=Path, default=Path("models/acoustic"))
    parser.add_argument("--mix", type=int, default=8, help="Gaussians per state")
    parser.add_argument("--sil-mix", type=int, default=None, help="Gaussians per state of sil (default: --mix)")
    parser.add_argument("--iterations", type=int, default=4, help="re-alignment rounds")
    parser.add_argument("--perturb", type=int, default=0,
                        help="perturbed copies (speed 0.9/1.0/1.1, coloured noise at 5-30 dB SNR) of every utterance to add")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    from rewrite.audio.features import FRONT_END

    args.cache = args.cache / FRONT_END
    if args.name and "," in args.voices:
        parser.error("--name names one model: train one voice at a time with it")

    grid_dir = args.grid_dir or (Path(os.environ["REWRITE_GRID_DIR"]) if os.environ.get("REWRITE_GRID_DIR") else None)
    if grid_dir is None:
        if args.grid_voice in args.voices.split(","):
            parser.error(f"the GRID speaker trains the {args.grid_voice} voice: give --grid-dir DIR (the GRID corpus, "
                         "video/*.mp4 and align/*.align) or set REWRITE_GRID_DIR")
        ids = []
    else:
        ids = sorted(p.stem for p in (grid_dir / "video").glob("*.mp4"))
        if not ids:
            parser.error(f"{grid_dir}: no GRID clips (video/*.mp4) there; give the GRID corpus folder")
    held_out = set(ids[::10])
    train_ids = [i for i in ids if i not in held_out]
    args.out.mkdir(parents=True, exist_ok=True)
    grid = grid_utterances(grid_dir, train_ids, args.cache) if train_ids else []
    for voice in [v.strip() for v in args.voices.split(",") if v.strip()]:
        data = list(grid) if voice == args.grid_voice else []
        if args.synth_dir is not None:
            synth = synthetic_utterances(args.synth_dir, args.cache, gender=voice, per_voice=args.synth_per_voice)
            data += synth
        if not data:
            parser.error(f"no training data for the {voice} voice")
        originals = len(data)
        if args.perturb:
            data += perturbed_copies(data, args.perturb, args.cache, args.seed)
        print(f"{voice}: {len(data)} utterances, {sum(u.feats.shape[0] for u in data) * HOP_SECONDS / 60:.1f} min", flush=True)
        model = train(data, n_mix=args.mix, iterations=args.iterations, seed=args.seed, sil_mix=args.sil_mix)
        info = {"voice": voice, "grid_clips": len(grid) if voice == args.grid_voice else 0,
                "synthetic_utterances": originals - (len(grid) if voice == args.grid_voice else 0),
                "perturbed_copies": args.perturb, "front_end": FRONT_END,
                "mix": args.mix, "sil_mix": args.sil_mix or args.mix, "iterations": args.iterations, "seed": args.seed,
                "command": "python -m tools.train " + " ".join(argv if argv is not None else sys.argv[1:]),
                "date": datetime.date.today().isoformat()}
        name = args.name or voice
        dataclasses.replace(model, name=name, info=info).save(args.out / f"{name}.npz")
        print(f"wrote {args.out / f'{name}.npz'}", flush=True)
    from rewrite.audio.recognize import PhoneBigram

    if not grid:  # a bigram of no transcripts would be flat: keep the one already there
        print(f"no GRID transcripts: {args.out / 'phone_bigram.npz'} left as it is", flush=True)
        return 0
    # the bigram of free recognition: GRID training transcripts only, so every run writes the same one
    PhoneBigram.estimate(phone_sequences(grid), MODEL_PHONES).save(args.out / "phone_bigram.npz")
    (args.out / "training.json").write_text(json.dumps({"grid_dir": str(grid_dir), "train_clips": len(train_ids),
                                                        "held_out_clips": len(held_out)}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
