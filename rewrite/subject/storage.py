"""The subject on disk: the loaded :class:`Subject`, its manifest, generations and lock (docs/subject-format.md).

A subject directory holds copies of the source footage (the compositing stage needs their frames
as backgrounds), per video the segmentation and the face track, the mouth store
(the footage's own pixels around the mouth as short-GOP H.264, :mod:`rewrite.subject.mouths`),
and one *index* file with the two tables of :mod:`rewrite.subject.tables` (the frames'
landmarks sit beside it in one memory-mapped ``.npy``, so a dub reads the face track of every
frame it needs without opening a file per video).

``subject.json`` names the index and landmark files of the current generation; it is replaced last
and atomically (:func:`write_generation`), so a build or an append that stops half-way leaves the
previous subject intact. Writers of a new generation take turns under :func:`exclusive`.
"""

from __future__ import annotations

import fcntl
import json
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from rewrite import __version__
from rewrite.errors import SubjectError
from rewrite.outputs import atomic_output
from rewrite.subject.clips import SAMPLES_PER_PHONE
from rewrite.subject.mouths import (CRF, KEYFRAME_INTERVAL, MAX_CROP_WIDTH, PRESET, WIDE_CROP, WIDE_CRF, WIDE_PRESET,
                                    X264_PARAMS, MouthStore)
from rewrite.subject.tables import ClipTable, FrameTable, SubjectVideo, lip_scale
from rewrite.subject.visemes import PHONES

if TYPE_CHECKING:  # the face stage (mediapipe, cv2) loads only when a track is needed
    from rewrite.audio.segmentation import Segmentation
    from rewrite.face import FaceTrack

FORMAT = "video-rewrite-subject"
VERSION = 3
"""Format version; :meth:`Subject.load` refuses any other (reindex or rebuild the subject).
Version 2 added the frames' transforms, scores and landmarks (version 1 kept them per video only);
version 3 stores the mouths as crops of the footage in H.264 instead of 176x112 ``.npy`` images."""

MANIFEST = "subject.json"


@dataclass
class Subject:
    """A loaded subject directory (:meth:`load`); mouth images and landmarks are memory-mapped."""

    root: Path
    videos: list[SubjectVideo]
    frames: FrameTable
    clips: ClipTable
    lip_scale: np.ndarray
    generation: int
    created_with: str
    landmarks_file: str
    warnings: list[str] = field(default_factory=list)
    _maps: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    _store: MouthStore | None = field(default=None, repr=False)

    # ------------------------------------------------------------------ reading

    @classmethod
    def load(cls, directory: str | Path) -> Subject:
        """Open a subject directory written by :func:`rewrite.subject.build`.

        Raises
        ------
        SubjectError
            When the directory or its manifest is missing, of another format or version, or damaged.
        """
        root = Path(directory)
        manifest = read_manifest(root)
        try:
            with np.load(root / manifest["index"]) as data:
                arrays = {k: data[k] for k in data.files}
            frames = FrameTable.from_arrays(arrays, "frame")
            clips = ClipTable.from_arrays(arrays, "clip")
            videos = [SubjectVideo(**v) for v in manifest["videos"]]
        except (OSError, KeyError, TypeError, ValueError) as exc:
            raise SubjectError(f"{root}: the subject's index {manifest['index']} is damaged ({exc}); "
                               f"rebuild it with 'rewrite subject reindex {root}'") from None
        subject = cls(root=root, videos=videos, frames=frames, clips=clips,
                      lip_scale=np.asarray(manifest["lip_scale"], dtype=np.float32),
                      generation=int(manifest["generation"]), created_with=manifest.get("created_with", "?"),
                      landmarks_file=manifest["landmarks"], warnings=list(manifest.get("warnings", [])))
        if subject.landmarks.shape[:1] != (len(frames),):  # mapped now: it outlives a later generation's clean-up
            raise SubjectError(f"{subject.path(subject.landmarks_file)}: has {len(subject.landmarks)} frames, the index "
                               f"{len(frames)}; rebuild it from the face tracks with 'rewrite subject reindex {root}'")
        return subject

    @cached_property
    def video_offsets(self) -> np.ndarray:
        """``int64[V]`` global number of each video's first frame."""
        return np.array([v.offset for v in self.videos], dtype=np.int64)

    @cached_property
    def video_fps(self) -> np.ndarray:
        """``float64[V]`` frame rate of each video."""
        return np.array([v.fps for v in self.videos], dtype=np.float64)

    @cached_property
    def video_frames(self) -> np.ndarray:
        """``int64[V]`` frames per video."""
        return np.array([v.frames for v in self.videos], dtype=np.int64)

    def path(self, relative: str) -> Path:
        return self.root / relative

    def _map(self, relative: str, remedy: str) -> np.ndarray:
        """The ``.npy`` file ``relative`` memory-mapped (once); ``remedy`` says how to repair it."""
        if relative not in self._maps:
            try:
                self._maps[relative] = np.load(self.path(relative), mmap_mode="r")
            except (OSError, ValueError) as exc:
                raise SubjectError(f"{self.path(relative)}: missing or damaged ({exc}); {remedy}") from None
        return self._maps[relative]

    @property
    def landmarks(self) -> np.ndarray:
        """``float32[N, 468, 2]`` face-mesh landmarks of every global frame in image pixels
        (memory-mapped, zeros without a face)."""
        return self._map(self.landmarks_file, f"rebuild it from the face tracks with 'rewrite subject reindex {self.root}'")

    def mouth_crops(self, frames: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
        """The stored mouth pixels of global ``frames`` (the footage's own, cropped), and
        ``float64[k, 3, 3]`` maps from each frame's image pixels into its crop's pixels.

        Crops of different videos differ in size. Decoded from the mouth store on demand, a few
        GOPs at a time (:class:`rewrite.subject.mouths.MouthStore`): a long plan costs no memory.
        """
        if self._store is None:
            self._store = MouthStore(self.root)
        frames = np.asarray(frames, dtype=np.int64).ravel()
        crops: list[np.ndarray] = [None] * len(frames)  # type: ignore[list-item]
        to_crop = np.zeros((len(frames), 3, 3))
        videos = self.frames.video[frames]
        for v in np.unique(videos):
            rows = np.flatnonzero(videos == v)
            record = self.videos[v]
            local = frames[rows] - record.offset
            to_crop[rows] = self._store.geometry(record.mouths).to_crop(local)
            for row, crop in zip(rows, self._store.crops(record.mouths, record.fps, local)):
                crops[row] = crop
        return crops, to_crop

    def mouth_images(self, frames: np.ndarray) -> np.ndarray:
        """Pose-normalised mouth images (``MOUTH_SIZE``, reference pixels) of global frames
        ``int[...]``, as ``uint8[..., H, W, 3]``, warped from the store (for analysis; the
        compositor warps the crops into the output directly). Zeros where there is no face."""
        from rewrite.face.reference import MOUTH_SIZE, to_mouth

        frames = np.asarray(frames, dtype=np.int64)
        flat = frames.ravel()
        width, height = MOUTH_SIZE
        out = np.zeros((len(flat), height, width, 3), dtype=np.uint8)
        crops, to_crop = self.mouth_crops(flat)
        for i, frame in enumerate(flat):
            if self.frames.present[frame]:
                mouth_to_crop = to_crop[i] @ np.linalg.inv(to_mouth(self.frames.to_reference[frame].astype(np.float64)))
                out[i] = cv2.warpAffine(crops[i], mouth_to_crop[:2], (width, height),
                                        flags=cv2.INTER_CUBIC | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_REPLICATE)
        return out.reshape(*frames.shape, height, width, 3)

    def track(self, video: int) -> FaceTrack:
        """The :class:`rewrite.face.FaceTrack` of one video, a view of the frame table (its
        landmarks stay memory-mapped), so asking for every video's track reads no file."""
        from rewrite.face import FaceTrack

        v = self.videos[video]
        rows = slice(v.offset, v.offset + v.frames)
        f = self.frames
        return FaceTrack(fps=v.fps, width=v.width, height=v.height, present=f.present[rows], status=f.status[rows],
                         landmarks=self.landmarks[rows], to_reference=f.to_reference[rows], lip=f.lip[rows],
                         score=f.score[rows])

    def segmentation(self, video: int) -> Segmentation:
        """The :class:`~rewrite.audio.segmentation.Segmentation` of one video."""
        from rewrite.audio.segmentation import read

        return read(self.path(self.videos[video].segmentation))

    def footage(self, video: int) -> Path:
        """The subject's copy of one source video."""
        return self.path(self.videos[video].footage)


# ---------------------------------------------------------------------------------- manifest and generations

def read_manifest(root: Path, *, check_version: bool = True) -> dict:
    """The manifest of ``root``, checked; ``check_version=False`` accepts any version's (for a
    re-index, which needs only the video records)."""
    if root.exists() and not root.is_dir():
        raise SubjectError(f"{root}: is a file, not a subject directory; give the directory that "
                           "'rewrite subject build VIDEO -o DIR' made")
    if not root.is_dir():
        raise SubjectError(f"{root}: no such subject directory; build one with 'rewrite subject build VIDEO -o {root}'")
    path = root / MANIFEST
    if not path.is_file():
        raise SubjectError(f"{root}: not a subject directory (no {MANIFEST}); build one with 'rewrite subject build VIDEO -o {root}'")
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SubjectError(f"{path}: unreadable ({exc}); rebuild the subject") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise SubjectError(f"{path}: not a video-rewrite subject manifest; build one with 'rewrite subject build'")
    version = manifest.get("version")
    if check_version and version != VERSION:
        raise SubjectError(f"{root}: subject format version {version} is not supported by this video-rewrite "
                           f"(it reads version {VERSION}); bring it up to date with 'rewrite subject reindex {root}' "
                           "(no tracking again), or rebuild it from its footage with 'rewrite subject build'")
    needed = ("index", "landmarks", "videos", "lip_scale", "generation") if check_version else ("videos", "generation")
    for key in needed:
        if key not in manifest:
            raise SubjectError(f"{path}: the manifest lacks {key!r}; rebuild the subject")
    return manifest


@contextmanager
def exclusive(root: Path) -> Iterator[None]:
    """Hold the subject's re-index lock (``flock`` on ``root/.upgrade.lock``), so that processes
    writing a new generation of the same subject (a re-index, an automatic upgrade, an append) take turns:
    at the same time they would write the same temporary files."""
    try:
        lock = open(root / ".upgrade.lock", "a")
    except OSError as exc:
        raise SubjectError(f"{root}: the subject cannot be written here ({exc.strerror or exc}); copy it to a "
                           "writable place and work on the copy (a subject of an older format version: "
                           "run 'rewrite subject reindex COPY' first)") from None
    with lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
        yield


def write_generation(root: Path, videos: list[SubjectVideo], frames: FrameTable, clips: ClipTable,
                     landmarks: list[np.ndarray], warnings: list[str], *, previous: int | None) -> Subject:
    """Write the next generation of the subject in ``root`` (generation 1 when ``previous`` is
    None): index and landmark file first, the manifest naming them last, then generation
    ``previous``'s files go. ``landmarks`` holds the landmark rows video by video. Returns the
    loaded subject."""
    generation = previous + 1 if previous else 1
    index_name, landmarks_name = _write_arrays(root, generation, frames, clips, landmarks)
    _write_manifest(root, generation, index_name, landmarks_name, videos, lip_scale(frames), warnings)
    if previous:
        remove_files(root / name for name in _generation_files(previous))
    return Subject.load(root)


def _generation_files(generation: int) -> tuple[str, str]:
    """The names of a generation's index and landmark file."""
    return f"index-{generation:04d}.npz", f"landmarks-{generation:04d}.npy"


def _write_arrays(root: Path, generation: int, frames: FrameTable, clips: ClipTable,
                  landmarks: list[np.ndarray]) -> tuple[str, str]:
    """Write a generation's landmark file and index; returns their names."""
    index_name, landmarks_name = _generation_files(generation)
    written = [root / landmarks_name, root / index_name]
    try:
        _write_landmarks(written[0], landmarks)
        with atomic_output(written[1]) as tmp, open(tmp, "wb") as f:
            np.savez(f, **frames.arrays("frame"), **clips.arrays("clip"))
    except BaseException:  # a failed write (a full disk) leaves the old generation and no half-made files
        remove_files(written)
        raise
    return index_name, landmarks_name


def _write_manifest(root: Path, generation: int, index_name: str, landmarks_name: str, videos: list[SubjectVideo],
                    scale: np.ndarray, warnings: list[str]) -> None:
    """Replace ``subject.json`` (atomically): from now on it names this generation's files."""
    manifest = {
        "format": FORMAT, "version": VERSION, "generation": generation, "index": index_name,
        "landmarks": landmarks_name, "created_with": f"video-rewrite {__version__}",
        "samples_per_phone": SAMPLES_PER_PHONE, "phones": list(PHONES),
        "mouth_store": {"codec": "h264", "crf": CRF, "wide_crf": WIDE_CRF, "wide_crop": WIDE_CROP,
                        "preset": PRESET, "wide_preset": WIDE_PRESET,
                        "x264_params": X264_PARAMS, "keyframe_interval": KEYFRAME_INTERVAL,
                        "max_crop_width": MAX_CROP_WIDTH},
        "lip_scale": [float(x) for x in scale], "videos": [asdict(v) for v in videos], "warnings": warnings,
    }
    with atomic_output(root / MANIFEST) as tmp:
        tmp.write_text(json.dumps(manifest, indent=1) + "\n", encoding="utf-8")


def _write_landmarks(path: Path, parts: list[np.ndarray]) -> None:
    """Concatenate per-video landmark arrays into one ``.npy`` (atomically), part by part, so
    an append copies the old generation's memory map without holding it in memory."""
    with atomic_output(path) as tmp:
        out = np.lib.format.open_memmap(tmp, mode="w+", dtype=np.float32,
                                        shape=(sum(len(p) for p in parts), *parts[0].shape[1:]))
        row = 0
        for part in parts:
            out[row:row + len(part)] = part
            row += len(part)
        out.flush()
        del out


def remove_files(paths: Iterable[Path]) -> None:
    """Delete the files that exist of ``paths`` (clean-up after a failed or superseded write)."""
    for path in paths:
        path.unlink(missing_ok=True)
