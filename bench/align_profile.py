"""Where the default alignment's CPU time goes, stage by stage, on the ``speech/`` recordings.

    nice env OMP_NUM_THREADS=1 .venv/bin/python -m bench.align_profile [--ceiling [--rounds N]]

Each stage's function is wrapped to add up its CPU time (``time.process_time``) over the
``segment(wave, transcript)`` calls of the six recordings, after one warm-up alignment (models
loaded, numba kernels compiled). Stages may nest (``gmm loglik`` runs inside ``gmm candidate``),
so their shares need not add up to 100 %. Prints the table; nothing is saved (the figures of
docs/decisions/alignment-2026-12-17-sphinx-path-speed.md came from it).

``--ceiling``: what the alignment costs with fewer stages, down to one exact Sphinx pass alone
(``acoustic="sphinx"``, no adaptation: no GMM alignment, no MLLR, no second pass), each
configuration's CPU split into Sphinx senone scoring and the rest, configurations alternating
``--rounds`` times. It bounds what removing passes can give (docs/decisions/2026-12-17-alignment-speed-round6-ceiling.md).
"""

from __future__ import annotations

import argparse
import collections
import functools
import time

from bench.grid_split import GRID_DIR

STAGES = [
    ("rewrite.audio.sphinx_model", "SphinxModel.frame_scores", "sphinx scoring"),
    ("rewrite.audio.sphinx_model", "_exp_below_top", "of it, exp kernel"),
    ("rewrite.audio.decode", "viterbi", "viterbi"),
    ("rewrite.audio.align", "transcript_graph", "graph build"),
    ("rewrite.audio.sphinx_adapt", "mllr_adapt", "mllr"),
    ("rewrite.audio.choice", "grid_candidate", "gmm candidate"),
    ("rewrite.audio.acoustic", "AcousticModel.log_likelihoods", "gmm loglik"),
    ("rewrite.audio.sphinx_features", "features", "sphinx features"),
    ("rewrite.audio.features", "features", "gmm features"),
    ("rewrite.audio.condition", "conditioned", "conditioning"),
    ("rewrite.audio.align", "with_garbage", "with_garbage"),
    ("rewrite.audio.align", "_intervals", "intervals"),
]


def timed(spent: collections.Counter) -> None:
    """Wrap every function of :data:`STAGES` so that its CPU time adds up in ``spent``."""
    import importlib

    for module_name, qualified, label in STAGES:
        owner = importlib.import_module(module_name)
        *path, name = qualified.split(".")
        for part in path:
            owner = getattr(owner, part)
        original = getattr(owner, name)

        @functools.wraps(original)
        def wrapper(*args, _original=original, _label=label, **kwargs):
            start = time.process_time()
            try:
                return _original(*args, **kwargs)
            finally:
                spent[_label] += time.process_time() - start

        setattr(owner, name, wrapper)


CONFIGURATIONS = {"default (auto, adapted)": {}, "sphinx, adapted": {"acoustic": "sphinx"},
                  "sphinx, one pass": {"acoustic": "sphinx", "adapt_speaker": False}}
"""``segment`` keyword arguments of the ``--ceiling`` configurations."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ceiling", action="store_true", help="CPU of fewer stages, down to one Sphinx pass")
    parser.add_argument("--rounds", type=int, default=2, help="--ceiling: rounds of the configurations")
    args = parser.parse_args()
    from rewrite.audio import segment
    from rewrite.media import load_audio
    from tools.corpus import textgrid_speech

    speech = GRID_DIR.parent / "speech"
    waves = [(load_audio(u.audio), u.transcript) for u in textgrid_speech(speech / "mfa") + textgrid_speech(speech / "praatio")]
    if args.ceiling:
        ceiling(waves, args.rounds)
        return
    segment(*waves[0])
    spent: collections.Counter = collections.Counter()
    timed(spent)
    audio = sum(w.size for w, _ in waves) / 16000
    start = time.process_time()
    for wave, transcript in waves:
        segment(wave, transcript)
    total = time.process_time() - start
    print(f"{audio:.1f} s of audio in {total:.2f} CPU s: {audio / total:.1f}x real time")
    for label, seconds in spent.most_common():
        print(f"  {label:16s} {seconds:6.3f} s  {100 * seconds / total:3.0f} %")


def ceiling(waves: list, rounds: int) -> None:
    """Print each of :data:`CONFIGURATIONS`' CPU over ``waves``, Sphinx scoring apart."""
    from rewrite.audio import segment

    spent: collections.Counter = collections.Counter()
    timed(spent)
    for kwargs in CONFIGURATIONS.values():   # warm-up: models loaded, kernels compiled for each path
        segment(*waves[0], **kwargs)
    audio = sum(w.size for w, _ in waves) / 16000
    print(f"{audio:.1f} s of audio; CPU s of segment(), Sphinx senone scoring apart")
    for r in range(rounds):
        for name, kwargs in CONFIGURATIONS.items():
            spent.clear()
            start = time.process_time()
            for wave, transcript in waves:
                segment(wave, transcript, **kwargs)
            total = time.process_time() - start
            rest = total - spent["sphinx scoring"]
            print(f"  round {r + 1}  {name:24s} {total:5.2f} s ({audio / total:5.1f}x)  scoring "
                  f"{spent['sphinx scoring']:4.2f} s, the rest {rest:4.2f} s ({audio / rest:5.1f}x without scoring)")


if __name__ == "__main__":
    main()
