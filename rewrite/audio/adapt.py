"""Choosing and adapting the acoustic model for one recording.

* **Gender-specific models** (as in Video Rewrite): the shipped models are one per voice
  (``models/acoustic/<name>.npz``); :func:`choose_model` keeps the one under which the
  recording's speech frames are most likely. It only scores Gaussians (no decoding), so trying
  every model costs a few milliseconds per second of audio.
* **MAP adaptation** (:func:`adapt_to_alignment`): after a first pass, the Gaussian means move
  towards the speaker's own frames (Gauvain & Lee 1994), then the recording is decoded again.

docs/audio.md records where each of these measured better and is therefore switched on.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from rewrite.audio.acoustic import AcousticModel, map_adapt_means
from rewrite.resources import model_path, models_dir

MAP_TAU = 20.0
"""Prior weight (frames) of the speaker-independent means in MAP adaptation."""

ADAPT_BY_DEFAULT = False
"""Whether :func:`rewrite.audio.segment` adapts to each recording unless told (see docs/audio.md)."""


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


def choose_model(models: Mapping[str, AcousticModel], feats: np.ndarray) -> tuple[AcousticModel, np.ndarray]:
    """The model (voice) that fits the recording best, with its state log-likelihoods of ``feats``."""
    scored = [(model, model.log_likelihoods(feats)) for model in models.values()]
    return max(scored, key=lambda pair: voice_score(*pair))


def adapt_to_alignment(model: AcousticModel, feats: np.ndarray, state_path: np.ndarray,
                       tau: float = MAP_TAU) -> AcousticModel:
    """MAP-adapted copy of ``model`` from a first-pass state alignment of the same recording."""
    return map_adapt_means(model, feats, state_path, tau=tau, name=f"{model.name}+map")
