"""The lexicon: CMUdict pronunciations with alternatives, guessed words, never a crash."""

from __future__ import annotations

from pathlib import Path

import pytest

from rewrite.audio.lexicon import Lexicon, default_lexicon, read_cmudict
from rewrite.audio.phones import PHONEMES
from rewrite.resources import sample_dir

DATA = Path(__file__).parent / "data" / "textgrids"


@pytest.fixture(scope="module")
def lexicon() -> Lexicon:
    return default_lexicon()


def test_alternative_pronunciations_are_all_kept_without_stress(lexicon: Lexicon) -> None:
    read = lexicon.entry("read")
    assert set(read.pronunciations) == {("R", "EH", "D"), ("R", "IY", "D")} and not read.guessed
    assert lexicon.entry("the").pronunciations[:2] == (("DH", "AH"), ("DH", "IY"))
    assert lexicon.entry("teapot").pronunciations == (("T", "IY", "P", "AA", "T"),)
    assert all(p in PHONEMES for e in ("read", "the", "measure", "boy") for pron in lexicon.entry(e).pronunciations for p in pron)


def test_informal_spellings_use_the_dictionary_form(lexicon: Lexicon) -> None:
    entry = lexicon.entry("yknow")
    assert not entry.guessed and entry.pronunciations == lexicon.pronunciations("y'know")


def test_transcribe_normalises_then_looks_up(lexicon: Lexicon) -> None:
    transcript = lexicon.transcribe("Don't pay $5 for the X-ray, Zorblax!")
    assert transcript.words == ["don't", "pay", "five", "dollars", "for", "the", "x-ray", "zorblax"]
    assert transcript.guessed_words == ["zorblax"]
    guessed = transcript.entries[-1]
    assert guessed.guessed and guessed.pronunciations and all(p in PHONEMES for p in guessed.pronunciations[0])
    assert "zorblax" in " ".join(transcript.warnings)
    assert len(transcript.tokens) == len(transcript.entries)


@pytest.mark.parametrize("junk", ["zzxq", "qqqq", "xkcd", "bcdfghjklmnpqrstvwxz", "aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa"])
def test_out_of_vocabulary_junk_is_guessed_not_crashed(lexicon: Lexicon, junk: str) -> None:
    transcript = lexicon.transcribe(junk)
    assert transcript.guessed_words == [junk]
    assert transcript.entries[0].pronunciations[0]  # some pronunciation, however odd


@pytest.mark.parametrize(("text", "words"), [("", []), ("   \n", []), ("😀🙂", []), ("!!!", []), ("日本語", [])])
def test_texts_without_words_give_empty_transcripts(lexicon: Lexicon, text: str, words: list[str]) -> None:
    transcript = lexicon.transcribe(text)
    assert transcript.words == words and transcript.guessed_words == []
    assert bool(transcript.warnings) == bool(transcript.skipped)


def test_a_word_of_no_letters_has_no_pronunciation_and_a_warning(lexicon: Lexicon) -> None:
    entry = lexicon.entry("'")
    assert entry.guessed and entry.pronunciations == ()


def test_every_word_of_the_bundled_grid_transcripts_is_in_the_dictionary(lexicon: Lexicon) -> None:
    texts = [p.read_text() for p in sorted((sample_dir() / "grid_s1" / "transcripts").glob("*.txt"))]
    assert len(texts) == 37
    transcripts = [lexicon.transcribe(t) for t in texts]
    assert all(t.guessed_words == [] and len(t.words) == 6 for t in transcripts)


def test_conversational_mfa_transcript_is_all_dictionary_words(lexicon: Lexicon) -> None:
    transcript = lexicon.transcribe((DATA / "mfa" / "acoustic_corpus.lab").read_text())
    assert len(transcript.words) == 59 and transcript.guessed_words == []


def test_read_cmudict_parses_variants_comments_and_merges_stress_only_variants() -> None:
    lines = [";;; comment", "tomato T AH0 M EY1 T OW2", "tomato(2) T AH0 M AA1 T OW2 # British",
             "tomato(3) T AH1 M EY0 T OW0", "  ", "X-Ray EH1 K S R EY2"]
    table = read_cmudict(lines)
    assert table["tomato"] == [("T", "AH", "M", "EY", "T", "OW"), ("T", "AH", "M", "AA", "T", "OW")]
    assert table["x-ray"] == [("EH", "K", "S", "R", "EY")]


def test_a_custom_dictionary_takes_precedence_over_guessing() -> None:
    lexicon = Lexicon({"zorblax": [("Z", "AO", "R", "B", "L", "AE", "K", "S")]})
    transcript = lexicon.transcribe("zorblax zorblix")
    assert transcript.entries[0].pronunciations == (("Z", "AO", "R", "B", "L", "AE", "K", "S"),)
    assert transcript.guessed_words == ["zorblix"]
