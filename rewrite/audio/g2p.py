"""Letter-to-sound rules for words the dictionary lacks: a joint-sequence (graphone) n-gram model.

A *graphone* pairs a chunk of 1-2 letters with 0-2 phones (``ph``:``F``, ``x``:``K S``, ``e``:
nothing). Training (:mod:`tools.g2p_train`, run once at development time on CMUdict)
aligns every dictionary word with its pronunciation into graphones by EM, then fits a
Kneser-Ney smoothed n-gram model over graphone sequences (Bisani & Ney, "Joint-sequence models
for grapheme-to-phoneme conversion", Speech Communication 2008). Converting a word is a beam
search over the ways of cutting its letters into graphones, scored by that n-gram model; the
phones of the best paths are the pronunciations.

Storage and run time: per order, the n-grams (int16 graphone ids) with their log probabilities,
and the histories with their back-off weights. Loaded, each n-gram becomes a 64-bit hash code
in a sorted array, so scoring all of a beam's extensions is a few vectorised ``searchsorted``
calls, pure numpy.
The shipped parameters are ``models/g2p/graphones.npz`` (see ``models/g2p/README.md``).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rewrite.resources import model_path

START, END = 0, 1
"""Ids of the word-boundary graphones ``<s>`` and ``</s>``."""

LETTERS = frozenset("abcdefghijklmnopqrstuvwxyz'")
"""The letters the model was trained on; anything else in a word is ignored."""

MAX_LETTERS = 2
BEAM = 40
_SKIP_COST = 20.0  # cost of skipping a letter no graphone covers (never happens for a-z)
_MULTIPLIER = np.uint64(0x9E3779B97F4A7C15)


@dataclass(frozen=True)
class Graphone:
    letters: str
    phones: tuple[str, ...]


def ngram_codes(ids: np.ndarray) -> np.ndarray:
    """64-bit codes of n-grams, one per row of ``ids`` (``(M, k)`` graphone ids, oldest first).

    A polynomial hash modulo 2**64; the trainer checks that the stored n-grams do not collide,
    and a query colliding with a stored n-gram has a chance of about one in 10**13.
    """
    ids = np.asarray(ids, dtype=np.int64)
    code = np.zeros(ids.shape[0], dtype=np.uint64)
    with np.errstate(over="ignore"):
        for column in range(ids.shape[1]):
            code = code * _MULTIPLIER + (ids[:, column].astype(np.uint64) + np.uint64(1))
    return code


class _Table:
    """Sorted codes -> values; :meth:`get` answers many queries at once."""

    def __init__(self, codes: np.ndarray, values: np.ndarray):
        order = np.argsort(codes, kind="stable")
        self.codes = np.ascontiguousarray(codes[order], dtype=np.uint64)
        self.values = np.ascontiguousarray(values[order], dtype=np.float32)

    def get(self, queries: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(values, found)`` for an array of codes; values are 0 where not found."""
        if self.codes.size == 0:
            return np.zeros(queries.size, np.float32), np.zeros(queries.size, bool)
        index = np.minimum(np.searchsorted(self.codes, queries), self.codes.size - 1)
        found = self.codes[index] == queries
        return np.where(found, self.values[index], 0.0), found


class G2P:
    """A trained graphone n-gram model; :meth:`predict` is the letter-to-sound conversion.

    Parameters
    ----------
    graphones
        The inventory; ids 0 and 1 are the boundaries ``<s>`` and ``</s>``.
    tables
        Per order ``k`` = 1..N: ``(n-gram ids (M, k), log probabilities (M,), history ids
        (C, k - 1), log back-off weights (C,))``, ids oldest first. Natural logs of
        an interpolated model in back-off form: an unseen n-gram gets its history's back-off
        weight times the probability under the history one shorter.
    """

    def __init__(self, graphones: Sequence[Graphone], tables: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]):
        self.graphones = list(graphones)
        self.order = len(tables)
        self._tables = [tuple(np.asarray(a) for a in t) for t in tables]
        self._grams = [_Table(ngram_codes(ids), values) for ids, values, _, _ in self._tables]
        self._histories = [_Table(ngram_codes(ids), values) for _, _, ids, values in self._tables]
        self._log_uniform = -math.log(len(self.graphones))
        by_letters: dict[str, list[int]] = {}
        for gid, g in enumerate(self.graphones):
            if gid > END:
                by_letters.setdefault(g.letters, []).append(gid)
        self._by_letters = {k: np.array(v, dtype=np.int64) for k, v in by_letters.items()}

    @classmethod
    def from_ngrams(cls, graphones: Sequence[Graphone], logprob: Sequence[Mapping[tuple[int, ...], float]],
                    logbackoff: Sequence[Mapping[tuple[int, ...], float]]) -> G2P:
        """Build from per-order dicts ``{n-gram tuple: log p}`` and ``{history tuple: log weight}``.

        Raises ValueError if two stored n-grams share a hash code (then change ``_MULTIPLIER``).
        """
        tables = []
        for k, (grams, backoff) in enumerate(zip(logprob, logbackoff), 1):
            gram_ids = np.array(list(grams), dtype=np.int16).reshape(len(grams), k)
            hist_ids = np.array(list(backoff), dtype=np.int16).reshape(len(backoff), k - 1)
            for ids in (gram_ids, hist_ids):
                if len(np.unique(ngram_codes(ids))) != len(ids):
                    raise ValueError(f"hash collision among the order-{k} n-grams; change _MULTIPLIER")
            tables.append((gram_ids, np.array(list(grams.values()), np.float32),
                           hist_ids, np.array(list(backoff.values()), np.float32)))
        return cls(graphones, tables)

    # --------------------------------------------------------------------------- scoring
    def score(self, suffixes: np.ndarray, lengths: np.ndarray, gids: np.ndarray) -> np.ndarray:
        """Log probabilities of graphones ``gids`` after the hypotheses' histories, all at once.

        A history is given by ``suffixes[:, j]``, the :func:`ngram_codes` code of its last ``j``
        ids (``j = 0 .. N - 1``), and ``lengths``, how many ids it has (fewer near the word start).
        """
        total = np.zeros(len(gids), dtype=np.float64)
        pending = np.ones(len(gids), dtype=bool)
        step = gids.astype(np.uint64) + np.uint64(1)
        with np.errstate(over="ignore"):
            for k in range(self.order, 0, -1):
                rows = np.flatnonzero(pending & (lengths >= k - 1))
                if rows.size == 0:
                    continue
                context = suffixes[rows, k - 1]
                value, found = self._grams[k - 1].get(context * _MULTIPLIER + step[rows])
                total[rows[found]] += value[found]
                pending[rows[found]] = False
                weight, _ = self._histories[k - 1].get(context[~found])
                total[rows[~found]] += weight
        total[pending] += self._log_uniform
        return total

    def logprob(self, history: Sequence[int], gid: int) -> float:
        """Log probability of one graphone after ``history`` (ids, oldest first)."""
        suffixes, lengths = self._start()
        for h in history:
            suffixes, lengths = self._extend(suffixes, lengths, np.array([h]))
        return float(self.score(suffixes, lengths, np.array([gid]))[0])

    def _start(self) -> tuple[np.ndarray, np.ndarray]:
        """The history of a word about to begin: empty (``<s>`` is added by :meth:`predict`)."""
        return np.zeros((1, self.order), dtype=np.uint64), np.zeros(1, dtype=np.int64)

    def _extend(self, suffixes: np.ndarray, lengths: np.ndarray, gids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Histories with ``gids`` appended, keeping the last N - 1 ids."""
        grown = np.zeros_like(suffixes)
        with np.errstate(over="ignore"):
            grown[:, 1:] = suffixes[:, :-1] * _MULTIPLIER + (gids.astype(np.uint64) + np.uint64(1))[:, None]
        return grown, np.minimum(lengths + 1, self.order - 1)

    # --------------------------------------------------------------------------- decoding
    def predict(self, word: str, n: int = 1) -> list[tuple[str, ...]]:
        """The ``n`` most likely pronunciations of ``word`` (phones of the phone set, no stress).

        Letters outside :data:`LETTERS` are ignored, and so are apostrophes at either end; a
        word with no letter left (or only silent ones) has no pronunciation: an empty list.
        Never raises for any string.
        """
        letters = "".join(ch for ch in word.lower() if ch in LETTERS).strip("'")
        if not letters:
            return []
        suffixes, lengths = self._extend(*self._start(), np.array([START]))
        start = _Beam(np.zeros(1), suffixes, lengths, [()])
        # pending[i]: blocks of hypotheses that have consumed i letters
        pending: list[list[_Block]] = [[] for _ in range(len(letters) + 1)]
        pending[0].append(_Block(start.costs, suffixes, lengths, start, np.zeros(1, np.int64), np.array([-1])))
        for i in range(len(letters)):
            if not pending[i]:  # no way of cutting the letters ends here
                continue
            hyps = self._prune(pending[i], BEAM)
            pending[i] = []
            extended = False
            for size in range(1, MAX_LETTERS + 1):
                gids = self._by_letters.get(letters[i:i + size]) if i + size <= len(letters) else None
                if gids is None:
                    continue
                extended = True
                rows = np.repeat(np.arange(len(hyps.costs)), len(gids))
                cand = np.tile(gids, len(hyps.costs))
                costs = hyps.costs[rows] - self.score(hyps.suffixes[rows], hyps.lengths[rows], cand)
                suffixes, lengths = self._extend(hyps.suffixes[rows], hyps.lengths[rows], cand)
                pending[i + size].append(_Block(costs, suffixes, lengths, hyps, rows, cand))
            if not extended:  # a letter no graphone covers: skip it
                rows = np.arange(len(hyps.costs))
                pending[i + 1].append(_Block(hyps.costs + _SKIP_COST, hyps.suffixes, hyps.lengths, hyps,
                                             rows, np.full(len(rows), -1)))
        if not pending[len(letters)]:
            return []
        hyps = self._prune(pending[len(letters)], BEAM * 4)
        final = hyps.costs - self.score(hyps.suffixes, hyps.lengths, np.full(len(hyps.costs), END))
        ranked: list[tuple[str, ...]] = []
        for k in np.argsort(final, kind="stable").tolist():
            if hyps.phones[k] and hyps.phones[k] not in ranked:
                ranked.append(hyps.phones[k])
                if len(ranked) == n:
                    break
        return ranked

    def _prune(self, blocks: list[_Block], beam: int) -> _Beam:
        """The ``beam`` cheapest hypotheses, one per n-gram history (Viterbi recombination)."""
        costs = np.concatenate([b.costs for b in blocks])
        suffixes = np.concatenate([b.suffixes for b in blocks])
        lengths = np.concatenate([b.lengths for b in blocks])
        by_cost = np.argsort(costs, kind="stable")
        _, first = np.unique(suffixes[by_cost, -1], return_index=True)
        keep = by_cost[np.sort(first)][:beam]
        offsets = np.cumsum([0] + [len(b.costs) for b in blocks])
        which = np.searchsorted(offsets, keep, side="right") - 1
        phones = []
        for k, b in zip(keep.tolist(), which.tolist()):
            block, row = blocks[b], k - offsets[b]
            gid = int(block.gids[row])
            phones.append(block.beam.phones[block.parents[row]] + (self.graphones[gid].phones if gid >= 0 else ()))
        return _Beam(costs[keep], suffixes[keep], lengths[keep], phones)

    # --------------------------------------------------------------------------- files
    def save(self, path: str | Path) -> None:
        """Write the model as a compressed ``.npz`` (graphone ids as int16: small and exact)."""
        arrays: dict[str, np.ndarray] = {
            "order": np.array(self.order),
            "letters": np.array([g.letters for g in self.graphones]),
            "phones": np.array([" ".join(g.phones) for g in self.graphones]),
        }
        for k, (gram_ids, logprob, hist_ids, logbackoff) in enumerate(self._tables, 1):
            arrays.update({f"ngrams{k}": gram_ids.astype(np.int16), f"logprob{k}": logprob.astype(np.float32),
                           f"histories{k}": hist_ids.astype(np.int16), f"logbackoff{k}": logbackoff.astype(np.float32)})
        np.savez_compressed(path, **arrays)

    @classmethod
    def load(cls, path: str | Path) -> G2P:
        with np.load(path) as data:
            order = int(data["order"])
            graphones = [Graphone(str(l), tuple(str(p).split())) for l, p in zip(data["letters"], data["phones"])]
            tables = [(data[f"ngrams{k}"], data[f"logprob{k}"], data[f"histories{k}"], data[f"logbackoff{k}"])
                      for k in range(1, order + 1)]
        return cls(graphones, tables)


@dataclass(eq=False)
class _Beam:
    """Surviving hypotheses: costs, n-gram histories (see :meth:`G2P.score`) and phones so far."""

    costs: np.ndarray
    suffixes: np.ndarray
    lengths: np.ndarray
    phones: list[tuple[str, ...]]


@dataclass(eq=False)
class _Block:
    """Extensions of a beam, not yet pruned: candidate ``r`` is ``beam.phones[parents[r]]``
    followed by graphone ``gids[r]`` (-1: a skipped letter, no phones)."""

    costs: np.ndarray
    suffixes: np.ndarray
    lengths: np.ndarray
    beam: _Beam
    parents: np.ndarray
    gids: np.ndarray


@functools.lru_cache(maxsize=1)
def default_g2p() -> G2P:
    """The shipped model (``models/g2p/graphones.npz``), loaded once per process."""
    return G2P.load(model_path("g2p", "graphones.npz"))
