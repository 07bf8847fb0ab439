"""Footage edited from takes: clips spanning a shot cut are usable and show each side from its own
shot; the background's transforms are not smoothed across a jump (a cut the shot detector missed)."""

from __future__ import annotations

import numpy as np

from rewrite.audio.segmentation import Interval, Segmentation
from rewrite.composite.warp import face_jumps
from rewrite.face import REFERENCE_IOD, Status
from rewrite.subject.clips import Shots, frames_around
from rewrite.subject.tables import video_clips

FPS = 25.0
CUT = 17  # first frame of the second take: the tracker gives it no landmarks


def two_takes() -> Segmentation:
    """"B IH" then a silence across the cut (0.4-1.0 s, the cut at 0.68 s), then "S OW"."""
    phones = [Interval("B", 0.0, 0.2), Interval("IH", 0.2, 0.4), Interval("sil", 0.4, 1.0),
              Interval("S", 1.0, 1.2), Interval("OW", 1.2, 1.4)]
    return Segmentation(words=[], phones=phones, duration=1.4)


def frames(faceless: tuple[int, ...] = (CUT,)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """35 frames: presence, status (SHOT_CUT at the cut) and a lip vector of the frame number plus one."""
    n = 35
    present = np.ones(n, bool)
    present[list(faceless)] = False
    status = np.where(present, Status.OK, Status.NO_FACE).astype(np.uint8)
    status[CUT] = Status.SHOT_CUT
    lip = np.repeat(np.arange(1, n + 1, dtype=np.float32)[:, None], 4, axis=1)
    lip[~present] = 0.0
    return present, status, lip


def test_clips_across_a_cut_are_usable_and_sample_their_own_side():
    present, status, lip = frames()
    clips = video_clips(two_takes(), FPS, present, status, lip, video=0, offset=0)
    assert [clips.name(c) for c in range(len(clips))] == ["sil-B-IH", "B-IH-sil", "IH-sil-S", "sil-S-OW", "S-OW-sil"]
    assert clips.usable.all()  # the three clips spanning the cut have a rendition of their own
    samples = clips.lip[..., 0]
    # no lip sample is the faceless cut frame's (0) or a blend of the two takes (frames 16 and 18: 17-19)
    assert not np.any((samples > CUT) & (samples < CUT + 2))
    assert samples.min() > 0
    silence = samples[2, 1]  # the silence clip's centre phone: frames 10-24, the first take's then the second's
    assert np.all(np.diff(silence) > 0) and silence[0] < CUT + 1 < silence[-1]


def test_a_cut_into_frames_without_a_face_stays_unusable():
    present, status, lip = frames((CUT, CUT + 1))
    clips = video_clips(two_takes(), FPS, present, status, lip, video=0, offset=0)
    assert clips.usable.tolist() == [True, False, False, False, True]


def test_shown_frames_never_blend_two_shots():
    present, status, _ = frames()
    shots = Shots.of(present, status == Status.SHOT_CUT)
    assert shots.substitute[CUT] == CUT + 1 and np.array_equal(np.delete(shots.substitute, CUT),
                                                               np.delete(np.arange(35), CUT))
    u = np.linspace(0, 1, 41)
    first, second, weight = shots.shown(*frames_around(10.0, 25.0, u, 35))
    assert not np.any(first == CUT) and not np.any(second == CUT)
    assert np.all(shots.shot[first] == shots.shot[second])
    position = first + weight * (second - first)  # the source position shown never runs backwards
    assert np.all(np.diff(position) >= 0)
    # a video boundary is a cut too: a faceless first frame of the next video is not a substitute
    two_videos = Shots.of(np.array([True, False, True]), np.array([False, True, False]), np.array([0, 0, 1]))
    assert two_videos.substitute.tolist() == [0, 1, 2] and two_videos.shot.tolist() == [0, 1, 2]


def head_motion(n: int = 120, fps: float = 25.0) -> np.ndarray:
    """``float[n, 3, 3]`` image -> reference transforms of a face 2.5x the reference size moving
    smoothly (a slow sway and nod, a little zoom and roll)."""
    t = np.arange(n) / fps
    scale = 1 / (2.5 * (1 + 0.05 * np.sin(0.7 * t)))
    angle = np.radians(3) * np.sin(0.9 * t)
    shift = np.stack([200 + 30 * np.sin(1.1 * t), 180 + 15 * np.sin(0.6 * t)], axis=1)
    out = np.zeros((n, 3, 3))
    out[:, 0, 0] = out[:, 1, 1] = scale * np.cos(angle)
    out[:, 0, 1], out[:, 1, 0] = -scale * np.sin(angle), scale * np.sin(angle)
    out[:, :2, 2] = -np.einsum("nij,nj->ni", out[:, :2, :2], shift)
    out[:, 2, 2] = 1.0
    return out


def moved(transforms: np.ndarray, frames: slice, pixels: float) -> np.ndarray:
    """``transforms`` with the face moved right by ``pixels`` image pixels in ``frames``."""
    out = transforms.copy()
    out[frames, :2, 2] -= out[frames, :2, 0] * pixels
    return out


def test_a_jump_that_stays_breaks_the_smoothing_a_glitch_or_smooth_motion_does_not():
    motion = head_motion()
    present = np.ones(len(motion), bool)
    iod = 2.5 * REFERENCE_IOD  # image pixels
    assert not face_jumps(motion, present).any()
    step = moved(motion, slice(60, None), 0.2 * iod)  # a second take, framed a little to the side
    assert np.flatnonzero(face_jumps(step, present)).tolist() == [60]
    assert not face_jumps(moved(motion, slice(60, None), 0.05 * iod), present).any()  # within head motion
    assert not face_jumps(moved(motion, slice(60, 61), 0.3 * iod), present).any()  # a one-frame glitch
    faceless = present.copy()
    faceless[59] = False  # a frame without a face already splits the runs
    assert not face_jumps(step, faceless).any()
