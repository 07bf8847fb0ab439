"""The subject's mouth store: the footage's own pixels around the mouth, as short-GOP H.264.

Per video, every frame's mouth region is cut out of the decoded footage as an integer-pixel crop
(no resampling: the crop follows the head by whole pixels) and encoded as a small H.264 video
``mouths/<id>.mp4`` with a keyframe every :data:`KEYFRAME_INTERVAL` frames; ``mouths/<id>.npz``
holds where each crop sits in its frame. The compositor warps these pixels straight into the
output frame with one composed transform (source crop -> source frame -> reference -> background
frame), so a mouth is resampled once between the source footage and the output.

The crop covers the footprint of the reference ``MOUTH_BOX`` in the frame, so its size follows
the face size in the footage: a 1080p close-up keeps its mouth at full resolution. Only a face
whose box is wider than :data:`MAX_CROP_WIDTH` pixels (4K close-ups) is stored decimated by a
whole factor (area averaging), which bounds the store and the render cost.

Reading is random access by frame and memory-bounded: a reader keeps at most two GOPs of decoded
crops per video and a few videos open (:class:`MouthStore`).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import av
import cv2
import numpy as np

from rewrite.errors import SubjectError
from rewrite.face.reference import MOUTH_BOX_CORNERS, apply
from rewrite.media.writer import TEXTURE_X264_PARAMS

KEYFRAME_INTERVAL = 12
"""Frames per GOP: a random access decodes at most this many crops (0.5 s at 24-25 fps)."""

CRF = 12
"""x264 quality of the store of crops narrower than :data:`WIDE_CROP` (see docs/subject-format.md)."""

WIDE_CRF = 8
"""x264 quality of the store of crops at least :data:`WIDE_CROP` pixels wide (HD faces): a subject's
per-frame tables weigh as much as its footage at 360x288 but almost nothing at HD, where the store
can afford the bytes that keep the footage's fine detail (0.96 against 0.91 at CRF 12 on grained
720p footage, +38 % store bytes: docs/decisions/2026-12-17-hd-detail-round2.md)."""

WIDE_CROP = 256
"""Stored crop width (pixels) from which :data:`WIDE_CRF` applies: a face ~1.7x GRID's at 360x288
(whose crops are 148 wide)."""

X264_PARAMS = TEXTURE_X264_PARAMS
"""The store keeps the footage's fine texture (`rewrite.media.writer.TEXTURE_X264_PARAMS`)."""

PRESET = "veryfast"
"""x264 speed preset of the store of crops narrower than :data:`WIDE_CROP`."""

WIDE_PRESET = "ultrafast"
"""x264 speed preset of the store of wide crops: at CRF 8 on grained 1080p footage it encodes a
540x402 crop in a fifth of ``veryfast``'s CPU (x264 was the build's largest cost after decoding)
and keeps more of the grain (no deblocking filter), for ~20 % more store bytes
(docs/decisions/2026-12-17-video-io-speed.md)."""

MAX_CROP_WIDTH = 800
"""Widest mouth crop stored at full resolution, in pixels (a 1080p close-up's mouth box is ~700)."""

MARGIN = 8
"""Pixels of the frame kept around the mouth box's footprint: room for the interpolation kernel,
the half-pixel changes of the smoothed pose and the jaw warp's small shifts."""

OPEN_VIDEOS = 4
"""Mouth videos a :class:`MouthStore` keeps open at once (each with up to two decoded GOPs)."""


@dataclass(frozen=True)
class CropGeometry:
    """Where the stored mouth crops of one video sit in its frames.

    Attributes
    ----------
    origin : int32[N, 2]
        Top-left frame pixel (x, y) of each frame's crop.
    size : (int, int)
        Width and height of the crop in frame pixels (multiples of ``2 * step``).
    step : int
        Decimation: stored pixel ``(u, v)`` averages frame pixels ``origin + step * (u, v)`` and the
        ``step - 1`` after each (1: the footage's own pixels).
    """

    origin: np.ndarray
    size: tuple[int, int]
    step: int

    @property
    def stored_size(self) -> tuple[int, int]:
        """Width and height of the encoded crops."""
        return self.size[0] // self.step, self.size[1] // self.step

    def to_crop(self, frames: np.ndarray) -> np.ndarray:
        """``float64[k, 3, 3]``: frame pixels -> stored-crop pixels, for video frames ``frames``."""
        k = float(self.step)
        out = np.zeros((len(frames), 3, 3))
        out[:, 0, 0] = out[:, 1, 1] = 1.0 / k
        out[:, :2, 2] = -(self.origin[frames] + (k - 1) / 2) / k
        out[:, 2, 2] = 1.0
        return out

    def save(self, path: Path) -> None:
        np.savez(path, origin=self.origin, size=np.array(self.size), step=np.array(self.step))

    @classmethod
    def load(cls, path: Path) -> CropGeometry:
        try:
            with np.load(path) as data:
                return cls(data["origin"].astype(np.int32), (int(data["size"][0]), int(data["size"][1])),
                           int(data["step"]))
        except (OSError, KeyError, ValueError) as exc:
            raise SubjectError(f"{path}: the subject's mouth crop table is missing or damaged ({exc}); rebuild the "
                               "subject from its footage with 'rewrite subject build'") from None


def crop_geometry(to_reference: np.ndarray, present: np.ndarray, width: int, height: int) -> CropGeometry:
    """The crops of one video from its face track: the mouth box's footprint plus :data:`MARGIN`.

    The size is the largest footprint over the video (so no frame's mouth is cut), the position
    follows each frame's footprint centre by whole pixels (even, so 4:2:0 chroma stays aligned).
    Frames without a face take the position of the nearest frame with one.
    """
    n = len(present)
    centres = np.zeros((n, 2))
    extent = np.array([64.0, 64.0])
    faces = np.flatnonzero(present)
    if len(faces):
        low, high = footprints(to_reference[faces])
        centres[faces] = (low + high) / 2
        extent = (high - low).max(axis=0) + 2 * MARGIN
        nearest = faces[np.clip(np.searchsorted(faces, np.arange(n)), 0, len(faces) - 1)]
        before = faces[np.clip(np.searchsorted(faces, np.arange(n), side="right") - 1, 0, len(faces) - 1)]
        closer = np.where(np.abs(before - np.arange(n)) <= np.abs(nearest - np.arange(n)), before, nearest)
        centres = centres[closer]
    size, step = _crop_size(extent, width, height)
    return CropGeometry(_place(centres, size, width, height), size, step)


def footprints(to_reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lowest and highest frame pixel ``(x, y)`` of the mouth box's footprint, ``float64[k, 2]`` each,
    for ``k`` face poses M (``[k, 3, 3]``)."""
    to_image = np.linalg.inv(np.asarray(to_reference, np.float64))
    mapped = np.stack([apply(m, MOUTH_BOX_CORNERS) for m in to_image])  # (k, 4, 2)
    return mapped.min(axis=1), mapped.max(axis=1)


def _crop_size(extent: np.ndarray, width: int, height: int) -> tuple[tuple[int, int], int]:
    """Crop size (multiples of ``2 * step``, within the frame) and decimation for a footprint ``extent``."""
    step = max(1, int(np.ceil(extent[0] / MAX_CROP_WIDTH)))
    unit = 2 * step
    limit = np.array([width - width % unit, height - height % unit])
    size = np.minimum(np.ceil(extent / unit) * unit, limit).astype(int)
    return (int(size[0]), int(size[1])), step


def _place(centres: np.ndarray, size: tuple[int, int], width: int, height: int) -> np.ndarray:
    """``int32[k, 2]`` top-left corners of crops of ``size`` centred on ``centres`` (even, inside the frame)."""
    origin = np.round((centres - np.array(size) / 2) / 2) * 2
    return np.clip(origin, 0, np.array([width, height]) - np.array(size)).astype(np.int32)


def cut(frame: np.ndarray, geometry: CropGeometry, index: int) -> np.ndarray:
    """The stored crop of one decoded frame."""
    x, y = geometry.origin[index]
    w, h = geometry.size
    crop = frame[y:y + h, x:x + w]
    if geometry.step == 1:
        return np.ascontiguousarray(crop)
    return cv2.resize(crop, geometry.stored_size, interpolation=cv2.INTER_AREA)


def store_coding(stored_width: int) -> dict:
    """The :class:`~rewrite.media.VideoWriter` settings of a store of crops ``stored_width`` pixels
    wide: :data:`CRF` and :data:`PRESET`, or :data:`WIDE_CRF` and :data:`WIDE_PRESET` from
    :data:`WIDE_CROP`, with the texture-keeping deadzone and a keyframe every :data:`KEYFRAME_INTERVAL`."""
    wide = stored_width >= WIDE_CROP
    return {"crf": WIDE_CRF if wide else CRF, "preset": WIDE_PRESET if wide else PRESET, "x264_params": X264_PARAMS,
            "keyframe_interval": KEYFRAME_INTERVAL, "faststart": False}


def write_store(footage: Path, to_reference: np.ndarray, present: np.ndarray, fps: float,
                video_path: Path, geometry_path: Path) -> CropGeometry:
    """Decode ``footage`` once and write its mouth crops (``video_path``) and their geometry.

    ``to_reference``/``present`` are the video's face track as the subject stores it; frame ``i``
    of the footage (read at its own rate, as tracking read it) is row ``i``.
    """
    from rewrite.media import VideoReader, VideoWriter
    with VideoReader(footage) as reader:
        geometry = crop_geometry(to_reference, present, reader.width, reader.height)
        width, height = geometry.stored_size
        with VideoWriter(video_path, fps, width, height, **store_coding(width)) as writer:
            for index, frame in zip(range(len(present)), reader):
                writer.write(cut(frame, geometry, index))
            for _ in range(writer.frames_written, len(present)):  # a stream shorter than its track: pad
                writer.write(np.zeros((height, width, 3), np.uint8))
    geometry.save(geometry_path)
    return geometry


ONE_PASS_PIXELS = 1280 * 720
"""Frames of at least this many pixels get their mouth store written during the tracking pass
(:class:`CropRecorder`): decoding HD footage a second time is the largest cost of its build."""

SLACK = 0.1
""":class:`CropRecorder`'s crops are the first face's footprint plus this fraction of its width on
each axis (and :data:`MARGIN`), so the mouth under the smoothed pose and a face that grows a little
stay inside."""


class CropRecorder:
    """Writes a video's mouth store during its tracking pass, saving a second decode of HD footage.

    Called with every decoded frame and its raw pose M (None without a face), in order. The crop
    size is fixed at the first face: its footprint enlarged by :data:`SLACK` and :data:`MARGIN`
    (the store is one video); each crop follows its frame's raw footprint centre. The track's final
    (smoothed) poses are only known afterwards, so :meth:`finish` checks that every usable frame's
    footprint plus :data:`MARGIN` lies inside its crop; when one does not (the face grew or moved
    fast), or the frames are smaller than :data:`ONE_PASS_PIXELS`, it returns None and the
    caller writes the store from a second decode (:func:`write_store`). Frames before the first face
    are stored black (they have no face, so no dub reads them).
    """

    def __init__(self, video_path: Path, fps: float) -> None:
        self._path, self._fps = video_path, fps
        self._writer = None
        self._size: tuple[int, int] = (0, 0)
        self._step = 1
        self._frame_size: tuple[int, int] | None = None
        self._origins: list[np.ndarray] = []
        self._waiting = 0
        self._centre: np.ndarray | None = None

    def __call__(self, frame: np.ndarray, to_reference: np.ndarray | None) -> None:
        if self._frame_size is None:
            self._frame_size = (frame.shape[1], frame.shape[0])
        width, height = self._frame_size
        if width * height < ONE_PASS_PIXELS:
            return
        if to_reference is not None:
            low, high = footprints(to_reference[None])
            self._centre = (low[0] + high[0]) / 2
            if self._writer is None:
                self._open((high - low)[0])
        if self._writer is None:
            self._waiting += 1
            return
        origin = _place(self._centre[None], self._size, width, height)
        self._origins.append(origin[0])
        self._writer.write(cut(frame, CropGeometry(origin, self._size, self._step), 0))

    def _open(self, extent: np.ndarray) -> None:
        from rewrite.media import VideoWriter

        width, height = self._frame_size
        self._size, self._step = _crop_size(extent.max() * SLACK + extent + 2 * MARGIN, width, height)
        stored = (self._size[0] // self._step, self._size[1] // self._step)
        self._writer = VideoWriter(self._path, self._fps, *stored, **store_coding(stored[0]))
        self._origins += [_place(self._centre[None], self._size, width, height)[0]] * self._waiting
        for _ in range(self._waiting):
            self._writer.write(np.zeros((stored[1], stored[0], 3), np.uint8))

    def finish(self, to_reference: np.ndarray, present: np.ndarray, geometry_path: Path) -> CropGeometry | None:
        """Close the store; its geometry (saved) if it serves every usable frame of the final track, else
        None (and no store file)."""
        if self._writer is None:
            return None
        writer, self._writer = self._writer, None
        geometry = CropGeometry(np.array(self._origins, np.int32).reshape(-1, 2), self._size, self._step)
        faces = np.flatnonzero(present)
        if len(self._origins) != len(present) or not covers(geometry, to_reference[faces], faces, *self._frame_size):
            writer.__exit__(SubjectError, None, None)  # as on an error: the partial file is dropped
            return None
        writer.close()
        geometry.save(geometry_path)
        return geometry

    def abort(self) -> None:
        """Drop a store being written (the tracking failed)."""
        if self._writer is not None:
            self._writer.__exit__(SubjectError, None, None)
            self._writer = None


def covers(geometry: CropGeometry, to_reference: np.ndarray, frames: np.ndarray, width: int, height: int) -> bool:
    """Whether each of video frames ``frames``' crop holds its mouth box's footprint under pose
    ``to_reference[k]`` plus :data:`MARGIN` (as far as the frame reaches)."""
    if not len(frames):
        return True
    low, high = footprints(to_reference)
    need_low = np.maximum(low - MARGIN, 0)
    need_high = np.minimum(high + MARGIN, np.array([width, height]))
    origin = geometry.origin[frames]
    return bool(np.all(need_low >= origin) and np.all(need_high <= origin + np.array(geometry.size)))


class _MouthVideo:
    """Random access to one mouth video: seek to the keyframe before, decode forward, keep two GOPs."""

    def __init__(self, path: Path, fps: float) -> None:
        try:
            self._container = av.open(str(path))
        except (OSError, av.error.FFmpegError) as exc:
            raise SubjectError(f"{path}: the subject's mouth images are missing or damaged ({exc}); rebuild the "
                               "subject from its footage with 'rewrite subject build'") from None
        self.path = path
        self._stream = self._container.streams.video[0]
        # one thread: a crop is small, and FFmpeg's frame threads cost ~20 % more CPU per crop
        # (docs/decisions/2026-12-17-video-io-speed.md); the render reads crops on a thread of its own
        self._stream.codec_context.thread_count = 1
        self._fps = fps
        self._decoded: OrderedDict[int, np.ndarray] = OrderedDict()
        self._frames = None
        self._next = -1  # index the running decoder yields next

    def close(self) -> None:
        self._container.close()

    def frame(self, index: int) -> np.ndarray:
        if index in self._decoded:
            return self._decoded[index]
        if self._frames is None or not self._next <= index < self._next + KEYFRAME_INTERVAL:
            self._seek(index)
        for frame in self._frames:
            got = int(round(float(frame.time) * self._fps))
            # OpenCV's I420 -> BGR: the exact inverse of the writer's conversion, 100x faster than swscale's per-frame context
            image = cv2.cvtColor(frame.to_ndarray(), cv2.COLOR_YUV2BGR_I420)
            self._decoded[got] = image
            while len(self._decoded) > 2 * KEYFRAME_INTERVAL:
                self._decoded.popitem(last=False)
            self._next = got + 1
            if got >= index:
                break
        if index not in self._decoded:
            raise SubjectError(f"{self.path}: frame {index} is missing from the subject's mouth images; rebuild "
                               "the subject from its footage with 'rewrite subject build'")
        return self._decoded[index]

    def _seek(self, index: int) -> None:
        stream = self._stream
        target = int(round(index / self._fps / stream.time_base)) + (stream.start_time or 0)
        self._container.seek(target, stream=stream, backward=True, any_frame=False)
        self._frames = self._container.decode(stream)
        self._next = index - KEYFRAME_INTERVAL  # unknown until decoded; forces no further seek before it


class MouthStore:
    """Reads stored mouth crops by (video, frame), a few videos open at a time (memory-bounded)."""

    def __init__(self, root: Path) -> None:
        self._root = root
        self._open: OrderedDict[str, _MouthVideo] = OrderedDict()
        self._geometry: dict[str, CropGeometry] = {}

    def geometry(self, relative: str) -> CropGeometry:
        """The crop geometry of the mouth video at ``relative`` (its ``.npz`` beside it), cached."""
        if relative not in self._geometry:
            self._geometry[relative] = CropGeometry.load(self._root / Path(relative).with_suffix(".npz"))
        return self._geometry[relative]

    def crops(self, relative: str, fps: float, frames: np.ndarray) -> list[np.ndarray]:
        """Stored crops of video frames ``frames`` (in any order; read in frame order)."""
        video = self._open.pop(relative, None) or _MouthVideo(self._root / relative, fps)
        self._open[relative] = video
        while len(self._open) > OPEN_VIDEOS:
            self._open.popitem(last=False)[1].close()
        out: list[np.ndarray] = [None] * len(frames)  # type: ignore[list-item]
        for i in np.argsort(frames, kind="stable"):
            out[i] = video.frame(int(frames[i]))
        return out

    def close(self) -> None:
        for video in self._open.values():
            video.close()
        self._open.clear()
