"""Viseme classes and the phoneme-context distance D_p of Video Rewrite.

A viseme class is a set of phonemes that look alike on the lips. Video Rewrite (Bregler, Covell
& Slaney 1997, section 4.1) uses 26 classes (10 consonant, 15 vowel, 1 silence) and scores a
candidate triphone clip against a target triphone phone by phone: 0 for the same phoneme, a value
in (0, 1) for another phoneme of the same class, 1 for a phoneme of another class, summed over
the triphone and one more context phone on either side with the centre weighted most.

The table
---------
The consonant classes follow the paper, which refines the consonant visemes that Owens & Blazek
(1985, "Visemes observed by hearing-impaired and normal-hearing adult viewers", J. Speech Hear.
Res. 28:381-393) found in lip-reading confusions: their groups /p b m/, /f v/, /th dh/, /w r/,
/ch jh sh zh/ and the large "tongue-internal" group /t d s z k g n l y h/, which the paper splits
by what the lips and teeth still show. Vowels are not clustered in the paper: each of the 15
ARPAbet vowels is its own class, as in Jeffers & Barley's observation (1971, "Speechreading")
that vowels differ visibly in lip rounding, spreading and jaw opening; our 39-phoneme set has
exactly the paper's 15 vowels. (The issue text writes class 25 as "/IH AE AH/"; the paper lists
the vowel classes as "one each for ... /IY/, /IH/, /AE/, /AH/", and 15 vowel classes over the 15
vowels leave no room for a three-vowel class: /IH/, /AE/, /AH/ are classes 23, 24, 25.) Each
class's ``reason`` says what makes its phonemes look alike.

Intra-class distances
---------------------
The value for two phonemes of one class is *measured* in real footage: how different their lip
shapes are between the same neighbours, relative to two phonemes of different classes between the
same neighbours (see :data:`INTRA_CLASS_DISTANCE` and ``python -m bench.viseme_similarity``, which
produced the numbers on the GRID corpus). Pairs the corpus cannot measure get
:data:`DEFAULT_INTRA_CLASS_DISTANCE`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from rewrite.audio.phones import PHONEMES, SIL

PHONES: tuple[str, ...] = PHONEMES + (SIL,)
"""The labels a clip or target position can carry: 39 phonemes plus ``sil`` (``sp`` folds into it)."""

PHONE_INDEX: dict[str, int] = {p: i for i, p in enumerate(PHONES)}


@dataclass(frozen=True)
class VisemeClass:
    """One viseme class: the paper's number, its phonemes, and why they look alike."""

    number: int
    kind: Literal["consonant", "vowel", "silence"]
    phonemes: tuple[str, ...]
    reason: str

    @property
    def name(self) -> str:
        """``"/P B M/"`` style."""
        return "/" + " ".join(self.phonemes) + "/"


VISEME_CLASSES: tuple[VisemeClass, ...] = (
    VisemeClass(1, "consonant", ("CH", "JH", "SH", "ZH"),
                "paper; Owens & Blazek's /ch jh sh zh/: lips pushed forward and slightly rounded, teeth nearly closed"),
    VisemeClass(2, "consonant", ("K", "G", "N", "L"),
                "paper: articulated by the tongue behind the teeth, lips neutral and the jaw half open, so the "
                "face shows the neighbouring vowels more than the consonant (part of Owens & Blazek's tongue-internal group)"),
    VisemeClass(3, "consonant", ("T", "D", "S", "Z"),
                "paper: alveolar, with the teeth close together and visible and the lips slightly spread "
                "(split from Owens & Blazek's tongue-internal group because the teeth show)"),
    VisemeClass(4, "consonant", ("P", "B", "M"),
                "paper; Owens & Blazek's most reliably seen viseme: both lips closed"),
    VisemeClass(5, "consonant", ("F", "V"),
                "paper; Owens & Blazek: the lower lip touches the upper teeth"),
    VisemeClass(6, "consonant", ("TH", "DH"),
                "paper; Owens & Blazek: the tongue tip shows between the teeth"),
    VisemeClass(7, "consonant", ("W", "R"),
                "paper; Owens & Blazek: lips rounded and protruded, a small opening"),
    VisemeClass(8, "consonant", ("HH",),
                "paper: no articulation of its own; the mouth already takes the following vowel's shape, "
                "so it matches no other consonant"),
    VisemeClass(9, "consonant", ("Y",),
                "paper: palatal glide with spread lips, like a short /IY/ rather than any consonant group"),
    VisemeClass(10, "consonant", ("NG",),
                "paper: velar nasal, usually after a vowel with the jaw held open longer than for /K G N L/"),
    VisemeClass(11, "vowel", ("EH",), "paper: mid-open front vowel, lips spread"),
    VisemeClass(12, "vowel", ("EY",), "paper: diphthong moving from /EH/ towards /IY/ (spreading, closing)"),
    VisemeClass(13, "vowel", ("ER",), "paper: r-coloured vowel, lips slightly rounded and protruded"),
    VisemeClass(14, "vowel", ("UH",), "paper: near-close back vowel, lips loosely rounded"),
    VisemeClass(15, "vowel", ("AA",), "paper: open back vowel, the widest jaw opening"),
    VisemeClass(16, "vowel", ("AO",), "paper: open-mid back vowel, open jaw with rounded lips"),
    VisemeClass(17, "vowel", ("AW",), "paper: diphthong from open /AA/ to rounded /UW/"),
    VisemeClass(18, "vowel", ("AY",), "paper: diphthong from open /AA/ to spread /IY/"),
    VisemeClass(19, "vowel", ("UW",), "paper: close back vowel, tightly rounded, protruded lips"),
    VisemeClass(20, "vowel", ("OW",), "paper: diphthong, rounding increases from mid to close"),
    VisemeClass(21, "vowel", ("OY",), "paper: diphthong from rounded /AO/ to spread /IY/"),
    VisemeClass(22, "vowel", ("IY",), "paper: close front vowel, lips spread widest, jaw nearly closed"),
    VisemeClass(23, "vowel", ("IH",), "paper: near-close front vowel, spread, more open than /IY/"),
    VisemeClass(24, "vowel", ("AE",), "paper: near-open front vowel, jaw open and lips spread"),
    VisemeClass(25, "vowel", ("AH",), "paper: open-mid central vowel (and schwa), lips neutral"),
    VisemeClass(26, "silence", (SIL,), "paper: the mouth at rest, closed or slightly open"),
)
"""The 26 classes in the paper's order; ``number`` is the paper's numbering (1-26)."""

VISEME_OF: dict[str, int] = {p: c.number for c in VISEME_CLASSES for p in c.phonemes}
"""Phone label -> class number."""

VISEME_NUMBER = np.array([VISEME_OF[p] for p in PHONES], dtype=np.int8)
"""Class number of each phone, indexed like :data:`PHONES`."""

DEFAULT_INTRA_CLASS_DISTANCE = 0.5
"""D_p of a phoneme pair within one class that no footage measured: halfway, neither same nor other."""

INTRA_CLASS_DISTANCE: dict[frozenset[str], float] = {
    frozenset(("K", "N")): 0.56, frozenset(("K", "L")): 0.84, frozenset(("N", "L")): 0.95,
    frozenset(("T", "D")): 0.47, frozenset(("T", "S")): 0.69, frozenset(("T", "Z")): 0.77,
    frozenset(("D", "S")): 0.85, frozenset(("D", "Z")): 0.89, frozenset(("S", "Z")): 0.87,
    frozenset(("P", "B")): 0.45, frozenset(("TH", "DH")): 0.90,
}
"""Measured per-position distance of two phonemes of one class (see the module docstring).

Made by ``python -m bench.viseme_similarity`` on the GRID s1 subject of ``bench.reconstruct``: the
lip trajectories of the two phonemes between the same neighbours, relative to phonemes of
different classes between the same neighbours. The GRID vocabulary cannot compare the other
pairs (CH JH SH ZH, K-G, G-N, G-L, P-M, B-M, F-V, W-R occur in too few shared contexts, or not at
all), which keep :data:`DEFAULT_INTRA_CLASS_DISTANCE`.
"""

CONTEXT_WEIGHTS = np.array([0.05, 0.2, 0.5, 0.2, 0.05])
"""Weights of the five positions (left2, left, centre, right, right2) in D_p; they sum to 1.

The paper weights the centre phoneme most and lets the weights "drop smoothly"; the triphone's
own context phones matter next (they shape the clip's first and last frames), the phones one
further out only break ties between otherwise equal clips.
"""


def phone_index(labels: list[str] | tuple[str, ...]) -> np.ndarray:
    """Labels -> indices into :data:`PHONES` (``sp`` counts as ``sil``)."""
    return np.array([PHONE_INDEX[SIL if p == "sp" else p] for p in labels], dtype=np.int8)


def phone_distance_matrix(intra: dict[frozenset[str], float] | None = None) -> np.ndarray:
    """Per-position distance of every phone pair, ``float32[len(PHONES), len(PHONES)]``.

    0 on the diagonal, the intra-class value for two phonemes of one class, 1 otherwise.

    Parameters
    ----------
    intra
        Intra-class distances by pair; :data:`INTRA_CLASS_DISTANCE` when None. Pairs missing from
        it get :data:`DEFAULT_INTRA_CLASS_DISTANCE`.
    """
    intra = INTRA_CLASS_DISTANCE if intra is None else intra
    n = len(PHONES)
    dist = np.ones((n, n), dtype=np.float32)
    for i, a in enumerate(PHONES):
        for j, b in enumerate(PHONES):
            if i == j:
                dist[i, j] = 0.0
            elif VISEME_OF[a] == VISEME_OF[b]:
                dist[i, j] = intra.get(frozenset((a, b)), DEFAULT_INTRA_CLASS_DISTANCE)
    return dist


PHONE_DISTANCE = phone_distance_matrix()
""":func:`phone_distance_matrix` with the shipped intra-class values."""


def context_distance(candidates: np.ndarray, target: np.ndarray, *,
                     distance: np.ndarray = PHONE_DISTANCE, weights: np.ndarray = CONTEXT_WEIGHTS) -> np.ndarray:
    """D_p of candidate contexts against target contexts.

    Parameters
    ----------
    candidates
        ``int[C, 5]`` phone indices (left2, left, centre, right, right2) of the candidate clips.
    target
        ``int[5]`` phone indices of one target position (every candidate against it), or
        ``int[C, 5]``, one target per candidate (row against row).
    distance, weights
        Per-position phone distance (:func:`phone_distance_matrix`) and position weights.

    Returns
    -------
    float32[C]
        Weighted sum of per-position distances, in [0, 1]: 0 only for the same five phonemes.
    """
    per_position = distance[target, candidates]  # (C, 5), broadcast
    return (per_position @ weights.astype(np.float32)).astype(np.float32)
