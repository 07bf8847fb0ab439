"""Which acoustic model segments a recording: the shipped GRID-speaker GMMs or the Sphinx model.

The GMMs of :mod:`rewrite.audio.adapt` were trained on one real speaker (the footage speaker of
the GRID benchmark) and are the most precise on that voice; the speaker-independent Sphinx model
(:mod:`rewrite.audio.sphinx_model`) holds on voices never seen. With ``"auto"`` both align the
recording and the alignment whose words fit their audio better is kept: the median word score,
the mean posterior of the aligned phones under each model (a flat-prior softmax over the phones,
so a number in [0, 1] that means the same for both models, unlike their raw likelihoods, which
live on different features). A model that fails on a voice leaves its phones little posterior
mass, so it is not picked. docs/audio.md gives the measurements.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rewrite.audio import adapt
from rewrite.audio.acoustic import AcousticModel
from rewrite.audio.sphinx_model import SphinxModel

KINDS = ("grid", "sphinx", "auto")


@dataclass(frozen=True)
class Candidate:
    """One model ready to decode one recording: its features (and, for the GMMs, all state scores)."""

    kind: str
    model: AcousticModel | SphinxModel
    feats: np.ndarray
    loglik: np.ndarray | None


def grid_candidate(wave: np.ndarray) -> Candidate:
    """The best-fitting shipped GMM voice (:func:`rewrite.audio.adapt.choose_model`)."""
    from rewrite.audio.features import features

    feats = features(wave)
    model, loglik = adapt.choose_model(adapt.shipped_models(), feats)
    if adapt.WARP_BY_DEFAULT:
        _, feats, loglik = adapt.choose_warp(model, wave)
    return Candidate("grid", model, feats, loglik)


def sphinx_candidate(wave: np.ndarray) -> Candidate:
    """The Sphinx model with its own front end (senones are scored per decoding graph)."""
    from rewrite.audio import sphinx_features
    from rewrite.audio.sphinx_model import shipped_sphinx_model

    return Candidate("sphinx", shipped_sphinx_model(), sphinx_features.features(wave), None)


def candidates(wave: np.ndarray, kind: str) -> tuple[Candidate, list[Candidate]]:
    """The GRID candidate (cheap: its scores serve the speech check of
    :func:`rewrite.audio.segment` whatever the choice), and the candidates to decode with for
    ``kind`` (one of :data:`KINDS`)."""
    grid = grid_candidate(wave)
    if kind == "grid":
        return grid, [grid]
    sphinx = sphinx_candidate(wave)
    return grid, [sphinx] if kind == "sphinx" else [grid, sphinx]


def fit(scores: list[float]) -> float:
    """How well an alignment fits its audio: the median of its word (or phone) scores."""
    return float(np.median(scores)) if scores else 0.0
