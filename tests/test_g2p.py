"""The letter-to-sound model: shipped, accurate on held-out words, smoothing that normalises."""

from __future__ import annotations

import math
import time
from collections import defaultdict
from pathlib import Path

import pytest

from tools import g2p_train
from rewrite.audio.g2p import END, START, G2P, Graphone, default_g2p
from rewrite.audio.phones import PHONEMES
from rewrite.resources import model_path


@pytest.fixture(scope="module")
def model() -> G2P:
    return default_g2p()


def test_shipped_model_is_small() -> None:
    assert model_path("g2p", "graphones.npz").stat().st_size < 5e6
    assert model_path("g2p", "README.md").read_text().count("word accuracy") == 1


def test_held_out_cmudict_words_are_mostly_right(model: G2P) -> None:
    """A slice of the words training never saw: word accuracy and phone error rate."""
    held: dict[str, list[tuple[str, ...]]] = defaultdict(list)
    for word, phones in g2p_train.cmudict_entries():
        if g2p_train.is_held_out(word):
            held[word].append(phones)
    sample = dict(sorted(held.items())[::100])  # 62 words, a few seconds
    accuracy, per, n = g2p_train.evaluate(model, sample)
    assert n == 62
    assert accuracy > 0.55 and per < 0.12, (accuracy, per)


@pytest.mark.parametrize(("word", "expected"), [
    ("blick", ("B", "L", "IH", "K")),
    ("sheep", ("SH", "IY", "P")),
    ("phone", ("F", "OW", "N")),
])
def test_regular_spellings(model: G2P, word: str, expected: tuple[str, ...]) -> None:
    assert expected in model.predict(word, n=3)


@pytest.mark.parametrize("junk", ["", "'''", "123", "ééé", "zzxq", "x" * 60, "A-B_C", "😀"])
def test_any_string_is_converted_without_error(model: G2P, junk: str) -> None:
    started = time.perf_counter()
    result = model.predict(junk, n=2)
    assert time.perf_counter() - started < 10.0  # bounded even for 60 letters on a busy machine
    assert all(phones and all(p in PHONEMES for p in phones) for phones in result)
    assert (result == []) == (not any(ch.isascii() and ch.isalpha() for ch in junk))


def test_n_best_are_distinct(model: G2P) -> None:
    options = model.predict("tomato", n=4)
    assert len(options) == len(set(options)) >= 2


def test_kneser_ney_distributions_sum_to_one() -> None:
    sequences = [[START, 2, 3, 4, END], [START, 2, 4, END], [START, 3, 3, 2, END], [START, 4, END]]
    vocabulary = 5
    logprob, logbackoff = g2p_train.kneser_ney(sequences, order=3, vocab_size=vocabulary, min_count_high=1)
    graphones = [Graphone("<s>", ()), Graphone("</s>", ())] + [Graphone(c, (p,)) for c, p in (("a", "AA"), ("b", "B"), ("c", "K"))]
    model = G2P.from_ngrams(graphones, logprob, logbackoff)
    for history in [(START,), (START, 2), (2, 3), (3, 3), (4, 4), ()]:
        total = sum(math.exp(model.logprob(history, w)) for w in range(vocabulary))
        assert total == pytest.approx(1.0, abs=1e-6), history  # float32 tables


def test_em_alignment_finds_digraphs_and_silent_letters() -> None:
    pairs = g2p_train.cmudict_entries()[::150]  # ~900 pronunciations: enough to find the patterns
    prob = g2p_train.align_em(pairs, iterations=3, log=lambda _: None)
    path = g2p_train.viterbi_segment("phone", ("F", "OW", "N"), prob)
    assert path[0] == ("ph", ("F",)) and "".join(letters for letters, _ in path) == "phone"
    assert path[-1] in (("e", ()), ("ne", ("N",)))  # the final e is silent either way
    assert g2p_train.viterbi_segment("box", ("B", "AA", "K", "S"), prob)[-1] == ("x", ("K", "S"))


def test_save_and_load_give_the_same_predictions(model: G2P, tmp_path: Path) -> None:
    model.save(tmp_path / "m.npz")
    again = G2P.load(tmp_path / "m.npz")
    for word in ("zorblax", "quixotic", "nguyen"):
        assert again.predict(word, n=2) == model.predict(word, n=2)
