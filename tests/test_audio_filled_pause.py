"""Filled pauses on real speech: a held "um" keeps its length and the words after it their places,
whether the transcript has the "um" or not (docs/decisions/2026-12-17-filled-pauses.md)."""

from __future__ import annotations

from pathlib import Path

import pytest

from rewrite.audio import segment
from rewrite.media import load_audio

AUDIO = Path(__file__).parent / "data" / "speech" / "acoustic_corpus_um.wav"
WORDS = "words words word words um and that should be all thanks"
REFERENCE = {"um": (2.70, 3.33), "and": (3.95, 4.08), "that": (4.08, 4.17), "thanks": (4.75, 5.05)}
"""MFA's word times of the excerpt (tests/data/speech/README.md)."""


@pytest.fixture(scope="module")
def wave():
    return load_audio(AUDIO)


def _errors(seg, names) -> dict[str, float]:
    times = {w.label: (w.start, w.end) for w in seg.words}
    return {name: max(abs(times[name][0] - REFERENCE[name][0]), abs(times[name][1] - REFERENCE[name][1]))
            for name in names}


def test_held_um_in_the_transcript_keeps_its_length(wave) -> None:
    seg = segment(wave, WORDS)
    errors = _errors(seg, REFERENCE)
    assert max(errors.values()) < 0.2, errors   # before: "um" squeezed to 0.11 s, "and" 0.7 s early
    um = next(w for w in seg.words if w.label == "um")
    held = [p for p in seg.phones if um.start <= p.start < um.end]
    assert [p.label for p in held] == ["AH", "M"] and held[-1].end - held[-1].start > 0.4


def test_um_missing_from_the_transcript_is_found_and_named(wave) -> None:
    seg = segment(wave, WORDS.replace(" um", ""))
    errors = _errors(seg, ("and", "that", "thanks"))
    assert max(errors.values()) < 0.2, errors   # before: "and" 1.27 s early, no warning
    warning = next(w for w in seg.warnings if w.startswith("filled pauses"))
    start, end = (float(t) for t in warning.split(" at ")[1].split(" s ")[0].split("-"))
    assert abs(start - 2.70) < 0.1 and abs(end - 3.33) < 0.15 and "after 'words' (word 4)" in warning
    assert any(p.label == "M" and p.start >= start - 0.01 and p.end <= end + 0.01 for p in seg.phones)
