"""Where the shipped files live: trained models (``models/``) and the bundled sample."""

from __future__ import annotations

import os
import sys
from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parent


def models_dir() -> Path:
    """The directory of shipped model files.

    ``REWRITE_MODELS_DIR`` overrides; otherwise the repository's ``models/`` (editable install,
    Docker image) or the copy installed under ``<prefix>/share/video-rewrite/models``.
    """
    env = os.environ.get("REWRITE_MODELS_DIR")
    candidates = [Path(env)] if env else []
    candidates += [_PACKAGE_DIR.parent / "models", Path(sys.prefix) / "share" / "video-rewrite" / "models"]
    for path in candidates:
        if path.is_dir():
            return path
    raise FileNotFoundError(
        "model files not found (looked in " + ", ".join(map(str, candidates)) + "); "
        "set REWRITE_MODELS_DIR to the project's models/ directory"
    )


def model_path(*parts: str) -> Path:
    """Path of one shipped model file, e.g. ``model_path("mediapipe", "face_landmark.tflite")``."""
    path = models_dir().joinpath(*parts)
    if not path.exists():
        raise FileNotFoundError(f"model file {path} is missing: reinstall video-rewrite or set REWRITE_MODELS_DIR")
    return path


def sample_dir() -> Path:
    """The bundled demo/test sample (real GRID clips, CC BY 4.0; see its README)."""
    return _PACKAGE_DIR / "sample"
