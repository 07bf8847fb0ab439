"""Time alignment: chosen clips stretched onto the target's phone boundaries, blended at the seams."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from support import sample_text, sample_video

from rewrite.audio import segment
from rewrite.face import Status
from rewrite.select import select
from rewrite.subject.clips import frames_around
from rewrite.face.lips import MOUTH_POINTS
from rewrite.timing import blend_weights, plan

HELD_OUT = "bbws9s"  # "bin blue with s nine soon"


@pytest.fixture(scope="module")
def target():
    return segment(sample_video(HELD_OUT), sample_text(HELD_OUT))


@pytest.fixture(scope="module")
def chosen(subject, target):
    return select(subject, target)


@pytest.mark.parametrize("fps", [25.0, 30.0, 12.5])
def test_phone_boundaries_land_within_one_frame(subject, target, chosen, fps):
    mouth = plan(subject, chosen, target, fps)
    assert len(mouth) == round(target.duration * fps)
    bounds = chosen.timeline.bounds
    clips = subject.clips
    for j in range(1, len(chosen)):
        # the centre source switches from clip j-1's centre phone to clip j's within a frame of the boundary
        c = chosen.clips[j]
        video = subject.videos[int(clips.video[c])]
        own = (mouth.sources[:, 0] >= video.offset + np.floor(clips.bounds[c, 1]))
        own &= mouth.sources[:, 0] < video.offset + max(np.ceil(clips.bounds[c, 2]), np.floor(clips.bounds[c, 1]) + 1)
        frames_in_phone = np.flatnonzero((np.arange(len(mouth)) + 0.5) / fps >= bounds[j])
        frames_in_phone = frames_in_phone[(frames_in_phone + 0.5) / fps < bounds[j + 1]]
        if len(frames_in_phone) == 0:
            continue  # a phone shorter than a frame at this rate
        first_own = frames_in_phone[own[frames_in_phone]]
        assert len(first_own), f"phone {j} shows none of its clip's centre frames"
        assert abs(first_own[0] - bounds[j] * fps) <= 1.0
        assert own[frames_in_phone].all()


def test_each_clip_is_resampled_linearly_inside_its_phone(subject, target, chosen):
    fps = 25.0
    mouth = plan(subject, chosen, target, fps, registered=None)
    clips = subject.clips
    times = (np.arange(len(mouth)) + 0.5) / fps
    bounds = chosen.timeline.bounds
    phone = np.searchsorted(bounds, times, side="right") - 1
    for n in range(len(mouth)):
        j = min(phone[n], len(chosen) - 1)
        c = chosen.clips[j]
        u = (times[n] - bounds[j]) / (bounds[j + 1] - bounds[j])
        v = int(clips.video[c])
        a, b = float(clips.bounds[c, 1]), float(clips.bounds[c, 2])
        first, second, step = frames_around(a, b, u, subject.videos[v].frames)
        offset = subject.videos[v].offset
        assert mouth.sources[n, 0] == first + offset
        centre = mouth.weights[n, :2].sum()
        assert mouth.weights[n, 1] == pytest.approx(centre * step, abs=1e-6)
        if step > 0:
            assert mouth.sources[n, 1] == second + offset == first + offset + 1
        # the interpolated source position is the linear map of the target position
        position = first + step + 0.5
        if np.floor(a) + 0.5 <= a + u * (b - a) <= max(np.floor(a), np.ceil(b) - 1) + 0.5:
            assert position == pytest.approx(a + u * (b - a), abs=1e-6)


def test_frames_around():
    # a phone over frames [10.0, 14.0): the middle of frame k is k + 0.5
    first, second, step = frames_around(10.0, 14.0, np.array([0.0, 0.125, 0.5, 1.0]), 100)
    assert list(first) == [10, 10, 11, 13] and list(second) == [11, 11, 12, 13]
    assert np.allclose(step, [0.0, 0.0, 0.5, 0.0])
    # a zero-length phone at the end of a video shows its last frame
    first, second, step = frames_around(75.0, 75.0, 0.5, 75)
    assert first == second == 74 and step == 0


def test_weights_and_lip_shape(subject, target, chosen):
    mouth = plan(subject, chosen, target, 25.0)
    assert mouth.sources.shape == mouth.weights.shape == (len(mouth), 4)
    assert np.allclose(mouth.weights.sum(axis=1), 1) and np.all(mouth.weights >= 0)
    assert np.all(mouth.weights[:, :2].sum(axis=1) >= 0.5 - 1e-6)  # the clip of the phone itself dominates
    assert mouth.weights[:, 2:].sum(axis=1).max() > 0.3  # neighbours are blended in near boundaries
    assert np.all(subject.frames.present[mouth.sources])
    expected = (mouth.weights[:, :, None] * subject.frames.lip[mouth.sources]).sum(axis=1)
    assert np.allclose(mouth.lip, expected, atol=1e-6)
    # the planned mouth opens and closes: real lip motion, not a frozen frame
    assert mouth.lip[:, 2].max() - mouth.lip[:, 2].min() > 0.03


def test_blend_weights():
    u = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    assert np.allclose(blend_weights(u), [0.5, 0.25, 0.0, 0.25, 0.5])
    assert np.allclose(blend_weights(u, crossfade=0.5), [0.5, 0.0, 0.0, 0.0, 0.5])
    with pytest.raises(ValueError):
        blend_weights(u, crossfade=0)


def test_plan_refuses_a_selection_of_another_segmentation(subject, target, chosen):
    other = subject.segmentation(0)
    with pytest.raises(ValueError, match="same segmentation"):
        plan(subject, chosen, other, 25.0)


def test_only_registered_mouths_are_blended(subject, target, chosen):
    """Two clips whose lips lie far apart are cut, not cross-faded; a clip's own two frames blend."""
    limit = 1.0  # far stricter than the default, so that this short sample has clips to cut
    loose = plan(subject, chosen, target, 30.0, registered=None)
    mouth = plan(subject, chosen, target, 30.0, registered=limit)
    assert np.allclose(mouth.weights.sum(axis=1), 1.0)
    frames = subject.frames
    lips = np.einsum("nkij,nkpj->nkpi", frames.to_reference[mouth.sources][..., :2, :2],
                     np.asarray(subject.landmarks[mouth.sources][:, :, MOUTH_POINTS], np.float64))
    lips += frames.to_reference[mouth.sources][:, :, None, :2, 2]
    w = mouth.weights[..., None, None]
    centre = (w[:, :2] * lips[:, :2]).sum(axis=1) / np.maximum(w[:, :2].sum(axis=1), 1e-12)
    near = (w[:, 2:] * lips[:, 2:]).sum(axis=1) / np.maximum(w[:, 2:].sum(axis=1), 1e-12)
    both = (mouth.weights[:, :2].sum(axis=1) > 0) & (mouth.weights[:, 2:].sum(axis=1) > 0)
    assert np.all(np.linalg.norm(centre - near, axis=-1).max(axis=-1)[both] <= limit + 1e-6)
    cut = (loose.weights[:, 2:].sum(axis=1) > 0) & ~both
    assert cut.any()  # some cross-fades did disagree, and became cuts
    assert np.array_equal(mouth.weights[~cut], loose.weights[~cut])


def test_a_clip_spanning_a_cut_shows_each_side_from_its_own_shot(subject, target, chosen):
    """A cut's first frame has no face (the tracker restarts there): it is never shown, and no
    output frame blends frames of the two shots."""
    fps = 25.0
    clips = subject.clips
    long_phone = int(np.argmax(np.diff(chosen.timeline.bounds)))
    c = chosen.clips[long_phone]
    video = subject.videos[int(clips.video[c])]
    cut = video.offset + int(np.floor((clips.bounds[c, 1] + clips.bounds[c, 2]) / 2))
    present, status = subject.frames.present.copy(), subject.frames.status.copy()
    present[cut], status[cut] = False, Status.SHOT_CUT
    edited = dataclasses.replace(subject, frames=dataclasses.replace(subject.frames, present=present, status=status))
    mouth = plan(edited, chosen, target, fps, registered=None)
    shown = np.where(mouth.weights > 0, mouth.sources, -1)
    assert not np.any(shown == cut)
    assert np.any(shown == cut - 1) and np.any(shown == cut + 1)  # both sides of the cut are shown
    before, after = (shown >= 0) & (shown < cut), shown > cut
    near = np.abs(shown - cut) < 4
    assert not np.any((before & near).any(axis=1) & (after & near).any(axis=1))
