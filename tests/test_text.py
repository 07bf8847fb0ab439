"""Transcript normalisation: spoken words and the spans they came from."""

from __future__ import annotations

import pytest

from rewrite.audio.lexicon import default_lexicon
from rewrite.audio.text import normalize, number_words, ordinal_words, year_words


def words(text: str) -> list[str]:
    return normalize(text, is_known=default_lexicon().__contains__).words


@pytest.mark.parametrize(("text", "expected"), [
    ("Hello, World!", ["hello", "world"]),
    ("BIN BLUE AT F TWO NOW", ["bin", "blue", "at", "f", "two", "now"]),
    ("I'm sure you don't, y'know.", ["i'm", "sure", "you", "don't", "y'know"]),
    ("yknow um uh", ["yknow", "um", "uh"]),
    ("\u201cQuoted\u201d \u2018words\u2019 it\u2019s", ["quoted", "words", "it's"]),
    ("'cause the students' books", ["'cause", "the", "students'", "books"]),
    ("state-of-the-art x-ray well-known-ish", ["state-of-the-art", "x-ray", "well", "known", "ish"]),
    ("and/or black_white", ["and", "or", "black", "white"]),
    ("café naïve", ["cafe", "naive"]),
    ("The FBI and NASA", ["the", "fbi", "and", "nasa"]),
    ("Call the BBCX now", ["call", "the", "b", "b", "c", "x", "now"]),
    ("e.g. this", ["e.g.", "this"]),
])
def test_words_punctuation_case_and_contractions(text: str, expected: list[str]) -> None:
    assert words(text) == expected


@pytest.mark.parametrize(("text", "expected"), [
    ("25", "twenty five"),
    ("1,024", "one thousand twenty four"),
    ("3.14", "three point one four"),
    ("0.5", "zero point five"),
    ("-7", "minus seven"),
    ("007", "zero zero seven"),
    ("2nd 21st 100th 12th 3rd", "second twenty first one hundredth twelfth third"),
    ("1066 1905 1990 2000 2005 2019", "ten sixty six nineteen oh five nineteen ninety two thousand two thousand five twenty nineteen"),
    ("1990s '80s", "nineteen nineties eighties"),
    ("3:05 3:00 12:30", "three oh five three o'clock twelve thirty"),
    ("$5 $1 $5.50 £3 €0.01", "five dollars one dollar five dollars and fifty cents three pounds zero euros and one cent"),
    ("$1.5m", "one point five million dollars"),
    ("50% 7 %", "fifty percent seven percent"),
    ("R&D @home #1 2+2=4", "r and d at home number one two plus two equals four"),
    ("mp3", "mp three"),
    ("1990-2000", "nineteen ninety two thousand"),
    ("12345678901234567890", "one two three four five six seven eight nine zero one two three four five six seven eight nine zero"),
])
def test_numbers_and_symbols_become_words(text: str, expected: str) -> None:
    assert " ".join(words(text)) == expected


def test_spans_point_at_the_written_tokens() -> None:
    text = "Pay $5.50, don't—on the 2nd"
    result = normalize(text)
    spans = [(t.word, text[t.start:t.end]) for t in result.tokens]
    assert spans == [("pay", "Pay"), ("five", "$5.50"), ("dollars", "$5.50"), ("and", "$5.50"), ("fifty", "$5.50"),
                     ("cents", "$5.50"), ("don't", "don't"), ("on", "on"), ("the", "the"), ("second", "2nd")]


@pytest.mark.parametrize("text", ["", "   ", "...", "!!! ??? --", "\n\t"])
def test_empty_and_punctuation_only_text_has_no_words(text: str) -> None:
    result = normalize(text)
    assert result.tokens == [] and result.skipped == []


def test_emoji_and_other_scripts_are_reported_not_read() -> None:
    result = normalize("hi 😀 日本 there🙂")
    assert result.words == ["hi", "there"]
    assert result.skipped == ["😀", "日本", "🙂"]


def test_number_helpers() -> None:
    assert number_words(0) == ["zero"]
    assert number_words(1_000_001) == ["one", "million", "one"]
    assert number_words(999_999_999_999_999)[:3] == ["nine", "hundred", "ninety"]
    assert ordinal_words(40) == ["fortieth"]
    assert ordinal_words(1_000) == ["one", "thousandth"]
    assert year_words(1800) == ["eighteen", "hundred"]
    assert year_words(1001) == ["one", "thousand", "one"]
