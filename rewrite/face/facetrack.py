"""The face track of one video as a record: per-frame arrays, why frames are unusable, and its
``.npz`` / ``.json`` files.

Made by :func:`rewrite.face.track.track_video`; read by the subject build, the compositor and the
``rewrite track`` command, none of which needs the tracker itself.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path

import numpy as np

from rewrite.errors import UserError
from rewrite.face.lips import LIP_NAMES


class Status(IntEnum):
    """Why a frame is (un)usable. ``OK`` frames have ``present`` True."""

    OK = 0
    NO_FACE = 1          #: no face found in the frame
    OTHER_PERSON = 2     #: faces found, but not the person being followed
    PROFILE = 3          #: the head is turned too far from frontal
    UNCERTAIN = 4        #: the mesh does not see a face in the crop (covered, blurred, damaged)
    SHOT_CUT = 5         #: first frame of a new shot (tracking restarts there)
    OCCLUDED = 6         #: the face is there but the mouth is hidden (hand, microphone, ...)


@dataclass
class FaceTrack:
    """The face analysis of one video (see ``docs/ARCHITECTURE.md``, ``rewrite.face``).

    Attributes
    ----------
    fps : float
    width, height : int
        Frame size of the (upright) video.
    present : ndarray, bool (N,)
        The frame has a usable face of the followed person.
    status : ndarray, uint8 (N,)
        A :class:`Status` per frame.
    landmarks : ndarray, float32 (N, 468, 2)
        Smoothed face mesh landmarks in image pixels (zeros where not present).
    to_reference : ndarray, float32 (N, 3, 3)
        M, the homogeneous map from image pixels to reference pixels (zeros where not present).
    lip : ndarray, float32 (N, 4)
        ``width, height, inner_height, teeth`` in inter-ocular distances (zeros where not present).
    score : ndarray, float32 (N,)
        The face mesh's face-presence probability (0 where no crop was tried).
    """

    fps: float
    width: int
    height: int
    present: np.ndarray
    status: np.ndarray
    landmarks: np.ndarray
    to_reference: np.ndarray
    lip: np.ndarray
    score: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.present)
        for name, shape in (("status", (n,)), ("landmarks", (n, 468, 2)), ("to_reference", (n, 3, 3)),
                            ("lip", (n, 4)), ("score", (n,))):
            if getattr(self, name).shape != shape:
                raise ValueError(f"FaceTrack.{name} has shape {getattr(self, name).shape}, expected {shape}")

    def __len__(self) -> int:
        return len(self.present)

    @property
    def times(self) -> np.ndarray:
        """Time of each frame in seconds."""
        return np.arange(len(self)) / self.fps

    def summary(self) -> dict[str, int]:
        """Number of frames per :class:`Status` name (only those that occur), e.g. ``{"OK": 74, ...}``."""
        counts = np.bincount(self.status, minlength=len(Status))
        return {Status(code).name: int(count) for code, count in enumerate(counts) if count}

    def unusable_ranges(self) -> list[tuple[int, int, Status]]:
        """``(first, last, status)`` of each run of unusable frames with the same status."""
        ranges = []
        for i in np.flatnonzero(~self.present):
            status = Status(int(self.status[i]))
            if ranges and ranges[-1][1] == i - 1 and ranges[-1][2] == status:
                ranges[-1] = (ranges[-1][0], int(i), status)
            else:
                ranges.append((int(i), int(i), status))
        return ranges

    # -- storage -----------------------------------------------------------------------------

    def save(self, path: str | Path) -> Path:
        """Write to ``.npz`` (compact) or ``.json`` (by the suffix)."""
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix == ".npz":
            _save_npz(self, path)
        elif suffix == ".json":
            path.write_text(json.dumps(self.to_json()))
        else:
            raise UserError(f"{path}: a face track is saved as .npz or .json; choose one of these suffixes")
        return path

    @classmethod
    def load(cls, path: str | Path) -> FaceTrack:
        """Read a track written by :meth:`save`."""
        path = Path(path)
        if not path.is_file():
            raise UserError(f"{path}: no such face track file; run 'rewrite track' to make one")
        try:
            if path.suffix.lower() == ".npz":
                return _load_npz(path)
            if path.suffix.lower() == ".json":
                return cls.from_json(json.loads(path.read_text()))
        except (ValueError, KeyError, TypeError, OSError) as error:
            raise UserError(f"{path}: not a readable face track ({error}); re-run 'rewrite track'") from error
        raise UserError(f"{path}: a face track is a .npz or .json file")

    def to_json(self) -> dict:
        """The JSON document: ``{"fps", "width", "height", "summary", "frames": [...]}``.

        Each frame has ``t``, ``present``, ``status`` (name), ``score`` and ``lip`` (the four named values);
        usable frames also carry ``landmarks`` (468 ``[x, y]``, 0.01 px) and ``to_reference`` (3x3).
        """
        frames = []
        for i in range(len(self)):
            frame = {"t": round(i / self.fps, 6), "present": bool(self.present[i]),
                     "status": Status(int(self.status[i])).name, "score": round(float(self.score[i]), 4),
                     "lip": {name: round(float(v), 5) for name, v in zip(LIP_NAMES, self.lip[i])}}
            if self.present[i]:
                frame["landmarks"] = np.round(self.landmarks[i].astype(np.float64), 2).tolist()
                frame["to_reference"] = self.to_reference[i].astype(np.float64).tolist()
            frames.append(frame)
        return {"fps": self.fps, "width": self.width, "height": self.height, "summary": self.summary(),
                "frames": frames}

    @classmethod
    def from_json(cls, doc: dict) -> FaceTrack:
        frames = doc["frames"]
        n = len(frames)
        landmarks = np.zeros((n, 468, 2), np.float32)
        matrices = np.zeros((n, 3, 3), np.float32)
        for i, frame in enumerate(frames):
            if frame["present"]:
                landmarks[i] = frame["landmarks"]
                matrices[i] = frame["to_reference"]
        return cls(fps=float(doc["fps"]), width=int(doc["width"]), height=int(doc["height"]),
                   present=np.array([f["present"] for f in frames], bool),
                   status=np.array([Status[f["status"]] for f in frames], np.uint8),
                   landmarks=landmarks, to_reference=matrices,
                   lip=np.array([[f["lip"][k] for k in LIP_NAMES] for f in frames], np.float32).reshape(n, 4),
                   score=np.array([f["score"] for f in frames], np.float32))


_LANDMARK_STEP = 1 / 8
"""Landmarks are stored in the npz as int16 multiples of 1/8 pixel (exact enough, half the size)."""


def _save_npz(track: FaceTrack, path: Path) -> None:
    fixed = np.round(track.landmarks / _LANDMARK_STEP)
    landmarks = fixed.astype(np.int16) if np.abs(fixed).max(initial=0) < 32767 else track.landmarks
    np.savez_compressed(path, fps=np.float64(track.fps), size=np.array([track.width, track.height]),
                        present=track.present, status=track.status, landmarks=landmarks,
                        to_reference=track.to_reference.astype(np.float32),
                        lip=track.lip.astype(np.float16), score=track.score.astype(np.float16))


def _load_npz(path: Path) -> FaceTrack:
    with np.load(path) as data:
        landmarks = data["landmarks"]
        if landmarks.dtype == np.int16:
            landmarks = landmarks.astype(np.float32) * _LANDMARK_STEP
        return FaceTrack(fps=float(data["fps"]), width=int(data["size"][0]), height=int(data["size"][1]),
                         present=data["present"].astype(bool), status=data["status"].astype(np.uint8),
                         landmarks=landmarks.astype(np.float32), to_reference=data["to_reference"].astype(np.float32),
                         lip=data["lip"].astype(np.float32), score=data["score"].astype(np.float32))
