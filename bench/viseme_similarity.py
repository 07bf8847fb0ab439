"""Measure the intra-class phoneme distances of D_p from real lip shapes.

Video Rewrite scores a different phoneme of the same viseme class somewhere between 0 (same
phoneme) and 1 (another class); the paper takes the values from published confusion matrices.
Here they come from the footage. A phoneme's lip shape depends strongly on its neighbours
(coarticulation), so phonemes are compared *in the same context*: for every triphone ``l-p-r`` the
mean lip trajectory over its clips' centre phone (the ``S`` lip samples of the clip table, in
units of the subject's lip spread); the distance of phonemes ``p`` and ``q`` is the mean Euclidean
distance between ``l-p-r`` and ``l-q-r`` over the contexts ``(l, r)`` both occur in (weighted by
the smaller clip count), divided by the same quantity averaged over all pairs of phonemes of
*different* classes, and clipped to [0.05, 0.95]. So 0.3 means "in the same context, looks 30 %
as different as two phonemes of different classes typically do".

Uses the subject of ``bench/reconstruct.py`` (built there first if it is not cached). Prints the
table as Python for ``rewrite.subject.visemes.INTRA_CLASS_DISTANCE`` and, for comparison, the
distances of every measured pair.

    python -m bench.viseme_similarity [--work out/bench/reconstruct] [--min-clips 5] [--json PATH]

Figures go to ``bench/results/viseme_similarity.json``.
"""

from __future__ import annotations

import argparse
import itertools
from pathlib import Path

import numpy as np

from bench import reconstruct
from bench.common import add_json_option, save
from rewrite.subject.visemes import PHONES, VISEME_CLASSES, VISEME_OF


def context_means(subject) -> dict[tuple[int, int], dict[int, tuple[np.ndarray, int]]]:
    """``{(left, right): {centre: (mean centre-phone lip samples float[S * 4], clip count)}}``."""
    lips = subject.clips.lip / subject.lip_scale
    phones = subject.clips.phones
    groups: dict[tuple[int, int, int], list[int]] = {}
    for row in np.flatnonzero(subject.clips.usable):
        groups.setdefault((int(phones[row, 1]), int(phones[row, 2]), int(phones[row, 3])), []).append(row)
    out: dict[tuple[int, int], dict[int, tuple[np.ndarray, int]]] = {}
    for (left, centre, right), rows in groups.items():
        out.setdefault((left, right), {})[centre] = (lips[rows, 1].reshape(len(rows), -1).mean(axis=0), len(rows))
    return out


def matched_distances(means, min_weight: int) -> dict[frozenset[str], float]:
    """Mean matched-context distance of every phoneme pair seen in a shared context often enough."""
    total: dict[frozenset[str], float] = {}
    weight: dict[frozenset[str], float] = {}
    for by_centre in means.values():
        for (a, (ma, na)), (b, (mb, nb)) in itertools.combinations(sorted(by_centre.items()), 2):
            pair = frozenset((PHONES[a], PHONES[b]))
            w = min(na, nb)
            total[pair] = total.get(pair, 0.0) + w * float(np.linalg.norm(ma - mb))
            weight[pair] = weight.get(pair, 0.0) + w
    return {pair: total[pair] / weight[pair] for pair in total if weight[pair] >= min_weight}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--work", type=Path, default=reconstruct.ROOT / "out" / "bench" / "reconstruct")
    parser.add_argument("--min-clips", type=int, default=5, help="clips in shared contexts a pair needs")
    parser.add_argument("--workers", type=int, default=2)
    add_json_option(parser)
    args = parser.parse_args()
    clips, _, _ = reconstruct.split(None, 40, None)
    subject, _ = reconstruct.subject_of(args.work, clips, args.workers, False)
    distance = matched_distances(context_means(subject), args.min_clips)
    between = np.mean([d for pair, d in distance.items() if len({VISEME_OF[p] for p in pair}) == 2])
    print(f"{len(distance)} phoneme pairs measured in shared contexts; mean distance between classes {between:.3f}")
    print("INTRA_CLASS_DISTANCE = {")
    for c in VISEME_CLASSES:
        for a, b in itertools.combinations(c.phonemes, 2):
            pair = frozenset((a, b))
            if pair in distance:
                value = float(np.clip(distance[pair] / between, 0.05, 0.95))
                print(f"    frozenset(({a!r}, {b!r})): {value:.2f},  # raw {distance[pair]:.3f}")
            else:
                print(f"    # {a}-{b}: not measurable here (fewer than {args.min_clips} clips in shared contexts)")
    print("}")
    print("\nfor comparison, the closest pairs of different classes (relative distance):")
    across = sorted((d / between, tuple(sorted(pair))) for pair, d in distance.items() if len({VISEME_OF[p] for p in pair}) == 2)
    for value, pair in across[:12]:
        print(f"  {pair[0]}-{pair[1]} {value:.2f}")
    save("viseme_similarity", {"mean_between_classes": float(between), "pairs": [
        {"pair": sorted(pair), "raw": float(d), "relative": float(d / between),
         "same_class": len({VISEME_OF[p] for p in pair}) == 1} for pair, d in sorted(distance.items(), key=lambda x: sorted(x[0]))]},
        args.json)


if __name__ == "__main__":
    main()
