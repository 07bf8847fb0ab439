"""Mapping other corpora's phone labels onto the phone set."""

from __future__ import annotations

import pytest

from rewrite.audio import phones
from rewrite.audio.phones import PHONE_SET, PHONEMES, convert_intervals, expand, guess_alphabet, strip_stress, to_phone


def test_phone_set_is_39_phonemes_plus_sil_and_sp() -> None:
    assert len(PHONEMES) == 39 and len(set(PHONEMES)) == 39
    assert PHONE_SET[-2:] == ("sil", "sp") and all(p.isupper() for p in PHONEMES)


@pytest.mark.parametrize(("label", "alphabet", "phone"), [
    ("AH0", "arpabet", "AH"), ("iy1", "arpabet", "IY"), ("", "arpabet", "sil"), ("sp", "arpabet", "sp"),
    ("spn", "arpabet", "sil"),                                    # MFA unknown word
    ("pau", "arpabet", "sil"), ("ax", "arpabet", "AH"), ("h#", "arpabet", "sil"),   # Festival
    ("ix", "arpabet", "IH"), ("axr", "arpabet", "ER"), ("dx", "arpabet", "T"), ("hv", "arpabet", "HH"),
    ("en", "arpabet", "N"), ("ux", "arpabet", "UW"), ("epi", "arpabet", "sil"),   # TIMIT
    ("aen", "arpabet", "AE"), ("tq", "arpabet", "T"), ("VOCNOISE", "arpabet", "sil"),  # Buckeye
    ("@", "sampa", "AH"), ("D", "sampa", "DH"), ("eI", "sampa", "EY"), ("{", "sampa", "AE"),
    ("ə", "ipa", "AH"), ("θ", "ipa", "TH"), ("iː", "ipa", "IY"), ("t͡ʃ", "ipa", "CH"),
    ("3:", "espeak", "ER"), ("_:", "espeak", "sil"), ("t#", "espeak", "T"), ("OI", "espeak", "OY"),
])
def test_single_labels(label: str, alphabet: str, phone: str) -> None:
    assert to_phone(label, alphabet) == phone


def test_every_phoneme_maps_to_itself_in_every_case() -> None:
    for p in PHONEMES:
        assert to_phone(p) == p and to_phone(p.lower()) == p and to_phone(p + "2") == p


def test_labels_for_two_phones_and_unknown_labels() -> None:
    assert expand("A@", "espeak") == ("AA", "R") and to_phone("A@", "espeak") is None
    assert expand("PT") == ("P", "T")
    assert expand("xyzzy") is None and to_phone("kcl") is None and phones.is_foldable("kcl")
    assert strip_stress("ER0") == "ER" and strip_stress("sil") == "sil"


def test_timit_closures_fold_into_their_release_and_glottal_stops_are_absorbed() -> None:
    tier = [("h#", 0.0, 0.1), ("q", 0.1, 0.12), ("ih", 0.12, 0.2), ("tcl", 0.2, 0.25), ("t", 0.25, 0.3),
            ("pcl", 0.3, 0.35), ("s", 0.35, 0.4), ("tcl", 0.4, 0.45), ("ch", 0.45, 0.5), ("kcl", 0.5, 0.55),
            ("pau", 0.55, 0.6), ("h#", 0.6, 0.7)]
    assert convert_intervals(tier) == [
        ("sil", 0.0, 0.1), ("IH", 0.1, 0.2), ("T", 0.2, 0.3), ("P", 0.3, 0.35), ("S", 0.35, 0.4),
        ("CH", 0.4, 0.5), ("K", 0.5, 0.55), ("sil", 0.55, 0.7)]


def test_two_phone_labels_share_their_interval() -> None:
    assert convert_intervals([("s", 0.0, 0.1), ("A@", 0.1, 0.3)], "espeak") == [
        ("S", 0.0, 0.1), ("AA", 0.1, 0.2), ("R", 0.2, 0.3)]


def test_unmappable_labels_are_an_error_listing_them() -> None:
    with pytest.raises(ValueError, match="'zz'"):
        convert_intervals([("AH", 0, 1), ("zz", 1, 2)])


@pytest.mark.parametrize(("labels", "alphabet"), [
    (["", "DH", "AH0", "spn"], "arpabet"), (["d", "eI", "@", "D", "V"], "sampa"),
    (["m", "ə", "r", "θ"], "ipa"), (["h", "@", "l", "oU"], "sampa"), (["h", "@", "l", "oU", "_:"], "espeak"), (["A@", "3:", "t#"], "espeak"),
    (["😀"], None),
])
def test_alphabet_is_guessed_from_the_labels(labels: list[str], alphabet: str | None) -> None:
    assert guess_alphabet(labels) == alphabet
