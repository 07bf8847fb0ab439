"""Measure the intra-class phoneme distances of D_p from real lip shapes.

Video Rewrite scores a different phoneme of the same viseme class somewhere between 0 (same
phoneme) and 1 (another class); the paper takes the values from published confusion matrices.
Here they come from the footage: for every phoneme, the mean lip-shape trajectory over its clips'
centre phone (the ``S`` lip samples of the clip table, in units of the subject's lip spread); the
distance of two phonemes is the Euclidean distance of their mean trajectories divided by the mean
distance between phonemes of *different* classes, clipped to [0.05, 0.95]. So 0.3 means "looks
30 % as different as two phonemes of different classes typically do".

Uses the subject of ``bench/reconstruct.py`` (built there first if it is not cached). Prints the
table as Python for ``rewrite.subject.visemes.INTRA_CLASS_DISTANCE`` and, for comparison, the
distances of every measured pair.

    .venv/bin/python bench/viseme_similarity.py [--work out/bench/reconstruct] [--min-clips 5]
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import reconstruct  # noqa: E402

from rewrite.subject.visemes import PHONES, VISEME_CLASSES, VISEME_OF  # noqa: E402


def phoneme_trajectories(subject, min_clips: int) -> dict[str, np.ndarray]:
    """Mean centre-phone lip samples ``float[S * 4]`` per phoneme with at least ``min_clips`` clips."""
    lips = subject.clips.lip / subject.lip_scale
    usable = subject.clips.usable
    out = {}
    for index, phone in enumerate(PHONES):
        rows = np.flatnonzero(usable & (subject.clips.phones[:, 2] == index))
        if len(rows) >= min_clips:
            out[phone] = lips[rows, 1].reshape(len(rows), -1).mean(axis=0)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--work", type=Path, default=reconstruct.ROOT / "out" / "bench" / "reconstruct")
    parser.add_argument("--min-clips", type=int, default=5)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    clips, _, _ = reconstruct.split(None, 40, None)
    subject, _ = reconstruct.subject_of(args.work, clips, args.workers, False)
    means = phoneme_trajectories(subject, args.min_clips)
    measured = sorted(means)
    distance = {frozenset((a, b)): float(np.linalg.norm(means[a] - means[b])) for a, b in itertools.combinations(measured, 2)}
    between = np.mean([d for pair, d in distance.items() if len({VISEME_OF[p] for p in pair}) == 2])
    print(f"{len(measured)} phonemes measured ({', '.join(measured)}); mean distance between classes {between:.3f}")
    print("INTRA_CLASS_DISTANCE = {")
    for c in VISEME_CLASSES:
        for a, b in itertools.combinations(c.phonemes, 2):
            pair = frozenset((a, b))
            if pair in distance:
                value = float(np.clip(distance[pair] / between, 0.05, 0.95))
                print(f"    frozenset(({a!r}, {b!r})): {value:.2f},  # raw {distance[pair]:.3f}")
            else:
                print(f"    # {a}-{b}: not measurable here (fewer than {args.min_clips} clips of one of them)")
    print("}")
    print("\nnearest other-class phoneme of each measured phoneme (relative distance):")
    for a in measured:
        others = [(distance[frozenset((a, b))] / between, b) for b in measured if b != a and VISEME_OF[b] != VISEME_OF[a]]
        near = min(others)
        print(f"  {a:>3}: {near[1]:>3} {near[0]:.2f}")


if __name__ == "__main__":
    main()
