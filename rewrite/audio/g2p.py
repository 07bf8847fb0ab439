"""Letter-to-sound rules for words the dictionary lacks: a joint-sequence (graphone) n-gram model.

A *graphone* pairs a chunk of 1-2 letters with 0-2 phones (``ph``:``F``, ``x``:``K S``, ``e``:
nothing). Training (:mod:`rewrite.audio.g2p_train`, run once at development time on CMUdict)
aligns every dictionary word with its pronunciation into graphones by EM, then fits a
Kneser-Ney smoothed n-gram model over graphone sequences (Bisani & Ney, "Joint-sequence models
for grapheme-to-phoneme conversion", Speech Communication 2008). Converting a word is a beam
search over the ways of cutting its letters into graphones, scored by that n-gram model; the
phones of the best path are the pronunciation.

The shipped parameters are ``models/g2p/graphones.npz`` (see ``models/g2p/README.md``); the
runtime is pure Python + numpy, no network.
"""

from __future__ import annotations

import functools
import heapq
import math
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


@dataclass(frozen=True)
class Graphone:
    letters: str
    phones: tuple[str, ...]


class G2P:
    """A trained graphone n-gram model; :meth:`predict` is the letter-to-sound conversion.

    Parameters
    ----------
    graphones
        The inventory; ids 0 and 1 are the boundaries ``<s>`` and ``</s>``.
    logprob
        Per order ``k`` (1-based), a dict from an n-gram (tuple of ``k`` ids, history first) to
        its natural-log probability.
    logbackoff
        Per order ``k``, a dict from a history (tuple of ``k - 1`` ids) to the log weight by
        which the shorter history's probability is scaled when the n-gram is unseen.
    """

    def __init__(self, graphones: list[Graphone], logprob: list[dict], logbackoff: list[dict]):
        self.graphones = graphones
        self.order = len(logprob)
        self._logprob = logprob
        self._logbackoff = logbackoff
        self._by_letters: dict[str, list[int]] = {}
        for gid, g in enumerate(graphones):
            if gid > END:
                self._by_letters.setdefault(g.letters, []).append(gid)
        self._unknown = math.log(1e-9)

    # --------------------------------------------------------------------------- scoring
    def logprob(self, history: tuple[int, ...], gid: int) -> float:
        """Back-off log probability of graphone ``gid`` after ``history`` (oldest first)."""
        penalty = 0.0
        for start in range(len(history) + 1):
            context = history[start:]
            k = len(context) + 1
            if k > self.order:
                continue
            value = self._logprob[k - 1].get(context + (gid,))
            if value is not None:
                return penalty + value
            penalty += self._logbackoff[k - 1].get(context, 0.0)
        return penalty + self._unknown

    # --------------------------------------------------------------------------- decoding
    def predict(self, word: str, n: int = 1) -> list[tuple[str, ...]]:
        """The ``n`` most likely pronunciations of ``word`` (phones of the phone set, no stress).

        Letters outside :data:`LETTERS` are ignored; a word with none left (or only silent
        letters) has no pronunciation: an empty list. Never raises for any string.
        """
        letters = "".join(ch for ch in word.lower() if ch in LETTERS)
        if not letters:
            return []
        # beam[i]: hypotheses that have consumed i letters: (-score, history, phones)
        beams: list[list[tuple[float, tuple[int, ...], tuple[str, ...]]]] = [[] for _ in range(len(letters) + 1)]
        beams[0] = [(0.0, (START,), ())]
        keep = self.order - 1
        finished: list[tuple[float, tuple[str, ...]]] = []
        for i in range(len(letters)):
            hyps = heapq.nsmallest(BEAM, _merge(beams[i]))
            beams[i] = []
            for cost, history, phones in hyps:
                extended = False
                for size in range(1, MAX_LETTERS + 1):
                    chunk = letters[i:i + size]
                    if len(chunk) < size:
                        break
                    for gid in self._by_letters.get(chunk, ()):
                        g = self.graphones[gid]
                        step = cost - self.logprob(history, gid)
                        beams[i + size].append((step, (history + (gid,))[-keep:], phones + g.phones))
                        extended = True
                if not extended:  # a letter the model never saw alone: skip it silently
                    beams[i + 1].append((cost + 20.0, history, phones))
        for cost, history, phones in _merge(beams[len(letters)]):
            finished.append((cost - self.logprob(history, END), phones))
        best: dict[tuple[str, ...], float] = {}
        for cost, phones in finished:
            best[phones] = min(cost, best.get(phones, math.inf))
        ranked = sorted(best.items(), key=lambda item: item[1])
        return [phones for phones, _ in ranked if phones][:n]

    # --------------------------------------------------------------------------- files
    def save(self, path: str | Path) -> None:
        """Write the model as a compressed ``.npz`` (ids as int16, log probabilities float32)."""
        arrays: dict[str, np.ndarray] = {
            "letters": np.array([g.letters for g in self.graphones]),
            "phones": np.array([" ".join(g.phones) for g in self.graphones]),
        }
        for k in range(1, self.order + 1):
            items = self._logprob[k - 1]
            arrays[f"ngram{k}"] = np.array(list(items.keys()), dtype=np.int16).reshape(len(items), k)
            arrays[f"logprob{k}"] = np.array(list(items.values()), dtype=np.float32)
            backoff = self._logbackoff[k - 1]
            arrays[f"history{k}"] = np.array(list(backoff.keys()), dtype=np.int16).reshape(len(backoff), k - 1)
            arrays[f"logbackoff{k}"] = np.array(list(backoff.values()), dtype=np.float32)
        np.savez_compressed(path, order=np.array(self.order), **arrays)

    @classmethod
    def load(cls, path: str | Path) -> G2P:
        with np.load(path) as data:
            order = int(data["order"])
            graphones = [Graphone(str(l), tuple(str(p).split())) for l, p in zip(data["letters"], data["phones"])]
            logprob, logbackoff = [], []
            for k in range(1, order + 1):
                logprob.append(dict(zip(map(tuple, data[f"ngram{k}"].tolist()), data[f"logprob{k}"].tolist())))
                logbackoff.append(dict(zip(map(tuple, data[f"history{k}"].tolist()), data[f"logbackoff{k}"].tolist())))
        return cls(graphones, logprob, logbackoff)


def _merge(hyps: list[tuple[float, tuple[int, ...], tuple[str, ...]]]):
    """Recombine hypotheses with the same n-gram history and phones, keeping the cheapest."""
    best: dict[tuple, tuple[float, tuple[int, ...], tuple[str, ...]]] = {}
    for hyp in hyps:
        key = (hyp[1], hyp[2])
        if key not in best or hyp[0] < best[key][0]:
            best[key] = hyp
    return list(best.values())


@functools.lru_cache(maxsize=1)
def default_g2p() -> G2P:
    """The shipped model (``models/g2p/graphones.npz``), loaded once per process."""
    return G2P.load(model_path("g2p", "graphones.npz"))
