"""Pictures for people checking a composite: side-by-side video, mask overlay video, contact sheet.

A seam is much easier to see than to measure, so :func:`rewrite.composite.render` can write, next
to its result, any of :data:`KINDS`:

``side_by_side``  (``<out>.side_by_side.mp4``) the background frame | the result, with the new audio,
                  and under them the same two mouth crops at full resolution (pixel-exact zoom).
``mask_overlay``  (``<out>.mask_overlay.mp4``) the result with the blend mask tinted green and its
                  half-way contour drawn.
``contact_sheet`` (``<out>.contact_sheet.png``) evenly spaced frames, each as a crop around the
                  mouth: original | result | mask overlay, labelled with frame and time.

Crops are shown at the footage's own resolution: never shrunk, and enlarged only by whole
factors with nearest-neighbour sampling (each pixel a square block), so the sharpness of the
pasted mouth can be judged against the footage's by eye, free of any display resampling.
"""

from __future__ import annotations

from collections.abc import Collection
from pathlib import Path

import cv2
import numpy as np

from rewrite.composite.blend import Composite
from rewrite.errors import UserError
from rewrite.face.preview import grid
from rewrite.media import VideoWriter

KINDS = ("side_by_side", "mask_overlay", "contact_sheet")
CONTACT_SHEET_FRAMES = 12
_CROP_SCALE = 1.1   # crop side in multiples of the mouth region's larger side
_TILE = 200         # smallest contact-sheet tile side: small crops are enlarged by whole factors up to it
_PER_LINE = 2       # sampled frames side by side on one line of the contact sheet


def debug_paths(out_path: Path, kinds: Collection[str]) -> dict[str, Path]:
    """Where each requested debug output goes, beside ``out_path``; rejects unknown kinds."""
    unknown = sorted(set(kinds) - set(KINDS))
    if unknown:
        raise UserError(f"unknown debug output(s) {', '.join(unknown)}; choose from {', '.join(KINDS)}")
    suffix = {"side_by_side": ".mp4", "mask_overlay": ".mp4", "contact_sheet": ".png"}
    return {kind: out_path.with_name(f"{out_path.stem}.{kind}{suffix[kind]}") for kind in KINDS if kind in kinds}


def mask_overlay(result: np.ndarray, composite: Composite) -> np.ndarray:
    """``result`` with the blend mask tinted green and its 0.5 contour drawn in yellow."""
    out = result.copy()
    if composite.roi is None or composite.alpha is None:
        return out
    x0, y0, x1, y1 = composite.roi
    region = out[y0:y1, x0:x1].astype(np.float32)
    a = composite.alpha[..., None] * 0.45
    region = region * (1.0 - a) + np.array([40.0, 220.0, 40.0]) * a
    out[y0:y1, x0:x1] = np.clip(region, 0, 255).astype(np.uint8)
    contours, _ = cv2.findContours((composite.alpha > 0.5).astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(out[y0:y1, x0:x1], contours, -1, (0, 230, 255), 1, cv2.LINE_AA)
    return out


def crop_side(roi: tuple[int, int, int, int]) -> int:
    """Side of the square crop shown around a region of interest (the same for a whole output)."""
    x0, y0, x1, y1 = roi
    return max(8, int(max(x1 - x0, y1 - y0) * _CROP_SCALE))


def crop_box(roi: tuple[int, int, int, int], frame_shape: tuple[int, int], side: int) -> tuple[int, int, int, int]:
    """A square crop of ``side`` pixels centred on a region of interest, shifted into the frame."""
    x0, y0, x1, y1 = roi
    cx, cy = (x0 + x1) // 2, (y0 + y1) // 2
    left = int(np.clip(cx - side // 2, 0, max(frame_shape[1] - side, 0)))
    top = int(np.clip(cy - side // 2, 0, max(frame_shape[0] - side, 0)))
    return left, top, min(left + side, frame_shape[1]), min(top + side, frame_shape[0])


def zoom_factor(side: int) -> int:
    """Whole enlargement of a crop of ``side`` pixels for display (1 for crops of :data:`_TILE` or more)."""
    return max(1, _TILE // side)


def tile(image: np.ndarray, box: tuple[int, int, int, int], side: int) -> np.ndarray:
    """The ``box`` of ``image`` at full resolution, padded white to ``side``, enlarged by
    :func:`zoom_factor` with nearest-neighbour sampling (no interpolation blur)."""
    x0, y0, x1, y1 = box
    out = np.full((side, side, 3), 255, np.uint8)
    out[:y1 - y0, :x1 - x0] = image[y0:y1, x0:x1]
    zoom = zoom_factor(side)
    return out if zoom == 1 else cv2.resize(out, (side * zoom, side * zoom), interpolation=cv2.INTER_NEAREST)


def contact_sheet(rows: list[tuple[str, list[np.ndarray]]], columns: tuple[str, ...]) -> np.ndarray:
    """Lay labelled groups of equal-size tiles out, :data:`_PER_LINE` groups per line, under a header."""
    label_width = 110
    size = rows[0][1][0].shape[0]
    group_width = label_width + size * len(columns)

    def group(label: str, tiles: list[np.ndarray]) -> np.ndarray:
        margin = np.full((size, label_width, 3), 255, np.uint8)
        for j, text in enumerate(label.split("\n")):
            cv2.putText(margin, text, (8, 30 + 22 * j), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
        return np.hstack([margin] + tiles)

    header = np.full((28, group_width * _PER_LINE, 3), 255, np.uint8)
    for g in range(_PER_LINE):
        for i, name in enumerate(columns):
            cv2.putText(header, name, (g * group_width + label_width + i * size + 8, 20), cv2.FONT_HERSHEY_SIMPLEX,
                        0.55, (0, 0, 0), 1, cv2.LINE_AA)
    groups = np.stack([group(label, tiles) for label, tiles in rows])
    return np.vstack([header, grid(groups, _PER_LINE, 255)])


class DebugOutputs:
    """Collects the debug outputs while :func:`render` runs: a context manager; :meth:`add` each frame.

    Parameters
    ----------
    paths : dict kind -> path
        From :func:`debug_paths`.
    fps, width, height : the result video's.
    n_frames : int
        Total output frames (to space the contact sheet's frames evenly).
    audio : the new audio (for the two videos).
    """

    def __init__(self, paths: dict[str, Path], fps: float, width: int, height: int, n_frames: int, audio) -> None:
        self.paths = paths
        self.fps = fps
        self._size = (width, height)
        self._audio = audio
        self._writers: dict[str, VideoWriter] = {}
        self._side: int | None = None  # crop side, fixed by the first frame with a paste
        if "mask_overlay" in paths:
            self._writers["mask_overlay"] = VideoWriter(paths["mask_overlay"], fps, width, height, audio=audio)
        count = min(CONTACT_SHEET_FRAMES, n_frames)
        sampled = np.linspace(0, n_frames - 1, count).round().astype(int).tolist()
        self._sheet_frames = set(sampled) if "contact_sheet" in paths else set()
        self._rows: list[tuple[str, list[np.ndarray]]] = []
        self._last_box: tuple[int, int, int, int] | None = None

    @property
    def needs_original(self) -> bool:
        return bool(self.paths)

    def add(self, index: int, original: np.ndarray, result: np.ndarray, composite: Composite) -> None:
        overlay = None
        if self._side is None and composite.roi is not None:
            self._side = crop_side(composite.roi)
        side = self._side or min(result.shape[:2])
        if composite.roi is not None:
            self._last_box = crop_box(composite.roi, result.shape[:2], side)
        box = self._last_box or crop_box((0, 0, side, side), result.shape[:2], side)
        if "side_by_side" in self.paths:
            self._side_by_side(original, result, box, side)
        if "mask_overlay" in self._writers:
            overlay = mask_overlay(result, composite)
            self._writers["mask_overlay"].write(overlay)
        if index in self._sheet_frames:
            overlay = overlay if overlay is not None else mask_overlay(result, composite)
            label = f"frame {index}\n{index / self.fps:.2f} s" + ("" if composite.roi is not None else "\nunchanged")
            self._rows.append((label, [tile(original, box, side), tile(result, box, side), tile(overlay, box, side)]))

    def _side_by_side(self, original: np.ndarray, result: np.ndarray, box: tuple[int, int, int, int],
                      side: int) -> None:
        """Background | result, and under them their mouth crops at full resolution, each crop
        enlarged by the largest whole factor that fits half the frame's width."""
        width, height = self._size
        zoom = max(1, width // side)
        if "side_by_side" not in self._writers:  # opened at the first frame: the crop size is known then
            self._writers["side_by_side"] = VideoWriter(self.paths["side_by_side"], self.fps, 2 * width,
                                                        height + side * zoom, audio=self._audio)
        crops = np.full((side * zoom, 2 * width, 3), 255, np.uint8)
        for k, image in enumerate((original, result)):
            x0, y0, x1, y1 = box
            crop = np.full((side, side, 3), 255, np.uint8)
            crop[:y1 - y0, :x1 - x0] = image[y0:y1, x0:x1]
            crop = cv2.resize(crop, (side * zoom, side * zoom), interpolation=cv2.INTER_NEAREST) if zoom > 1 else crop
            left = k * width + (width - side * zoom) // 2
            crops[:, max(left, 0):left + min(side * zoom, width)] = crop[:, :min(side * zoom, width)]
        self._writers["side_by_side"].write(np.vstack([np.hstack([original, result]), crops]))

    def __enter__(self) -> DebugOutputs:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, *rest: object) -> None:
        """Finish the videos and write the contact sheet; after an error, drop the partial videos."""
        for writer in self._writers.values():
            writer.__exit__(exc_type, *rest)
        if exc_type is None and "contact_sheet" in self.paths and self._rows:
            sheet = contact_sheet(self._rows, ("background", "result", "mask"))
            self.paths["contact_sheet"].parent.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(self.paths["contact_sheet"]), sheet)
