"""Free phone recognition: a loop over all phone HMMs weighted by a phone bigram.

Used when no transcript is given. The bigram :class:`PhoneBigram` is estimated from phone
sequences (the lexicon's pronunciations of training text, see :mod:`tools.train`) with
add-k smoothing, so any phone may follow any other, just less likely. The language-model scale
and the phone insertion penalty balance the bigram against the acoustics; they were tuned on 41
GRID training clips (every 20th training id; scale 1-8 by penalty -8..0, phone error rate
11.3 % at 5 and -4, 13.3 % at 3 and -4, flat beyond 5).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rewrite.audio import decode
from rewrite.audio.acoustic import PhoneModel
from rewrite.audio.features import frame_time
from rewrite.audio.segmentation import Interval

LM_SCALE = 5.0
INSERTION_PENALTY = -4.0

SPHINX_LM_SCALE = 2.0
SPHINX_INSERTION_PENALTY = -4.0
"""The Sphinx model's settings, with the bigram of the dictionary's pronunciations
(``models/sphinx-en-us/phone_bigram.npz``, made by :mod:`tools.sphinx_bigram`); tuned on 10 real recordings
of other speakers (Debian ``pocketsphinx-testdata``: 5 LibriVox sentences, 5 "cards" commands;
scale 1-5 by penalty -8..0: PER 44.1-50.0 %, 45.1 % here, every neighbour within 1 point; the
GRID bigram: 50.0-59.6 %), never on the ``speech/`` recordings it is measured on."""


@dataclass(frozen=True)
class PhoneBigram:
    """``logprob[i, j] = log P(phone j | phone i)`` over :attr:`phones` (``sil`` included)."""

    phones: tuple[str, ...]
    logprob: np.ndarray

    @classmethod
    def estimate(cls, sequences: Iterable[Sequence[str]], phones: Sequence[str], k: float = 0.1) -> "PhoneBigram":
        """Add-``k`` smoothed bigram of phone sequences (each should start and end with ``sil``)."""
        index = {p: i for i, p in enumerate(phones)}
        counts = np.full((len(phones), len(phones)), k)
        for seq in sequences:
            ids = [index["sil" if p == "sp" else p] for p in seq]
            np.add.at(counts, (ids[:-1], ids[1:]), 1.0)
        return cls(tuple(phones), np.log(counts / counts.sum(axis=1, keepdims=True)).astype(np.float32))

    def save(self, path: str | Path) -> None:
        np.savez_compressed(path, phones=np.array(self.phones), logprob=self.logprob)

    @classmethod
    def load(cls, path: str | Path) -> "PhoneBigram":
        with np.load(path, allow_pickle=False) as data:
            return cls(tuple(str(p) for p in data["phones"]), data["logprob"])


def phone_loop_graph(model: PhoneModel, bigram: PhoneBigram, *, lm_scale: float = LM_SCALE,
                     insertion_penalty: float = INSERTION_PENALTY) -> decode.Graph:
    """Every phone HMM once; the exit of phone i enters phone j with ``lm_scale * log P(j|i) + penalty``."""
    builder = decode.GraphBuilder()
    firsts, exits = [], []
    for phone in model.phones:
        node, leave = decode.add_phone(builder, model, phone, -1, [])
        firsts.append(node - 2)
        exits.append((node, leave))
    sil = bigram.phones.index("sil")
    for j, phone in enumerate(model.phones):
        col = bigram.phones.index(phone)
        builder.init[firsts[j]] = float(lm_scale * bigram.logprob[sil, col])
        for i, other in enumerate(model.phones):
            src, leave = exits[i]
            row = bigram.phones.index(other)
            builder.add_edge(src, firsts[j], leave + float(lm_scale * bigram.logprob[row, col]) + insertion_penalty)
    for node, leave in exits:
        builder.final[node] = leave
    return builder.build(forward_only=False)


def recognize_features(model: PhoneModel, bigram: PhoneBigram, feats: np.ndarray, *,
                       lm_scale: float = LM_SCALE, insertion_penalty: float = INSERTION_PENALTY,
                       loglik: np.ndarray | None = None, progress: Callable[[float], None] | None = None) -> tuple[list[Interval], np.ndarray]:
    """Decode the phones of feature frames; returns phone intervals (with scores) and the state path."""
    graph = phone_loop_graph(model, bigram, lm_scale=lm_scale, insertion_penalty=insertion_penalty)
    graph, loglik, phone_ll, columns = decode.scored_graph(model, graph, feats, loglik)
    path = decode.viterbi(loglik, graph, beam=200.0, progress=progress)
    posterior = decode.phone_posteriors(phone_ll)
    phone_of_node = np.array([model.phone_index(graph.phone_labels[p]) for p in graph.node_phone])
    frame_post = posterior[np.arange(path.size), phone_of_node[path]]
    phones = [Interval(graph.phone_labels[graph.node_phone[node]], frame_time(a), frame_time(b),
                       float(frame_post[a:b].mean()))
              for a, b, node in decode.segments(path, graph)]
    return phones, columns[graph.node_state[path]]


def phone_errors(ref_words: Sequence[Sequence[Sequence[str]]], hyp: Sequence[str]) -> int:
    """Phone errors of a recognised phone string: fewest edits turning it into a reading of the reference.

    ``ref_words`` lists, per reference word, its alternative pronunciations: the reference phone
    string is the concatenation that is closest to the hypothesis (so neither system is penalised
    for choosing a valid pronunciation the dictionary lists second).
    """
    m = len(hyp)
    # best[j]: fewest edits turning hyp[:j] into a reading of the words so far
    best = np.arange(m + 1, dtype=np.int64)
    for prons in ref_words:
        new = np.full(m + 1, np.iinfo(np.int64).max // 2)
        for pron in prons:
            row = best.copy()
            for phone in pron:
                nxt = np.empty_like(row)
                nxt[0] = row[0] + 1
                for j in range(1, m + 1):
                    nxt[j] = min(row[j] + 1, nxt[j - 1] + 1, row[j - 1] + (hyp[j - 1] != phone))
                row = nxt
            new = np.minimum(new, row)
        best = new
    return int(best[m])
