"""The pose term D_v over the frames a position covers (``rewrite.select.pose_distance``,
``rewrite.composite.render.selection_pose``) on the sample subject."""

from __future__ import annotations

import numpy as np
import pytest
from support import sample_text, sample_video

from rewrite.audio import segment
from rewrite.composite import plausible
from rewrite.composite.render import Background, selection_pose, subject_footage
from rewrite.select import POSE_SAMPLES, POSE_TOLERANCE, POSE_UNIT, Pose, pose_distance, select
from rewrite.subject.clips import phone_timeline
from rewrite.subject.visemes import context_distance

HELD_OUT = "bbaf2n"  # "bin blue at f two now": never in the subject
TURNED = np.r_[np.zeros(POSE_SAMPLES // 2), np.full(POSE_SAMPLES - POSE_SAMPLES // 2, 20.0)]
"""A head that turns by 20 degrees half way through a position (median: 10)."""


def test_the_pose_distance_is_the_worst_gap_over_the_positions_samples():
    frontal = np.zeros(POSE_SAMPLES)
    assert pose_distance(frontal[None], TURNED)[0] == pytest.approx((20 - POSE_TOLERANCE) / POSE_UNIT)
    # a clip at the median turn all along is off by 10 degrees at every sample: one median would see no gap
    assert pose_distance(np.full((1, POSE_SAMPLES), 10.0), TURNED)[0] == pytest.approx((10 - POSE_TOLERANCE) / POSE_UNIT)
    assert pose_distance(TURNED[None], TURNED)[0] == 0.0
    # within the tolerance costs nothing; samples where the background shows no face do not count
    assert pose_distance(np.full((1, POSE_SAMPLES), POSE_TOLERANCE), frontal)[0] == 0.0
    faceless = np.where(TURNED > 0, np.nan, TURNED)
    assert pose_distance(np.full((1, POSE_SAMPLES), 20.0), faceless)[0] == pytest.approx((20 - POSE_TOLERANCE) / POSE_UNIT)
    assert pose_distance(TURNED[None], faceless)[0] == 0.0
    assert pose_distance(TURNED[None], np.full(POSE_SAMPLES, np.nan))[0] == 0.0
    # one row per position: each clip against its own position
    rows = pose_distance(np.stack([frontal, TURNED]), np.stack([TURNED, TURNED]))
    assert rows.shape == (2,) and rows[1] == 0.0 and rows[0] > 0


@pytest.fixture(scope="module")
def held_out():
    return segment(sample_video(HELD_OUT), sample_text(HELD_OUT))


def test_a_position_whose_head_turns_is_served_by_a_clip_that_turns_with_it(subject, held_out):
    plain = select(subject, held_out)
    timeline = phone_timeline(held_out)
    t = int(np.argmax(np.diff(timeline.bounds)))  # the longest position
    table = subject.clips
    d_p = np.where(table.usable, context_distance(table.phones, plain.contexts[t]), np.inf)
    d_p[plain.clips[t]] = np.inf
    follows, at_median = np.argsort(d_p, kind="stable")[:2]  # the best-fitting other renditions
    target = np.zeros((len(plain), POSE_SAMPLES))
    target[t] = TURNED
    clip_yaw = np.zeros((len(table), POSE_SAMPLES))
    clip_yaw[follows] = TURNED
    clip_yaw[at_median] = np.median(TURNED)
    chosen = select(subject, held_out, pose=Pose(target, clip_yaw), delta=4.0)
    assert chosen.clips[t] == follows and chosen.d_v[t] == 0.0
    assert np.all(chosen.d_v == 0.0) and chosen.d_v.shape == (len(plain),)


def test_selection_pose_samples_the_frames_shown_own_footage_at_its_own_timing(subject):
    video = 2  # lbaq5s, dubbed with its own phones onto its own footage
    fps = float(subject.video_fps[video])
    footage = subject_footage(subject, [subject.track(v) for v in range(len(subject.videos))])[video]
    shown = Background(footage, np.arange(subject.video_frames[video]))
    timeline = phone_timeline(subject.segmentation(video))
    pose = selection_pose(subject, shown, timeline.bounds, fps)
    assert pose.target_yaw.shape == (len(timeline), POSE_SAMPLES)
    assert pose.clip_yaw.shape == (len(subject.clips), POSE_SAMPLES)
    own = np.flatnonzero(subject.clips.video == video)
    assert len(own) == len(timeline)
    # each clip's samples are the very frames of the background at the same times
    np.testing.assert_allclose(pose.clip_yaw[own], pose.target_yaw, atol=1e-4)
    track = footage.track
    longest = int(np.argmax(np.diff(timeline.bounds)))
    times = timeline.bounds[longest] + (np.arange(POSE_SAMPLES) + 0.5) / POSE_SAMPLES * np.diff(timeline.bounds)[longest]
    frames = np.floor(times * fps).astype(int)
    np.testing.assert_allclose(pose.target_yaw[longest], plausible.yaw(track.landmarks[frames]), atol=1e-4)
    assert len(np.unique(frames)) > 1  # a long position is seen at several frames, not one
