"""Pictures of a face track for people to check it: an overlay video and a contact sheet.

Each panel shows the frame with the landmarks (mouth points in yellow, the points M is fitted to
in red, the mouth box mapped back into the frame in white), the pose-normalised mouth image, and
the four lip-shape curves over the whole clip with a cursor at the current frame. Frames without
a usable face show their status instead.
"""

from __future__ import annotations

from collections.abc import Sequence
from contextlib import ExitStack
from pathlib import Path

import cv2
import numpy as np

from rewrite.face import reference
from rewrite.face.lips import LIP_NAMES, MOUTH_POINTS
from rewrite.face.facetrack import FaceTrack, Status
from rewrite.media import VideoReader, VideoWriter, probe
from rewrite.progress import ProgressFn, report

PANEL_HEIGHT = 360
"""Height of a preview panel; the frame is scaled to it."""
SIDE_WIDTH = 2 * reference.MOUTH_SIZE[0]
_CURVE_COLOURS = ((80, 200, 255), (120, 255, 120), (255, 160, 80), (230, 230, 230))  # BGR


def draw_landmarks(frame: np.ndarray, track: FaceTrack, index: int, scale: float) -> np.ndarray:
    """The frame scaled by ``scale`` with the frame's landmarks, stable points and mouth box drawn."""
    image = cv2.resize(frame, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
    if not track.present[index]:
        cv2.putText(image, Status(int(track.status[index])).name.replace("_", " ").lower(), (10, 30),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.8, (0, 0, 255), 2, cv2.LINE_AA)
        return image
    points = track.landmarks[index].astype(np.float64) * scale
    mouth = np.zeros(len(points), bool)
    mouth[MOUTH_POINTS] = True
    stable = np.zeros(len(points), bool)
    stable[reference.STABLE_POINTS] = True
    for (x, y), is_mouth, is_stable in zip(points, mouth, stable):
        colour = (0, 230, 255) if is_mouth else (0, 0, 255) if is_stable else (90, 200, 90)
        cv2.circle(image, (int(round(x)), int(round(y))), 2 if is_mouth or is_stable else 1, colour, -1, cv2.LINE_AA)
    x0, y0, x1, y1 = reference.MOUTH_BOX
    box = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], np.float64)
    back = reference.apply(np.linalg.inv(track.to_reference[index].astype(np.float64)), box) * scale
    cv2.polylines(image, [np.round(back).astype(np.int32)], True, (255, 255, 255), 1, cv2.LINE_AA)
    return image


def lip_curves(track: FaceTrack, index: int, width: int, height: int) -> np.ndarray:
    """Four stacked strips, one per lip measure, each scaled to its own range, cursor at ``index``."""
    image = np.full((height, width, 3), 24, np.uint8)
    strip = height // 4
    n = len(track)
    xs = np.linspace(4, width - 5, max(n, 2))[:n]
    for k, (name, colour) in enumerate(zip(LIP_NAMES, _CURVE_COLOURS)):
        top = k * strip
        values = track.lip[:, k].astype(np.float64)
        valid = track.present
        lo, hi = (values[valid].min(), values[valid].max()) if valid.any() else (0.0, 1.0)
        span = max(hi - lo, 1e-3)
        ys = top + strip - 4 - (values - lo) / span * (strip - 16)
        for a, b in zip(range(n - 1), range(1, n)):
            if valid[a] and valid[b]:
                cv2.line(image, (int(xs[a]), int(ys[a])), (int(xs[b]), int(ys[b])), colour, 1, cv2.LINE_AA)
        label = f"{name} {values[index]:.3f}" if valid[index] else name
        cv2.putText(image, label, (6, top + 11), cv2.FONT_HERSHEY_SIMPLEX, 0.38, colour, 1, cv2.LINE_AA)
    cv2.line(image, (int(xs[index]), 0), (int(xs[index]), height - 1), (0, 0, 255), 1)
    return image


def panel(frame: np.ndarray, track: FaceTrack, index: int, mouth: np.ndarray | None = None) -> np.ndarray:
    """One preview panel: annotated frame | (normalised mouth over lip curves)."""
    scale = PANEL_HEIGHT / frame.shape[0]
    left = draw_landmarks(frame, track, index, scale)
    mouth_height = 2 * reference.MOUTH_SIZE[1]
    if mouth is None:
        mouth = (reference.mouth_image(frame, track.to_reference[index].astype(np.float64))
                 if track.present[index] else np.zeros((reference.MOUTH_SIZE[1], reference.MOUTH_SIZE[0], 3), np.uint8))
    big_mouth = cv2.resize(mouth, (SIDE_WIDTH, mouth_height), interpolation=cv2.INTER_LINEAR)
    side = np.vstack([big_mouth, lip_curves(track, index, SIDE_WIDTH, PANEL_HEIGHT - mouth_height)])
    return np.hstack([left, side])


def render_preview(video: str | Path, track: FaceTrack, out_path: str | Path, *,
                   progress: ProgressFn | None = None) -> Path:
    """Write the overlay video (with the footage's sound, if any) of ``track`` over ``video``."""
    audio = video if probe(video).audio else None
    writer = None
    # the writer joins the stack on the first frame: an error later drops its partial file
    with VideoReader(video) as reader, ExitStack() as stack:
        for index, frame in enumerate(reader):
            if index >= len(track):
                break
            image = panel(frame, track, index)
            if writer is None:
                writer = stack.enter_context(VideoWriter(out_path, track.fps, image.shape[1], image.shape[0],
                                                         audio=audio))
            writer.write(image)
            if index % 25 == 0:
                report(progress, "preview", index / len(track))
    return Path(out_path)


def grid(images: np.ndarray, per_line: int, fill: int) -> np.ndarray:
    """``uint8[K, H, W, 3]`` images laid out ``per_line`` to a line, row by row; the last line's
    empty places are ``fill`` (``skimage.util.montage``, imported only when a sheet is made)."""
    from skimage.util import montage

    lines = -(-len(images) // per_line)
    return montage(images, fill=(fill,) * images.shape[-1], grid_shape=(lines, per_line), channel_axis=-1)


def contact_sheet(video: str | Path, track: FaceTrack, out_png: str | Path, *,
                  frames: Sequence[int] | None = None, count: int = 6, scale: float = 1.0) -> Path:
    """A PNG of panels (two per row) of ``track`` over ``video``: the given ``frames``, or
    ``count`` evenly spaced ones; ``scale`` resizes the sheet (to keep files small)."""
    if frames is None:
        frames = np.linspace(0, len(track) - 1, count).round().astype(int).tolist()
    wanted = sorted(set(int(i) for i in frames if 0 <= i < len(track)))
    if not wanted:
        raise ValueError(f"no frame of {list(frames)} is in the track ({len(track)} frames)")
    panels = []
    with VideoReader(video) as reader:
        for index, frame in enumerate(reader):
            if index in wanted:
                image = panel(frame, track, index)
                cv2.putText(image, f"frame {index}", (10, PANEL_HEIGHT - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.6,
                            (255, 255, 255), 1, cv2.LINE_AA)
                panels.append(image)
            if index >= wanted[-1]:
                break
    sheet = grid(np.stack(panels), 2, 0)
    if scale != 1.0:
        sheet = cv2.resize(sheet, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    cv2.imwrite(str(out_png), sheet, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    return Path(out_png)
