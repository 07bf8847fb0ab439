"""Scoring helpers of ``bench/align.py``: boundary errors (phone errors: ``rewrite.audio.recognize``).

Kept apart from the benchmark driver so the arithmetic can be read (and checked) on its own.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

SILENCES = frozenset({"sil", "sp"})


def word_boundary_errors(ref: Sequence[tuple[str, float, float]], hyp: Sequence[tuple[str, float, float]]) -> list[float]:
    """|start error| and |end error| of each word, pairing the i-th reference and hypothesis word.

    Both sides align the same transcript, so the words correspond one to one; a hypothesis
    missing words (a system failure, or a word our aligner skipped as not heard) is paired by
    label in order, and each missing word counts its boundaries as errors of 1 s.
    """
    if len(hyp) == len(ref):
        return [e for (_, start, end), (_, h_start, h_end) in zip(ref, hyp) for e in (abs(h_start - start), abs(h_end - end))]
    errors, j = [], 0
    for label, start, end in ref:
        if j < len(hyp) and hyp[j][0] == label:
            errors += [abs(hyp[j][1] - start), abs(hyp[j][2] - end)]
            j += 1
        else:
            errors += [1.0, 1.0]
    return errors


def _edit_pairs(ref: Sequence[str], hyp: Sequence[str]) -> list[tuple[int, int]]:
    """Index pairs of equal labels on a minimum edit-distance alignment of two label sequences."""
    n, m = len(ref), len(hyp)
    cost = np.zeros((n + 1, m + 1), dtype=np.int32)
    cost[:, 0] = np.arange(n + 1)
    cost[0, :] = np.arange(m + 1)
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            cost[i, j] = min(cost[i - 1, j] + 1, cost[i, j - 1] + 1, cost[i - 1, j - 1] + (ref[i - 1] != hyp[j - 1]))
    pairs, i, j = [], n, m
    while i > 0 and j > 0:
        if cost[i, j] == cost[i - 1, j - 1] + (ref[i - 1] != hyp[j - 1]):
            if ref[i - 1] == hyp[j - 1]:
                pairs.append((i - 1, j - 1))
            i, j = i - 1, j - 1
        elif cost[i, j] == cost[i - 1, j] + 1:
            i -= 1
        else:
            j -= 1
    return pairs[::-1]


def phone_boundary_pairs(ref: Sequence[tuple[str, float, float]],
                         hyp: Sequence[tuple[str, float, float]]) -> list[tuple[float, float]]:
    """``(reference time, hypothesis time)`` of the start and the end of every phone both sides agree on.

    Silences are dropped; the two phone strings are aligned by edit distance (the systems may
    choose different pronunciations). Reference phones with no match in the hypothesis are not
    paired; the benchmark reports how many matched.
    """
    r = [p for p in ref if p[0] not in SILENCES]
    h = [p for p in hyp if p[0] not in SILENCES]
    pairs = []
    for i, j in _edit_pairs([p[0] for p in r], [p[0] for p in h]):
        pairs += [(r[i][1], h[j][1]), (r[i][2], h[j][2])]
    return pairs


def phone_boundary_errors(ref: Sequence[tuple[str, float, float]], hyp: Sequence[tuple[str, float, float]]) -> list[float]:
    """Absolute boundary errors of the phones both sides agree on (:func:`phone_boundary_pairs`)."""
    return [abs(h - r) for r, h in phone_boundary_pairs(ref, hyp)]


def matched_word_errors(ref: Sequence[tuple[str, float, float]], hyp: Sequence[tuple[str, float, float]]) -> list[float]:
    """|start error| and |end error| of the words both sides agree on (labels compared lower case,
    paired by edit distance: one side may list noise markers the other leaves out); a failed
    alignment (no words) counts every reference boundary as an error of 1 s."""
    if not hyp:
        return [1.0] * (2 * len(ref))
    pairs = _edit_pairs([w[0].lower() for w in ref], [w[0].lower() for w in hyp])
    return [e for i, j in pairs for e in (abs(hyp[j][1] - ref[i][1]), abs(hyp[j][2] - ref[i][2]))]


def summary(errors: Sequence[float], tolerances: Sequence[float] = (0.020,)) -> dict[str, float]:
    """Share of errors within each tolerance (percent) and the mean absolute error (ms)."""
    e = np.asarray(errors, dtype=np.float64)
    out = {f"within_{int(round(t * 1000))}ms": float(100.0 * np.mean(e <= t + 1e-9)) if e.size else float("nan")
           for t in tolerances}
    out["mae_ms"] = float(1000.0 * e.mean()) if e.size else float("nan")
    out["n"] = int(e.size)
    return out
