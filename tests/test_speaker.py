"""Speaker models (:mod:`rewrite.audio.speaker`): a subject build adapts the Sphinx model to its
footage and keeps it; a dub on the subject tries it and keeps it only when it fits."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from support import sample_text, sample_video

from rewrite.audio import speaker
from rewrite.pipeline import dub
from rewrite.subject import build

FOOTAGE = ("bgwb7a", "praxzp", "lbaq5s")


def test_a_subject_build_keeps_its_speaker_model_and_a_dub_tries_it(tmp_path):
    subject = build([sample_video(c) for c in FOOTAGE], tmp_path / "subject",
                    transcripts=[sample_text(c) for c in FOOTAGE], workers=1)
    path = subject.root / speaker.SPEAKER_FILE
    assert 0 < path.stat().st_size < 10_000
    model = speaker.for_subject(subject.root, subject.generation)
    assert model.info["speech_seconds"] >= speaker.MIN_SPEECH_SECONDS and model.info["generation"] == subject.generation
    identity = np.concatenate([np.zeros((13, 1)), np.eye(13)], axis=1)
    assert np.abs(model.sphinx_transforms - identity).max() > 0.01
    assert speaker.for_subject(subject.root, subject.generation + 1) is None   # another generation's: not used

    # a line in another (female) voice: the Sphinx model's speaker copy is tried, and the
    # speaker-independent choice (the shipped female GMMs, which fit it best) is kept
    line = Path(__file__).parent / "data" / "audio" / "female_synthetic_slt.wav"
    dub(subject.root, line, tmp_path / "dub.mp4", transcript=line.with_suffix(".txt").read_text())
    fits = json.loads((tmp_path / "dub.selection.json").read_text())["acoustic_models"]
    assert {"sphinx-en-us", "sphinx-en-us+speaker"} <= set(fits)
    assert next(iter(fits)) == "female" and fits["female"] == max(fits.values())

    path.write_bytes(path.read_bytes()[:100])   # damaged: the subject is dubbed as without one
    assert speaker.for_subject(subject.root, subject.generation) is None
