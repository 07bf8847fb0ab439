"""Choosing and adapting the acoustic model for one recording.

* **Gender-specific models** (as in Video Rewrite): the shipped models are one per voice
  (``models/acoustic/<name>.npz``); :func:`choose_model` keeps the one under which the
  recording's speech frames are most likely. It only scores Gaussians (no decoding), so trying
  every model costs a few milliseconds per second of audio.
* **Speaker adaptation** (:func:`adapt_to_alignment`): after a first pass, the Gaussian means
  move towards the speaker's own frames, by MLLR transforms shared by all states of a class
  (Leggetter & Woodland 1995) and/or MAP per component (Gauvain & Lee 1994); the recording is
  then aligned again, and the two steps can repeat (align, adapt, realign).

docs/audio.md says which are on by default; the measurements behind that are in
docs/decisions/2026-12-12-alignment-speaker-independence.md (the GMMs) and
docs/decisions/2026-12-17-speaker-independent-model.md (the Sphinx model).
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from rewrite.audio.acoustic import AcousticModel, PhoneModel
from rewrite.resources import model_path, models_dir

MAP_TAU = 20.0
"""Prior weight (frames) of the speaker-independent means in MAP adaptation."""

MLLR_PRIOR = 200.0
"""Pseudo-frames pulling each MLLR transform towards the identity."""

ADAPT_METHOD = "mllr"
"""What :func:`adapt_to_alignment` does: ``"mllr"``, ``"map"`` or ``"mllr+map"``."""

ADAPT_PASSES = 2
"""Adapt-and-realign rounds of :func:`rewrite.audio.segment` when adaptation is on (the GMMs)."""

ADAPT_SPHINX_PASSES = 1
"""The same for the Sphinx model (MLLR, :mod:`rewrite.audio.sphinx_adapt`): one round, as
accurate as two on ``speech/`` (79.4 % of phone boundaries within 20 ms either way) at 1.6x the
speed (``python -m bench.align_speed``, docs/decisions/2026-12-17-alignment-speed.md)."""

ADAPT_BY_DEFAULT = False
"""Whether :func:`rewrite.audio.segment` adapts the GRID-speaker GMMs to each recording unless told
(docs/decisions/2026-12-12-alignment-speaker-independence.md)."""

ADAPT_SPHINX_BY_DEFAULT = True
"""Whether it adapts the Sphinx model (MLLR, :mod:`rewrite.audio.sphinx_adapt`) for forced
alignment unless told: on the ``speech/`` recordings 78.8 -> 79.8 % of phone boundaries within
20 ms (docs/decisions/2026-12-17-speaker-independent-model.md). Free recognition is not adapted
unless told (PER 68.7 -> 70.5 % with it)."""


@functools.lru_cache(maxsize=1)
def shipped_models() -> dict[str, AcousticModel]:
    """The acoustic models in ``models/acoustic`` by voice name, loaded once per process."""
    folder = models_dir() / "acoustic"
    models = {path.stem: AcousticModel.load(path) for path in sorted(folder.glob("*.npz"))
              if path.stem != "phone_bigram"}
    if not models:
        raise FileNotFoundError(f"no acoustic models in {folder}: reinstall video-rewrite or set REWRITE_MODELS_DIR")
    return models


def shipped_bigram_path() -> Path:
    """Path of the shipped phone bigram of free recognition."""
    return model_path("acoustic", "phone_bigram.npz")


def speech_frames(model: AcousticModel, loglik: np.ndarray) -> np.ndarray:
    """Mask of frames whose best phone is not silence (what a voice comparison should look at)."""
    best_phone = model.phone_log_likelihoods(loglik).argmax(axis=1)
    return best_phone != model.phone_index("sil")


def voice_score(model: AcousticModel, loglik: np.ndarray) -> float:
    """Mean best-state log-likelihood of the speech frames (``loglik`` under ``model``; higher fits better)."""
    speech = speech_frames(model, loglik)
    frames = loglik[speech] if speech.any() else loglik
    return float(frames.max(axis=1).mean())


VOICE_FRAME_STEP = 3
"""The voice comparison looks at every 3rd frame: neighbouring 10 ms frames say the same about
the voice, and only the chosen model then scores all frames."""


def choose_model(models: Mapping[str, AcousticModel], feats: np.ndarray) -> tuple[AcousticModel, np.ndarray]:
    """The model (voice) that fits the recording best, with its state log-likelihoods of ``feats``."""
    sample = feats[::VOICE_FRAME_STEP]
    best = max(models.values(), key=lambda model: voice_score(model, model.log_likelihoods(sample)))
    return best, best.log_likelihoods(feats)


def adapt_to_alignment(model: PhoneModel, feats: np.ndarray, state_path: np.ndarray,
                       method: str | None = None, tau: float = MAP_TAU, prior: float = MLLR_PRIOR) -> PhoneModel:
    """Speaker-adapted copy of ``model`` from a state alignment of the same recording.

    ``method`` (default :data:`ADAPT_METHOD`): ``"mllr"`` (one transform for silence, one for
    all speech states), ``"map"``, or ``"mllr+map"`` (MAP on top of the MLLR-adapted means).
    The Sphinx model (:mod:`rewrite.audio.sphinx_adapt`) is always adapted by MLLR
    (:meth:`rewrite.audio.acoustic.PhoneModel.adapted`).
    """
    return model.adapted(feats, state_path, method=ADAPT_METHOD if method is None else method, tau=tau, prior=prior)
