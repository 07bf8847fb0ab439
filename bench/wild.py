"""A small seeded corpus of "in-the-wild-like" talking-head clips made from real GRID footage.

Real interview footage is not in the shared material, so these clips are made from it: several
GRID sentences of speaker s1 joined into one clip (real speech, real mouths, the small jumps between
sentences act as the soft cuts of edited footage), then, frame by frame,

- **head motion**: a smooth similarity transform over time (rotation of a few degrees, translation,
  zoom), a sum of two slow sinusoids per parameter with seeded phases;
- **framing and resolution**: a square crop around the face resampled to ``size`` (224x224: a
  low-resolution interview; 512x512: a close crop, upsampled from the 360x288 source, so it is
  soft the way zoomed web video is);
- **frame rate**: the 25 fps source is shown at ``fps`` (22-30) by nearest frame in time;
- **turning heads**: a *pseudo-yaw*: a horizontal remap of the head region that moves its centre
  line (nose, lips) sideways while the face outline stays put, compressing one cheek and
  stretching the other, ramped in and out over ``turn_ramp`` frames. The face mesh reads it as a
  turned head (the nose moves towards one eye corner: ``rewrite.face.track.yaw_degrees``), which
  is what the compositor must notice.

What it can show: whether compositing follows head motion frame by frame, copes with low
resolution and other frame rates, never pastes a frontal mouth into a frame the mesh reports as
turned, and how a dub of the clip's own audio onto itself compares with the real frames (the
identity test: the real frames are the ground truth).

What it cannot show: a real 3-D turn (the pseudo-yaw has no occlusion of the far cheek, no
parallax of the nose against the cheek, no change of the jaw silhouette; a real three-quarter
view hides part of the mouth), other speakers, lighting changes, real HD detail (the 512 crops
carry no more detail than the 360x288 source), compression artefacts of web video.

    .venv/bin/python -m bench.wild OUT_DIR      # writes the corpus: <name>.mp4 + <name>.txt
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from bench.grid_split import GRID_DIR, held_out_ids, manifest_transcripts
from rewrite.media import VideoReader, VideoWriter, load_audio

SOURCE_FPS = 25.0
AUDIO_RATE = 16000
# Where the GRID s1 face sits in the 360x288 frame (centre of the lower face and its width in
# pixels, measured with the face mesh on the first frames of the corpus).
FACE_CENTRE = (178.0, 135.0)
FACE_WIDTH = 110.0


@dataclass(frozen=True)
class Spec:
    """One corpus clip.

    ``crop`` is the side of the square source crop in face widths; ``motion`` scales the head
    motion (1: up to ~6 degrees of rotation, ~8 % of the crop in translation, ~10 % zoom);
    ``turns`` are the start times (s) of pseudo-yaw turns, ``turn_strength`` the shift of the face's
    centre line in face widths at the peak (0.5: the mesh reports ~30 degrees), held for
    ``turn_hold`` frames between ramps of ``turn_ramp`` frames.
    """

    name: str
    clips: tuple[str, ...]
    size: int
    fps: float
    crop: float = 2.4
    motion: float = 1.0
    turns: tuple[float, ...] = ()
    turn_strength: float = 0.5
    turn_ramp: int = 10
    turn_hold: int = 8
    seed: int = 0


def corpus(seed: int = 0, sentences: int = 4) -> list[Spec]:
    """The corpus: five clips of ``sentences`` held-out GRID sentences each (no clip is reused)."""
    ids = held_out_ids(GRID_DIR)
    rng = np.random.default_rng(seed)
    picked = [str(i) for i in rng.choice(ids, 5 * sentences, replace=False)]
    groups = [tuple(picked[k * sentences:(k + 1) * sentences]) for k in range(5)]
    return [
        Spec("interview224_turn", groups[0], 224, 30.0, crop=3.0, motion=0.7, turns=(4.0,), seed=seed + 1),
        Spec("closeup512_motion", groups[1], 512, 25.0, crop=2.0, motion=1.0, seed=seed + 2),
        Spec("closeup512_turn22", groups[2], 512, 22.0, crop=2.2, motion=0.8, turns=(2.5, 8.0), turn_strength=0.35,
             seed=seed + 3),
        Spec("lowres224_motion24", groups[3], 224, 24.0, crop=2.6, motion=1.3, seed=seed + 4),
        Spec("steady512_30", groups[4], 512, 30.0, crop=2.4, motion=0.3, turns=(6.0,), turn_strength=0.25,
             seed=seed + 5),
    ]


def transcript(clips: tuple[str, ...]) -> str:
    """The joined GRID transcripts of ``clips`` (from the corpus manifest)."""
    text = manifest_transcripts(GRID_DIR)
    return " ".join(text[c] for c in clips)


def motion_path(n: int, fps: float, scale: float, seed: int) -> np.ndarray:
    """``float[n, 4]`` per frame: rotation (degrees), x and y shift (crop fractions), log zoom.

    Each is a sum of two sinusoids (periods 2.5-7 s) with seeded phases: smooth, never frozen.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fps
    amplitude = np.array([6.0, 0.08, 0.06, 0.1]) * scale
    out = np.zeros((n, 4))
    for k in range(4):
        periods = rng.uniform(2.5, 7.0, 2)
        phases = rng.uniform(0, 2 * math.pi, 2)
        out[:, k] = amplitude[k] * (0.6 * np.sin(2 * math.pi * t / periods[0] + phases[0])
                                    + 0.4 * np.sin(2 * math.pi * t / periods[1] + phases[1]))
    return out


def turn_profile(n: int, fps: float, spec: Spec) -> np.ndarray:
    """``float[n]`` in [-1, 1]: the pseudo-yaw per frame (smoothstep ramps, alternating sides)."""
    out = np.zeros(n)
    frames = np.arange(n)
    for k, start in enumerate(spec.turns):
        s = int(round(start * fps))
        up = np.clip((frames - s) / spec.turn_ramp, 0, 1)
        down = np.clip((s + spec.turn_ramp + spec.turn_hold + spec.turn_ramp - frames) / spec.turn_ramp, 0, 1)
        ramp = np.minimum(up, down)
        out += (1 if k % 2 == 0 else -1) * ramp * ramp * (3 - 2 * ramp)
    return out


def crop_matrix(spec: Spec, params: np.ndarray) -> np.ndarray:
    """Source pixels -> output pixels for one frame's motion ``params``."""
    rotation, dx, dy, log_zoom = params
    side = spec.crop * FACE_WIDTH
    scale = spec.size / side * math.exp(log_zoom)
    matrix = cv2.getRotationMatrix2D(FACE_CENTRE, rotation, scale)
    matrix[:, 2] += np.array([spec.size / 2, spec.size / 2]) - np.array(FACE_CENTRE)
    matrix[:, 2] += np.array([dx, dy]) * spec.size
    return np.vstack([matrix, [0, 0, 1]])


def pseudo_yaw(image: np.ndarray, centre: tuple[float, float], face_width: float, amount: float) -> np.ndarray:
    """Move the face's vertical centre line sideways by ``amount`` face widths (a fake head turn).

    Backward map ``x_src = x - d(x, y)`` with ``d = amount * W * cos^2`` bump of half-width ``1.0
    W`` around the centre line and a vertical fall-off beyond the head: the nose and lips move
    most, the face outline stays, so one cheek is compressed and the other stretched.
    """
    if abs(amount) < 1e-4:
        return image
    h, w = image.shape[:2]
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    half = 1.0 * face_width
    u = np.clip((xs - centre[0]) / half, -1, 1)
    v = np.clip((ys - centre[1]) / (1.3 * face_width), -1, 1)
    bump = np.cos(u * math.pi / 2) ** 2 * np.cos(v * math.pi / 2) ** 2
    shift = (amount * face_width * bump).astype(np.float32)
    return cv2.remap(image, xs - shift, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def source_frames(clips: tuple[str, ...]) -> tuple[list[np.ndarray], np.ndarray]:
    """The joined clips' frames (25 fps) and their joined 16 kHz audio."""
    frames: list[np.ndarray] = []
    audio = []
    for clip in clips:
        path = GRID_DIR / "video" / f"{clip}.mp4"
        with VideoReader(path) as reader:
            frames.extend(f.copy() for f in reader)
        audio.append(load_audio(path, sr=AUDIO_RATE))
    return frames, np.concatenate(audio).astype(np.float32)


def make_clip(spec: Spec, out_dir: Path) -> Path:
    """Write ``<out_dir>/<name>.mp4`` (with the joined audio) and ``<name>.txt`` (its transcript)."""
    frames, audio = source_frames(spec.clips)
    duration = len(audio) / AUDIO_RATE
    n = int(round(duration * spec.fps))
    params = motion_path(n, spec.fps, spec.motion, spec.seed)
    turn = turn_profile(n, spec.fps, spec)
    out = out_dir / f"{spec.name}.mp4"
    with VideoWriter(out, spec.fps, spec.size, spec.size, audio=(audio, AUDIO_RATE)) as writer:
        for i in range(n):
            source = frames[min(int(i / spec.fps * SOURCE_FPS), len(frames) - 1)]
            matrix = crop_matrix(spec, params[i])
            frame = cv2.warpAffine(source, matrix[:2], (spec.size, spec.size), flags=cv2.INTER_CUBIC,
                                   borderMode=cv2.BORDER_REPLICATE)
            centre = matrix[:2] @ np.array([*FACE_CENTRE, 1.0])
            width = FACE_WIDTH * float(np.sqrt(abs(np.linalg.det(matrix[:2, :2]))))
            writer.write(pseudo_yaw(frame, (float(centre[0]), float(centre[1])), width,
                                    spec.turn_strength * turn[i]))
    (out_dir / f"{spec.name}.txt").write_text(transcript(spec.clips) + "\n", encoding="utf-8")
    return out


def build_corpus(out_dir: Path, seed: int = 0) -> list[tuple[Spec, Path]]:
    """Make every clip of :func:`corpus` in ``out_dir`` (kept when already there)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    made = []
    for spec in corpus(seed):
        path = out_dir / f"{spec.name}.mp4"
        if not path.exists():
            make_clip(spec, out_dir)
        made.append((spec, path))
    return made


def main() -> int:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    for spec, path in build_corpus(args.out, args.seed):
        print(f"{path}  {spec.size}x{spec.size} {spec.fps:g} fps  turns at {list(spec.turns)} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
