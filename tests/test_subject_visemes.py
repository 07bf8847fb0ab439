"""The viseme table and the phoneme-context distance D_p."""

from __future__ import annotations

import numpy as np
import pytest

from rewrite.audio.phones import PHONEMES, SIL, VOWELS
from rewrite.subject.clips import contexts
from rewrite.subject.visemes import (CONTEXT_WEIGHTS, DEFAULT_INTRA_CLASS_DISTANCE, INTRA_CLASS_DISTANCE, PHONE_DISTANCE,
                                     PHONE_INDEX, PHONES, VISEME_CLASSES, VISEME_OF, context_distance,
                                     phone_distance_matrix)


def test_26_classes_10_consonant_15_vowel_1_silence():
    kinds = [c.kind for c in VISEME_CLASSES]
    assert len(VISEME_CLASSES) == 26
    assert (kinds.count("consonant"), kinds.count("vowel"), kinds.count("silence")) == (10, 15, 1)
    assert [c.number for c in VISEME_CLASSES] == list(range(1, 27))


def test_every_phone_in_exactly_one_class_of_its_kind():
    members = [p for c in VISEME_CLASSES for p in c.phonemes]
    assert sorted(members) == sorted(PHONEMES + (SIL,))
    for c in VISEME_CLASSES:
        for p in c.phonemes:
            expected = "silence" if p == SIL else "vowel" if p in VOWELS else "consonant"
            assert c.kind == expected, (p, c.name)
        assert c.reason


def test_the_papers_known_classes():
    def same(*phones):
        return len({VISEME_OF[p] for p in phones}) == 1

    assert same("CH", "JH", "SH", "ZH") and VISEME_OF["CH"] == 1
    assert same("K", "G", "N", "L") and VISEME_OF["K"] == 2
    assert same("P", "B", "M")
    assert VISEME_OF[SIL] == 26
    # bilabials, labiodentals and rounded glides are told apart
    assert len({VISEME_OF[p] for p in ("P", "F", "W", "TH", "T")}) == 5


def test_phone_distance_values():
    d = PHONE_DISTANCE
    n = len(PHONES)
    assert d.shape == (n, n)
    assert np.allclose(np.diag(d), 0) and np.allclose(d, d.T)
    for a in PHONES:
        for b in PHONES:
            value = d[PHONE_INDEX[a], PHONE_INDEX[b]]
            if a == b:
                continue
            if VISEME_OF[a] == VISEME_OF[b]:
                assert 0 < value < 1, (a, b, value)
            else:
                assert value == 1, (a, b)


def test_intra_class_values_come_from_the_table_or_the_default():
    d = phone_distance_matrix({frozenset(("P", "B")): 0.2})
    assert d[PHONE_INDEX["P"], PHONE_INDEX["B"]] == pytest.approx(0.2)
    assert d[PHONE_INDEX["P"], PHONE_INDEX["M"]] == pytest.approx(DEFAULT_INTRA_CLASS_DISTANCE)
    for pair, value in INTRA_CLASS_DISTANCE.items():
        a, b = sorted(pair)
        assert VISEME_OF[a] == VISEME_OF[b] and 0 < value < 1


def test_context_distance_weights_the_centre_most():
    assert CONTEXT_WEIGHTS.sum() == pytest.approx(1)
    assert CONTEXT_WEIGHTS.argmax() == 2
    assert CONTEXT_WEIGHTS[1] == CONTEXT_WEIGHTS[3] and CONTEXT_WEIGHTS[0] == CONTEXT_WEIGHTS[4] < CONTEXT_WEIGHTS[1]

    # "teapot": T IY P AA T; compare the context of IY with variants
    target = contexts(["T", "IY", "P", "AA", "T"])[1]
    def dp(*labels):
        return float(context_distance(contexts(list(labels))[1][None], target)[0])

    assert dp("T", "IY", "P", "AA", "T") == 0
    assert dp("T", "IY", "B", "AA", "T") == pytest.approx(CONTEXT_WEIGHTS[3] * PHONE_DISTANCE[PHONE_INDEX["P"], PHONE_INDEX["B"]])
    assert dp("T", "IY", "K", "AA", "T") == pytest.approx(CONTEXT_WEIGHTS[3])      # other class on the right
    assert dp("T", "AA", "P", "AA", "T") == pytest.approx(CONTEXT_WEIGHTS[2])      # other centre: the biggest single change
    # every phone of another class but the silence before the word: all weight but left2's
    assert dp("K", "AA", "K", "IY", "K") == pytest.approx(1.0 - CONTEXT_WEIGHTS[0])
