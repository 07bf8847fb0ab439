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
    from rewrite.audio.recognize import PhoneBigram

KINDS = ("grid", "sphinx", "auto")


@dataclass(frozen=True)
class Candidate:
    """One model ready to decode one recording: its features (and, for the GMMs, all state scores)."""

    model: PhoneModel
    feats: np.ndarray
    loglik: np.ndarray | None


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


def fit(scores: list[float]) -> float:
    """How well an alignment fits its audio: the median of its word (or phone) scores."""
    return float(np.median(scores)) if scores else 0.0
