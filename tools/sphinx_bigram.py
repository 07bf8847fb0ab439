"""The phone bigram of free recognition with the Sphinx model: ``python -m tools.sphinx_bigram --out models/sphinx-en-us``.

Every dictionary word's first pronunciation, ``sil`` at both ends, add-0.1 smoothed: general
English phonotactics (the GRID bigram of :mod:`tools.train` knows only GRID's 51 words). Writes
``phone_bigram.npz``, always the same for the same lexicon.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from rewrite.audio.lexicon import Lexicon, default_lexicon
from rewrite.audio.phones import PHONEMES, SIL
from rewrite.audio.recognize import PhoneBigram


def lexicon_bigram(lexicon: Lexicon, phones: tuple[str, ...] = PHONEMES + (SIL,)) -> PhoneBigram:
    """Phone bigram of every word's first pronunciation in ``lexicon``, ``sil`` at both ends."""
    seqs = [("sil",) + tuple(lexicon.pronunciations(word)[0]) + ("sil",) for word in lexicon.words()]
    return PhoneBigram.estimate(seqs, phones)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m tools.sphinx_bigram", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="model folder, e.g. models/sphinx-en-us")
    args = parser.parse_args(argv)
    lexicon_bigram(default_lexicon()).save(args.out / "phone_bigram.npz")
    print(f"wrote {args.out / 'phone_bigram.npz'}")


if __name__ == "__main__":
    main()
