"""Which acoustic model segments a recording: the shipped GRID-speaker GMMs or the Sphinx model.

The GMMs of :mod:`rewrite.audio.adapt` were trained on one real speaker (the footage speaker of
the GRID benchmark) and are the most precise on that voice; the speaker-independent Sphinx model
(:mod:`rewrite.audio.sphinx_model`) holds on voices never seen. With ``"auto"`` both align the
recording (the Sphinx model only when the GMMs' alignment is doubtful, :func:`settled`) and the
alignment whose words fit their audio better is kept: the median word score,
the mean posterior of the aligned phones under each model (a flat-prior softmax over the phones,
so a number in [0, 1] that means the same for both models, unlike their raw likelihoods, which
live on different features). A model that fails on a voice leaves its phones little posterior
mass, so it is not picked. docs/audio.md gives the measurements.

A line dubbed on a subject with a speaker model (:mod:`rewrite.audio.speaker`) also aligns each
model's copy for that speaker (:func:`with_speaker`), compared by the same fit (:func:`best`):
a line in another voice keeps the speaker-independent choice.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rewrite.audio import adapt
from rewrite.audio.acoustic import PhoneModel

if TYPE_CHECKING:
    from rewrite.audio.align import Alignment
    from rewrite.audio.recognize import PhoneBigram
    from rewrite.audio.speaker import SpeakerModel

KINDS = ("grid", "sphinx", "auto")


@dataclass(frozen=True)
class Candidate:
    """One model ready to decode one recording: its features (and, for the GMMs, all state
    scores); ``base``: for a copy adapted to a subject's speaker, the candidate it was made from."""

    model: PhoneModel
    feats: np.ndarray
    loglik: np.ndarray | None
    base: Candidate | None = None


def grid_candidate(wave: np.ndarray) -> Candidate:
    """The best-fitting shipped GMM voice (:func:`rewrite.audio.adapt.choose_model`)."""
    from rewrite.audio.features import features

    feats = features(wave)
    model, loglik = adapt.choose_model(adapt.shipped_models(), feats)
    return Candidate(model, feats, loglik)


def sphinx_candidate(wave: np.ndarray) -> Candidate:
    """The Sphinx model with its own front end (senones are scored per decoding graph)."""
    from rewrite.audio import sphinx_features
    from rewrite.audio.sphinx_model import shipped_sphinx_model

    return Candidate(shipped_sphinx_model(), sphinx_features.features(wave), None)


SPEAKER_MODELS = ("male_grid_s1",)
"""Shipped GMMs of one real speaker: when one of them wins the voice comparison
(:func:`rewrite.audio.adapt.choose_model`), the recording is that speaker's (all 90 held-out
GRID clips; none of the ``speech/`` recordings)."""


def candidates(wave: np.ndarray, kind: str, transcript: bool = True) -> tuple[Candidate, list[str]]:
    """The GRID candidate (cheap: its scores serve the speech check of
    :func:`rewrite.audio.segment` whatever the choice), and the kinds of model to decode with for
    ``kind`` (one of :data:`KINDS`), in the order to try them (:func:`candidate` builds each
    when it is needed: the Sphinx front end is skipped when the GMMs settle, :func:`settled`).

    Without a transcript there is no fit to compare (a phone loop gives any model confident
    phones), so ``auto`` decides by voice: the GMMs for the speaker they were trained on
    (:data:`SPEAKER_MODELS`), the Sphinx model for everyone else.
    """
    grid = grid_candidate(wave)
    if kind == "grid" or (kind == "auto" and not transcript and grid.model.name in SPEAKER_MODELS):
        return grid, ["grid"]
    return grid, ["grid", "sphinx"] if kind == "auto" and transcript else ["sphinx"]


def candidate(kind: str, wave: np.ndarray, grid: Candidate) -> Candidate:
    """The candidate of ``kind`` (``"grid"``: ``grid`` itself) for ``wave``."""
    return grid if kind == "grid" else sphinx_candidate(wave)


def with_speaker(cand: Candidate, speaker: SpeakerModel | None) -> list[Candidate]:
    """``cand``, then its model's copy for ``speaker`` on the same features when there is one
    (:meth:`rewrite.audio.acoustic.PhoneModel.for_speaker`; its scores made per decoding graph)."""
    adapted = None if speaker is None else cand.model.for_speaker(speaker)
    return [cand] if adapted is None else [cand, Candidate(adapted, cand.feats, None, base=cand)]


def recognition_settings(cand: Candidate) -> tuple["PhoneBigram", float, float]:
    """Phone bigram, language-model scale and insertion penalty of free recognition with ``cand``
    (:meth:`rewrite.audio.acoustic.PhoneModel.recognition_settings`; the bigram loaded once)."""
    path, scale, penalty = cand.model.recognition_settings()
    return _bigram(path), scale, penalty


@functools.lru_cache(maxsize=4)
def _bigram(path: Path) -> "PhoneBigram":
    from rewrite.audio.recognize import PhoneBigram

    return PhoneBigram.load(path)


SPEAKER_FIT = 0.2
"""First-pass fit (:func:`fit`) at which a GMM alignment of their own speaker's voice
(:data:`SPEAKER_MODELS`) is kept without aligning with the Sphinx model too: on the 90
held-out GRID clips the GMMs fit 0.28-0.63 and always beat the Sphinx model (0.14-0.40), so the
second alignment, 10x the cost of the first, changed nothing
(docs/decisions/2026-12-17-alignment-speed.md)."""


def settled(cand: Candidate, first_fit: float) -> bool:
    """Whether ``cand``'s alignment, of fit ``first_fit``, is kept without trying the other model:
    the GMMs on the voice they were trained on, fitting it well (:data:`SPEAKER_FIT`)."""
    return cand.model.name in SPEAKER_MODELS and first_fit >= SPEAKER_FIT


SPEAKER_MARGIN = 0.02
"""Fit by which a model's speaker copy may fall short of the model and still be kept
(:func:`best`). First-pass fits of the Sphinx model adapted to the MFA speaker's footage minus
the shipped model's, on that speaker's held-out recordings: -0.016, +0.004, +0.012 (with 0.3-1.3
points more boundaries within 20 ms); of the GRID speaker's copy on the same recordings (another
voice): -0.036, -0.027, -0.032 (docs/decisions/2026-12-17-speaker-models.md)."""


def best(outcomes: list[tuple[float, Candidate, Alignment]]) -> tuple[float, Candidate, Alignment]:
    """The outcome ``(first-pass fit, candidate, alignment)`` to keep: the best fit, or the speaker
    copy of its model when that fits within :data:`SPEAKER_MARGIN` of it (so the models compete as
    without a speaker model unless the copy fits best of all)."""
    top = max(outcomes, key=lambda o: o[0])
    copies = [o for o in outcomes if o[1].base is top[1] and o[0] >= top[0] - SPEAKER_MARGIN]
    return copies[0] if copies else top


def fits(outcomes: list[tuple[float, Candidate, Alignment]], kept: Candidate) -> dict[str, float]:
    """First-pass fit of every candidate that aligned, by model name, ``kept`` first."""
    ordered = sorted(outcomes, key=lambda o: o[1] is not kept)
    return {o[1].model.name: round(o[0], 4) for o in ordered}


def fit(scores: list[float]) -> float:
    """How well an alignment fits its audio: the median of its word (or phone) scores."""
    return float(np.median(scores)) if scores else 0.0
