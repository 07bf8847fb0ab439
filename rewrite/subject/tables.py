"""The subject's tables as arrays, with no file in them (docs/subject-format.md).

* the frame table (:class:`FrameTable`): per global frame (all videos' frames numbered one after
  another) its video, face presence, unusable-frame status, lip vector, transform to the reference
  face and mesh score;
* the clip table (:class:`ClipTable`): per triphone clip its video, phone context, viseme classes,
  phone boundaries in frames, frame range, lip samples and whether every frame of it has a usable face;
* :class:`SubjectVideo`, the manifest's record of one source video.

:mod:`rewrite.subject.storage` saves and loads them, :mod:`rewrite.subject.build` makes them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Self

import numpy as np

from rewrite.audio.segmentation import Segmentation
from rewrite.subject.clips import Shots, clip_bounds, clip_sample_lips, contexts, phone_timeline
from rewrite.subject.visemes import PHONES, VISEME_NUMBER

if TYPE_CHECKING:
    from rewrite.face import FaceTrack


@dataclass(frozen=True)
class SubjectVideo:
    """One source video of a subject. Paths are relative to the subject directory."""

    id: str
    source: str
    sha256: str
    fps: float
    width: int
    height: int
    frames: int
    offset: int
    duration: float
    transcript: str | None
    footage: str
    segmentation: str
    track: str
    mouths: str


@dataclass(frozen=True)
class _Table:
    """Columns of equal length, saved in the index as ``<prefix>_<column>`` arrays."""

    video: np.ndarray

    def __len__(self) -> int:
        return len(self.video)

    @classmethod
    def concat(cls, tables: Sequence[Self]) -> Self:
        """The tables one after the other (videos appended to a subject)."""
        return cls(**{n: np.concatenate([getattr(t, n) for t in tables]) for n in cls.__dataclass_fields__})

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], prefix: str) -> Self:
        """The table from the index's ``<prefix>_<column>`` arrays."""
        return cls(**{n: arrays[f"{prefix}_{n}"] for n in cls.__dataclass_fields__})

    def arrays(self, prefix: str) -> dict[str, np.ndarray]:
        """The columns as the index stores them, ``<prefix>_<column>``."""
        return {f"{prefix}_{n}": getattr(self, n) for n in self.__dataclass_fields__}


@dataclass(frozen=True)
class FrameTable(_Table):
    """Per global frame, the face track of the subject's footage (less the landmarks, which
    :attr:`Subject.landmarks` memory-maps).

    Attributes
    ----------
    video
        ``int32[N]`` index into ``Subject.videos``.
    present
        ``bool[N]``: the frame has a usable face.
    status
        ``uint8[N]``: :class:`rewrite.face.Status` (why a frame is unusable).
    lip
        ``float32[N, 4]`` lip vector (:attr:`rewrite.face.FaceTrack.lip`).
    to_reference
        ``float32[N, 3, 3]`` transform from image pixels to the reference face (zeros without a face).
    score
        ``float32[N]`` face-mesh confidence.
    """

    present: np.ndarray
    status: np.ndarray
    lip: np.ndarray
    to_reference: np.ndarray
    score: np.ndarray

    @classmethod
    def of_track(cls, track: FaceTrack, video: int) -> FrameTable:
        """The rows of one video's face track (``video``: its index in the subject)."""
        return cls(video=np.full(len(track.present), video, dtype=np.int32),
                   present=np.asarray(track.present, dtype=bool),
                   status=np.asarray(track.status, dtype=np.uint8), lip=np.asarray(track.lip, dtype=np.float32),
                   to_reference=np.asarray(track.to_reference, dtype=np.float32),
                   score=np.asarray(track.score, dtype=np.float32))

    def shots(self) -> Shots:
        """The :class:`~rewrite.subject.clips.Shots` of all the subject's frames (global numbers)."""
        return Shots.of(self.present, shot_cuts(self.status), self.video)


@dataclass(frozen=True)
class ClipTable(_Table):
    """Per triphone clip (``C`` rows, ordered by video, then by phone).

    Attributes
    ----------
    video
        ``int32[C]`` index into ``Subject.videos``.
    position
        ``int32[C]`` index of the centre phone in its video's phone timeline.
    phones
        ``int8[C, 5]`` indices into :data:`rewrite.subject.visemes.PHONES`: the original context
        (left2, left, centre, right, right2), ``sil`` beyond the ends of the video.
    visemes
        ``int8[C, 5]`` viseme class numbers (1-26) of the same five phones.
    bounds
        ``float32[C, 4]`` start of the left phone, start and end of the centre phone, end of the
        right phone, in fractional frames of the clip's own video (``seconds * fps``).
    frames
        ``int64[C, 2]`` global frame range ``[first, stop)`` the clip spans.
    lip
        ``float32[C, 3, S, 4]`` lip vectors sampled ``S`` times in each of the three phones
        (what D_s compares; :func:`rewrite.subject.clips.clip_sample_lips`).
    usable
        ``bool[C]``: every frame the clip shows has a usable face (a cut's first frame, which has
        none, shows the next frame: :class:`rewrite.subject.clips.Shots`).
    """

    position: np.ndarray
    phones: np.ndarray
    visemes: np.ndarray
    bounds: np.ndarray
    frames: np.ndarray
    lip: np.ndarray
    usable: np.ndarray

    def name(self, clip: int) -> str:
        """The clip's triphone, ``"T-IY-P"`` style."""
        return "-".join(PHONES[p] for p in self.phones[clip, 1:4])

    def successors(self) -> np.ndarray:
        """``int64[C]``: the next clip of the same video (its natural continuation), or -1."""
        nxt = np.arange(1, len(self) + 1, dtype=np.int64)
        same = np.zeros(len(self), dtype=bool)
        same[:-1] = self.video[1:] == self.video[:-1]
        return np.where(same, nxt, -1)


def shot_cuts(status: np.ndarray) -> np.ndarray:
    """``bool[N]``: the frames whose status says a new shot starts there."""
    from rewrite.face import Status  # noqa: PLC0415  (the face package loads the tracker; tables need not)

    return np.asarray(status) == Status.SHOT_CUT


def video_clips(segmentation: Segmentation, fps: float, present: np.ndarray, status: np.ndarray, lip: np.ndarray,
                *, video: int, offset: int) -> ClipTable:
    """The clip table of one video: one clip per phone of its timeline.

    Parameters
    ----------
    segmentation
        The video's phones.
    fps
        The video's frame rate.
    present, status, lip
        The video's per-frame face presence ``bool[N]``, :class:`rewrite.face.Status` ``uint8[N]``
        and lip vectors ``float[N, 4]``.
    video, offset
        The video's index in the subject and the global number of its first frame.
    """
    timeline = phone_timeline(segmentation)
    n_frames = len(present)
    bounds = clip_bounds(timeline.bounds) * fps
    first = np.clip(np.floor(bounds[:, 0]), 0, n_frames - 1).astype(np.int64)
    stop = np.clip(np.ceil(bounds[:, 3]), first + 1, n_frames).astype(np.int64)
    shots = Shots.of(present, shot_cuts(status))
    missing = np.concatenate([[0], np.cumsum(~shots.has_face(present))])
    usable = (missing[stop] - missing[first]) == 0
    phones = contexts(timeline.labels)
    n = len(timeline)
    return ClipTable(
        video=np.full(n, video, dtype=np.int32),
        position=np.arange(n, dtype=np.int32),
        phones=phones,
        visemes=VISEME_NUMBER[phones],
        bounds=bounds.astype(np.float32),
        frames=np.stack([first, stop], axis=1) + offset,
        lip=clip_sample_lips(bounds, np.nan_to_num(lip), shots),
        usable=usable,
    )


def lip_scale(frames: FrameTable) -> np.ndarray:
    """Per-component spread of the lip vectors over frames with a face (1 where there is none)."""
    lip = frames.lip[frames.present]
    scale = lip.std(axis=0) if len(lip) > 1 else np.ones(4)
    return np.where(scale > 1e-6, scale, 1.0).astype(np.float32)
