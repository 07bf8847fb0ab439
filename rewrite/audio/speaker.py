"""Speaker models: a subject's footage adapts the Sphinx model to its speaker.

A subject build has force-aligned its footage, so it holds supervised speech of the voice its
dubbed lines are most often spoken in. :func:`estimate` turns that into a :class:`SpeakerModel`
kept in the subject directory (:data:`SPEAKER_FILE`): MLLR transforms of the Sphinx model's
codebook means from the statistics of every aligned frame of all the footage
(:func:`rewrite.audio.sphinx_adapt.mllr_transforms`), the per-recording adaptation of
:mod:`rewrite.audio.sphinx_adapt` on minutes of the speaker instead of seconds of one line.

A line dubbed on the subject tries each model's copy for the speaker
(:meth:`rewrite.audio.acoustic.PhoneModel.for_speaker`) beside it, and the fit comparison of
:mod:`rewrite.audio.choice` decides, so a line in another voice keeps the speaker-independent
choice. Measurements: docs/audio.md; why only the Sphinx model:
docs/decisions/2026-12-17-speaker-models.md.
"""

from __future__ import annotations

import datetime
import json
import zipfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rewrite.audio.acoustic import STATES_PER_PHONE
from rewrite.audio.segmentation import Interval, Segmentation

if TYPE_CHECKING:
    from rewrite.audio.sphinx_model import SphinxModel
    from rewrite.subject import Subject

SPEAKER_FILE = "speaker.npz"
"""The speaker model's file in a subject directory."""

FORMAT_VERSION = 1
"""Version of :data:`SPEAKER_FILE`'s layout; a file of another version is ignored (re-made by
the next build or ``rewrite subject reindex``)."""

MIN_SPEECH_SECONDS = 3.0
"""Aligned speech (phones other than silence) below which no speaker model is made: the MLLR
transforms are pulled towards the identity by 200 pseudo-frames (2 s,
:data:`rewrite.audio.adapt.MLLR_PRIOR`), so less speech than that and a little more moves them
hardly at all."""


@dataclass(frozen=True)
class SpeakerModel:
    """What a subject's footage taught about its speaker.

    Attributes
    ----------
    sphinx_transforms : ndarray, shape (n_classes, n_streams, d, d + 1)
        MLLR transforms of the Sphinx codebook means, class by class of
        :func:`rewrite.audio.sphinx_adapt.codebook_classes`.
    info : dict
        Provenance: subject generation, footage and speech seconds, date.
    """

    sphinx_transforms: np.ndarray
    info: dict = field(default_factory=dict)

    def save(self, path: str | Path) -> None:
        """Write the model as one small ``.npz`` (about 5 KB)."""
        from rewrite.outputs import atomic_output

        with atomic_output(path) as tmp, open(tmp, "wb") as f:
            np.savez(f, sphinx_transforms=self.sphinx_transforms.astype(np.float32),
                     info=np.array(json.dumps({**self.info, "format_version": FORMAT_VERSION})))

    @classmethod
    def load(cls, path: str | Path) -> "SpeakerModel | None":
        """The model in ``path``; None when it is missing, of another :data:`FORMAT_VERSION` or
        damaged (then the subject is dubbed with the speaker-independent choice, as before
        speaker models existed, until the next build or re-index writes a fresh one)."""
        try:
            with np.load(path, allow_pickle=False) as data:
                info = json.loads(str(data["info"]))
                transforms = data["sphinx_transforms"].astype(np.float64)
        except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile):
            return None
        if not isinstance(info, dict) or info.get("format_version") != FORMAT_VERSION or transforms.ndim != 4:
            return None
        return cls(transforms, info)


def for_subject(root: str | Path, generation: int) -> SpeakerModel | None:
    """The speaker model kept in subject directory ``root``, when it was made from generation
    ``generation`` of the subject (an older one describes other footage: ignored)."""
    path = Path(root) / SPEAKER_FILE
    if not path.is_file():
        return None
    model = SpeakerModel.load(path)
    return model if model is not None and model.info.get("generation") == generation else None


def write_for_subject(subject: "Subject") -> SpeakerModel | None:
    """Estimate the speaker model of a built :class:`rewrite.subject.Subject` from all its
    footage copies (a re-index of a copy made without them has none) and keep it in the subject
    directory, or remove a stale one when they hold too little aligned speech; returns it, or None."""
    from rewrite.media import load_audio

    recordings = ((load_audio(subject.footage(v), sr=16000), subject.segmentation(v)) for v in range(len(subject.videos))
                  if subject.footage(v).is_file())   # one at a time: only the statistics are summed
    model = estimate(recordings, info={"generation": subject.generation})
    path = subject.root / SPEAKER_FILE
    if model is None:
        path.unlink(missing_ok=True)
    else:
        model.save(path)
    return model


# ----------------------------------------------------------------------------- estimation


def estimate(recordings: Iterable[tuple[np.ndarray, Segmentation]], info: dict | None = None) -> SpeakerModel | None:
    """The speaker model of aligned recordings of one speaker (16 kHz waves with their
    segmentations); None when they hold less than :data:`MIN_SPEECH_SECONDS` of aligned speech.

    Only forced alignments teach (a segmentation with words: a transcript or an alignment
    file); free phone recognition of footage is too unreliable to adapt to.
    """
    from rewrite.audio import condition, sphinx_features
    from rewrite.audio.adapt import MLLR_PRIOR
    from rewrite.audio.features import HOP, HOP_SECONDS, SAMPLE_RATE
    from rewrite.audio.sphinx_adapt import codebook_statistics, mllr_transforms
    from rewrite.audio.sphinx_model import shipped_sphinx_model

    sphinx = shipped_sphinx_model()
    occupancy = sums = None
    seconds = speech = 0.0
    for wave, seg in recordings:
        if not seg.words:
            continue
        wave, first = condition.conditioned(wave)   # the stretch and level segment() analyses
        offset = first / SAMPLE_RATE
        runs = _phone_frames(seg, offset, wave.size // HOP)
        if not runs:
            continue
        seconds += seg.duration
        speech += sum(b - a for p, a, b, _ in runs if p != "sil") * HOP_SECONDS
        feats = sphinx_features.features(wave)
        path = _senone_path(sphinx, runs, feats.shape[0])
        occ, sm = codebook_statistics(sphinx, feats, path)
        occupancy, sums = (occ, sm) if occupancy is None else (occupancy + occ, sums + sm)
    if speech < MIN_SPEECH_SECONDS:
        return None
    meta = {**(info or {}), "footage_seconds": round(seconds, 2), "speech_seconds": round(speech, 2),
            "date": datetime.date.today().isoformat()}
    return SpeakerModel(mllr_transforms(sphinx, occupancy, sums, MLLR_PRIOR), meta)


def _phone_frames(seg: Segmentation, offset: float, n_frames: int) -> list[tuple[str, int, int, str]]:
    """``(phone, first frame, end frame, word position)`` of the segmentation's phones on the
    analysed stretch's 10 ms frames (``sp`` as ``sil``; position ``b``/``i``/``e``/``s``, or
    ``""`` outside words); phones shorter than three frames are left out."""
    out = []
    words = seg.words
    w = 0
    for phone in seg.phones:
        a = int(round((phone.start - offset) * 100))
        b = min(int(round((phone.end - offset) * 100)), n_frames)
        if b - a < STATES_PER_PHONE or a < 0:
            continue
        label = "sil" if phone.label in ("sil", "sp") else phone.label
        while w < len(words) and words[w].end <= phone.start + 1e-6:
            w += 1
        out.append((label, a, b, _position(phone, words[w]) if label != "sil" and w < len(words) else ""))
    return out


def _position(phone: Interval, word: Interval) -> str:
    """Word position of ``phone`` inside ``word`` (Sphinx's triphone positions)."""
    starts, ends = abs(phone.start - word.start) < 1e-6, abs(phone.end - word.end) < 1e-6
    return "s" if starts and ends else "b" if starts else "e" if ends else "i"


def _senone_path(model: "SphinxModel", runs: Sequence[tuple[str, int, int, str]], n_frames: int) -> np.ndarray:
    """A senone per frame: each phone's three triphone senones (its speech neighbours as the
    context, ``sil`` at pauses) over equal thirds of its frames; -1 where no phone is."""
    path = np.full(n_frames, -1, dtype=np.int64)
    for k, (phone, a, b, position) in enumerate(runs):
        if phone == "sil":
            senones = model.states_of("sil")
        else:
            left = runs[k - 1][0] if k > 0 and runs[k - 1][2] == a else "sil"
            right = runs[k + 1][0] if k + 1 < len(runs) and runs[k + 1][1] == b else "sil"
            senones = model.states_of(phone, left, right, position or "i")
        b = min(b, n_frames)
        cuts = np.linspace(a, b, STATES_PER_PHONE + 1).round().astype(int)
        for s, lo, hi in zip(senones, cuts[:-1], cuts[1:]):
            path[lo:hi] = s
    return path
