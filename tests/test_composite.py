"""rewrite.composite pieces on real sample frames: background schedule, mask, warp, light, one frame.

The frames and face tracks are real (bundled GRID clips through :func:`rewrite.face.track_video`);
mouths are taken from other moments or other clips of the same speaker, as the renderer does.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from rewrite.composite import background as bg
from rewrite.composite import color, mask, warp
from rewrite.composite import plausible
from rewrite.composite.blend import Composite, MouthPixels, composite_frame, landmarks_in_mouth, mouth_to_image
from rewrite.composite.debug import crop_box, tile, zoom_factor
from rewrite.face import track_video
from rewrite.face.lips import MOUTH_POINTS
from rewrite.face.reference import MOUTH_SIZE, mouth_image
from rewrite.media import VideoReader
from rewrite.resources import sample_dir

VIDEO = sample_dir() / "grid_s1" / "video"
SHAPE = (MOUTH_SIZE[1], MOUTH_SIZE[0])


@pytest.fixture(scope="module")
def clip():
    """Frames and face tracks of bundled clips: two sentences of one session, one of another session."""
    out = {}
    for name in ("bbaf2n", "lgaz8p", "lbiq3a"):   # lbiq3a: another recording session (other light, shirt)
        with VideoReader(VIDEO / f"{name}.mp4") as reader:
            frames = np.stack(list(reader))
        out[name] = (frames, track_video(VIDEO / f"{name}.mp4"))
    return out


def _mouth(frames, track, i):
    return mouth_image(frames[i], track.to_reference[i]), landmarks_in_mouth(track.to_reference[i], track.landmarks[i])


# --- background schedule ------------------------------------------------------------------------

def test_pingpong_is_continuous_and_covers_any_length():
    offsets = bg.pingpong(200, 75)
    assert offsets.min() == 0 and offsets.max() == 74
    assert np.all(np.abs(np.diff(offsets)) == 1)          # never jumps, never freezes
    assert list(offsets[73:77]) == [73, 74, 73, 72]      # turns around at the end
    assert np.array_equal(bg.pingpong(50, 75), np.arange(50))
    assert np.all(bg.pingpong(10, 1) == 0)


def test_pingpong_keeps_real_speed_at_another_rate():
    # 30 fps background under a 25 fps output: 1.2 background frames per output frame
    offsets = bg.pingpong(100, 300, step=30 / 25)
    assert np.allclose(offsets, np.rint(np.arange(100) * 1.2), atol=0)


def test_runs_split_at_missing_faces_and_cuts():
    present = np.array([1, 1, 1, 0, 1, 1, 1, 1, 1, 0], bool)
    cuts = np.zeros(10, bool)
    cuts[6] = True
    assert bg.usable_runs(present, cuts) == [(0, 3), (4, 6), (6, 9)]


def test_cut_detected_where_the_footage_jumps_to_a_closer_shot(clip):
    frames, track = clip["bbaf2n"]
    centre, size = bg.face_centre_and_size(track.to_reference, (128, 188))
    # the real clip has no cut
    assert not bg.detect_cuts(track.present, centre, size, 176).any()
    # a "closer shot" from frame 40 on: the face is 1.4x larger and shifted
    zoom = np.array([[1.4, 0, -60], [0, 1.4, -40], [0, 0, 1]])
    to_reference = track.to_reference.astype(np.float64).copy()
    to_reference[40:] = to_reference[40:] @ np.linalg.inv(zoom)
    centre, size = bg.face_centre_and_size(to_reference, (128, 188))
    cuts = bg.detect_cuts(track.present, centre, size, 176)
    assert list(np.flatnonzero(cuts)) == [40]


def test_blinks_counted_from_real_eyes(clip):
    _, track = clip["bbaf2n"]
    openness = bg.eye_openness(track.landmarks[track.present])
    assert 0.1 < float(np.median(openness)) < 0.6
    closed = openness.copy()
    closed[30:33] *= 0.3
    assert bg.count_blinks(closed) == bg.count_blinks(openness) + 1


def test_stretch_prefers_a_quiet_mouth_and_blinks():
    n = 50
    speed = np.full(n - 1, 0.15)
    open_eyes = np.full(n, 0.3)
    blinking = open_eyes.copy()
    blinking[20:22] = 0.05
    quiet, talking = np.zeros(n), 0.2 * np.sin(np.arange(n))
    base = bg.score_stretch(speed, open_eyes, quiet, 25, n)
    assert bg.score_stretch(speed, blinking, quiet, 25, n) > base
    assert bg.score_stretch(speed, open_eyes, talking, 25, n) < base
    assert bg.score_stretch(np.zeros(n - 1), open_eyes, quiet, 25, n) < base       # frozen head
    assert bg.score_stretch(speed[:20], open_eyes[:21], quiet[:21], 25, n) < base  # more ping-pong


# --- mask ----------------------------------------------------------------------------------------

def test_mask_covers_mouth_chin_and_jaw_and_fades_to_zero(clip):
    frames, track = clip["bbaf2n"]
    _, landmarks = _mouth(frames, track, 10)
    alpha = mask.mouth_mask(SHAPE, landmarks, landmarks)
    assert alpha.dtype == np.float32 and alpha.min() == 0.0 and alpha.max() == 1.0
    for index in (13, 14, 61, 291, 17):   # lips and corners: fully the new mouth
        x, y = np.round(landmarks[index]).astype(int)
        assert alpha[y, x] == 1.0
    x, y = np.round(landmarks[mask.CHIN]).astype(int)
    assert alpha[y, x] == 1.0                           # the chin is fully inside (its edge too)
    x, y = np.round(landmarks[mask.SUBNASALE]).astype(int)
    assert alpha[max(y - 3, 0), x] == 0.0               # the nose is not
    assert np.all(alpha[0] == 0) and np.all(alpha[:, 0] == 0) and np.all(alpha[:, -1] == 0)
    # soft edge: no jump larger than a feather step between neighbours
    assert np.abs(np.diff(alpha, axis=1)).max() < 0.35


def test_mask_covers_a_wider_background_jaw(clip):
    frames, track = clip["bbaf2n"]
    _, landmarks = _mouth(frames, track, 10)
    jaw = list(mask.JAW_LINE)
    centre_x = landmarks[mask.CHIN, 0]
    wider = landmarks.copy()
    wider[jaw, 0] += np.sign(landmarks[jaw, 0] - centre_x) * 6.0   # the background's jaw 6 px further out
    alone = mask.mouth_mask(SHAPE, landmarks, None)
    union = mask.mouth_mask(SHAPE, landmarks, wider)
    assert union.sum() > alone.sum()
    side = landmarks[jaw[4]] + np.array([np.sign(landmarks[jaw[4], 0] - centre_x) * 3.0, 0])
    x, y = np.round(side).astype(int)
    assert alone[y, x] == 0.0 and union[y, x] > 0.0     # beyond the mouth's jaw, inside the background's


def test_jaw_follows_background_at_the_ears_and_mouth_at_the_chin():
    w = mask.jaw_follow_weights()
    assert w[0] == w[-1] == 1.0 and w[len(w) // 2] == 0.0
    assert np.all(np.diff(w[: len(w) // 2 + 1]) <= 0)


# --- warp ------------------------------------------------------------------------------------------

def test_jaw_warp_moves_jaw_points_to_target_and_keeps_lips(clip):
    frames, track = clip["bbaf2n"]
    _, landmarks = _mouth(frames, track, 10)
    grid = np.dstack(np.mgrid[0:SHAPE[0], 0:SHAPE[1]][::-1]).astype(np.float32)  # (x, y) of every pixel
    jaw = list(mask.JAW_LINE)
    target = landmarks[jaw] + np.array([3.0, 2.0], np.float32) * mask.jaw_follow_weights()[:, None]
    field = warp.jaw_field(SHAPE, landmarks, target, mask.JAW_LINE, mask.MOUTH_ANCHORS, mask.jaw_width(landmarks))
    warped = warp.displaced(grid, field)  # where each output pixel samples the mouth
    for source, goal in zip(landmarks[jaw], target):
        x, y = np.round(goal).astype(int)
        if 0 <= x < SHAPE[1] and 0 <= y < SHAPE[0]:
            assert np.allclose(warped[y, x, :2], source + (np.round(goal) - goal), atol=0.6)
    for index in mask.MOUTH_ANCHORS:
        x, y = np.round(landmarks[index]).astype(int)
        assert np.allclose(warped[y, x, :2], (x, y), atol=0.3)


def test_smoothing_reduces_jitter_but_not_across_a_missing_face():
    rng = np.random.default_rng(0)
    n = 60
    base = np.tile(np.eye(3), (n, 1, 1))
    base[:, 0, 2] = np.linspace(0, 10, n)           # a steady pan
    noisy = base.copy()
    noisy[:, :2, 2] += rng.normal(0, 0.5, (n, 2))
    present = np.ones(n, bool)
    present[30] = False
    smooth = warp.smooth_transforms(noisy, present, 1.5)
    assert np.abs(smooth - base)[present].mean() < 0.6 * np.abs(noisy - base)[present].mean()
    assert np.array_equal(smooth[30], noisy[30])


def test_roi_is_the_mouth_footprint_and_none_outside_the_frame():
    width, height = MOUTH_SIZE
    assert warp.region_of_interest(np.eye(3), MOUTH_SIZE, (288, 360)) == (0, 0, width + 2, height + 2)
    assert warp.region_of_interest(np.eye(3), MOUTH_SIZE, (50, 50)) == (0, 0, 50, 50)
    far = np.array([[1, 0, 5000], [0, 1, 5000], [0, 0, 1]], float)
    assert warp.region_of_interest(far, MOUTH_SIZE, (288, 360)) is None


# --- illumination ------------------------------------------------------------------------------------

def test_gain_field_undoes_a_lighting_change(clip):
    frames, track = clip["bbaf2n"]
    image, landmarks = _mouth(frames, track, 10)
    alpha = mask.mouth_mask(SHAPE, landmarks, landmarks)
    darker = np.clip(image * np.array([0.8, 0.85, 0.9]), 0, 255).astype(np.uint8)
    gain = color.gain_field(darker, image, alpha)
    corrected = color.apply_gain(darker, gain)
    ring = color.ring_weight(alpha) > 0.5
    before = np.abs(darker.astype(float) - image)[ring].mean()
    after = np.abs(corrected - image)[ring].mean()
    assert after < 0.25 * before
    same = color.gain_field(image, image, alpha)
    assert np.allclose(same, 1.0, atol=0.02)


def test_gain_field_matches_a_mouth_recorded_in_other_light(clip):
    # lbiq3a was recorded in another session: its face is much warmer (blue at ~0.55 of bbaf2n's),
    # the kind of difference a subject built from several takes has between its clips
    frames, track = clip["bbaf2n"]
    other_frames, other = clip["lbiq3a"]
    mouth, mouth_landmarks = _mouth(other_frames, other, 20)
    target = 10
    background = mouth_image(frames[target], track.to_reference[target])
    alpha = mask.mouth_mask(SHAPE, mouth_landmarks, landmarks_in_mouth(track.to_reference[target],
                                                                       track.landmarks[target]))
    ring = color.ring_weight(alpha) > 0.5
    before = mouth[ring].astype(float).mean(axis=0) - background[ring].mean(axis=0)
    assert np.abs(before).max() > 25                       # a visible tint, mostly in blue
    corrected = color.apply_gain(mouth, color.gain_field(mouth, background, alpha))
    after = corrected[ring].mean(axis=0) - background[ring].mean(axis=0)
    assert np.abs(after).max() < 0.15 * np.abs(before).max()


def test_gain_smoother_smooths_small_changes_and_follows_a_change_of_light():
    smoother = color.GainSmoother(0.5)
    ones = np.ones((4, 4, 3), np.float32)
    assert np.allclose(smoother(ones), 1.0)
    assert np.allclose(smoother(ones * 1.04), 1.02)       # estimate noise: smoothed
    for _ in range(30):
        out = smoother(ones * 1.04)
    assert np.allclose(out, 1.04, atol=1e-4)
    other_light = ones * np.array([1.8, 1.0, 0.95], np.float32)
    assert np.allclose(smoother(other_light), other_light)  # a clip from other light: no tinted lag
    smoother.reset()
    assert np.allclose(smoother(ones), 1.0)


@pytest.mark.parametrize("rows", [7, 8])  # an odd and an even number of pixels
def test_the_smoothers_channel_medians_are_numpys(rows):
    field = np.random.default_rng(rows).uniform(0.5, 2.0, (rows, 5, 3)).astype(np.float32)
    assert np.array_equal(color._channel_medians(field), np.median(field.reshape(-1, 3), axis=0))


# --- one frame -----------------------------------------------------------------------------------------

def _seam_energy(result: np.ndarray, composite: Composite) -> float:
    """Mean squared luminance gradient across the mask's half-way contour."""
    x0, y0, x1, y1 = composite.roi
    gray = cv2.cvtColor(result[y0:y1, x0:x1], cv2.COLOR_BGR2GRAY).astype(np.float32)
    gx, gy = cv2.Sobel(gray, cv2.CV_32F, 1, 0), cv2.Sobel(gray, cv2.CV_32F, 0, 1)
    edge = (composite.alpha > 0.5).astype(np.uint8)
    band = cv2.dilate(edge, np.ones((3, 3))) != cv2.erode(edge, np.ones((3, 3)))
    return float(np.mean(gx[band] ** 2 + gy[band] ** 2))


def test_composite_hides_the_seam_where_a_naive_paste_shows_it(clip):
    frames, track = clip["bbaf2n"]
    other_frames, other = clip["lgaz8p"]
    _, mouth_landmarks = _mouth(other_frames, other, 40)               # another sentence, mouth open
    darker = np.clip(other_frames[40] * 0.85, 0, 255).astype(np.uint8)  # and other light
    mouth = [MouthPixels(darker, mouth_to_image(other.to_reference[40]), 1.0)]  # the whole frame as its crop
    target = 5
    bg_landmarks = landmarks_in_mouth(track.to_reference[target], track.landmarks[target])
    results = {}
    for name, options in {"ours": {}, "naive": {"match_light": False, "feathered": False}}.items():
        frame = frames[target].copy()
        composite = composite_frame(frame, track.to_reference[target], bg_landmarks, mouth, mouth_landmarks, None,
                                    **options)
        results[name] = (frame, composite)
    ours, naive = results["ours"], results["naive"]
    untouched = _seam_energy(frames[target], ours[1])
    assert _seam_energy(*ours) < 2.0 * untouched
    assert _seam_energy(*naive) > 2.0 * _seam_energy(*ours)
    # outside the region of interest nothing changed
    x0, y0, x1, y1 = ours[1].roi
    outside = np.ones(frames[target].shape[:2], bool)
    outside[y0:y1, x0:x1] = False
    assert np.array_equal(ours[0][outside], frames[target][outside])
    # inside, the new (open) mouth shows: the lips region differs from the background's
    lx, ly = np.round(track.landmarks[target][13]).astype(int)
    lips = (slice(ly - 2, ly + 3), slice(lx - 4, lx + 5))
    assert np.abs(ours[0][lips].astype(int) - frames[target][lips]).mean() > 5


def test_debug_crops_are_full_resolution_pixel_blocks():
    """Debug crops are never resampled: a small crop is enlarged by a whole factor, pixel by pixel."""
    image = np.random.default_rng(0).integers(0, 256, (90, 120, 3), dtype=np.uint8)
    box = crop_box((40, 30, 80, 70), image.shape[:2], 44)
    zoom = zoom_factor(44)
    shown = tile(image, box, 44)
    assert zoom == 4 and shown.shape == (176, 176, 3)
    x0, y0, x1, y1 = box
    assert np.array_equal(shown[::zoom, ::zoom][:y1 - y0, :x1 - x0], image[y0:y1, x0:x1])
    assert np.array_equal(shown[1::zoom, 3::zoom][:y1 - y0, :x1 - x0], image[y0:y1, x0:x1])
    big = tile(np.zeros((600, 600, 3), np.uint8), (0, 0, 300, 300), 300)
    assert big.shape == (300, 300, 3)  # a large crop is shown 1:1, never shrunk


def test_plausibility_flags_turned_heads_pose_gaps_and_distorting_warps():
    """Each term is a ratio to its limit; a frame is passed through when any exceeds 1."""
    n = 4
    eye = np.tile(np.eye(3), (n, 1, 1))
    squeezed = eye.copy()
    squeezed[3, 0, 0] = 0.8  # the background face compressed horizontally against the source's
    check = plausible.measure(background_yaw=np.array([5.0, 30.0, 5.0, 5.0]), background_pitch=np.zeros(n),
                              background_score=np.ones(n), background_to_reference=squeezed,
                              source_yaw=np.array([3.0, 28.0, 20.0, 5.0]), source_pitch=np.zeros(n),
                              source_to_reference=eye, jaw_shift=np.zeros(n))
    assert check.ok.tolist() == [True, False, False, False]
    assert check.ratios["yaw"][1] > 1 and check.ratios["yaw_gap"][2] > 1 and check.ratios["distortion"][3] > 1
    report = check.report(np.array([True, True, True, False]))
    assert report["passed_through"] == 2 and report["max_worst_shown"] <= 1.0


def test_yaw_reads_a_nose_moved_towards_one_eye_as_a_turn():
    landmarks = np.zeros((2, 468, 2))
    landmarks[:, 33], landmarks[:, 263] = (0.0, 0.0), (100.0, 0.0)
    landmarks[0, 1], landmarks[1, 1] = (50.0, 40.0), (80.0, 40.0)
    yaw = plausible.yaw(landmarks)
    assert abs(yaw[0]) < 1e-6 and 25 < yaw[1] < 40


def test_mask_is_opaque_over_both_upper_lips(clip):
    """The background's own upper lip must never show through beside the pasted one (it did at
    alpha 0.8-0.9: a double upper lip)."""
    frames, track = clip["bbaf2n"]
    _, mouth = _mouth(frames, track, 10)
    background = mouth.copy()
    background[list(MOUTH_POINTS), 1] -= 3.0  # the background's lips sit higher
    alpha = mask.mouth_mask((MOUTH_SIZE[1], MOUTH_SIZE[0]), mouth, background)
    for points in (mouth, background):
        p = np.round(points[list(mask.UPPER_LIP)]).astype(int)
        assert alpha[p[:, 1], p[:, 0]].min() > 0.999


def test_pixels_outside_the_source_frame_are_not_covered():
    """A face at the frame's bottom edge: the mouth image's rows below the frame hold no picture."""
    to_reference = np.eye(3)
    to_reference[1, 2] = 150.0  # image row y is reference row y + 150: the frame ends inside the box
    covered = warp.frame_coverage(to_reference, (256, 40), MOUTH_SIZE)
    rows = np.flatnonzero(covered.any(axis=1))
    assert covered.any() and not covered.all()
    assert rows.max() < 40 + 150 - 136  # the box starts at reference row 136
    to_reference[1, 2] = 100.0  # the whole box (reference rows 136-248) inside a 400-row frame
    assert warp.frame_coverage(to_reference, (256, 400), MOUTH_SIZE) is None  # nothing to mask


def test_a_mouth_is_resampled_once_from_its_source_frame(clip):
    """The frame's own mouth pasted into itself comes back unchanged: source crop -> reference ->
    frame is one composed map (here the identity), not two warps (which blur)."""
    frames, track = clip["bbaf2n"]
    target = 30
    landmarks = landmarks_in_mouth(track.to_reference[target], track.landmarks[target])
    x, y = 40, 60  # a crop of the frame, as the mouth store keeps it
    crop = np.ascontiguousarray(frames[target][y:, x:])
    to_crop = np.array([[1.0, 0, -x], [0, 1.0, -y], [0, 0, 1]])
    mouth = [MouthPixels(crop, to_crop @ mouth_to_image(track.to_reference[target]), 1.0)]
    frame = frames[target].copy()
    composite = composite_frame(frame, track.to_reference[target], landmarks, mouth, landmarks, None)
    x0, y0, x1, y1 = composite.roi
    error = frame[y0:y1, x0:x1].astype(float) - frames[target][y0:y1, x0:x1]
    assert np.mean(error ** 2) < 255 ** 2 / 10 ** 4.5  # PSNR > 45 dB
    # cross-fading two renditions of the same pixels changes nothing either
    frame = frames[target].copy()
    halves = [MouthPixels(m.pixels, m.from_mouth, 0.5) for m in mouth * 2]
    composite_frame(frame, track.to_reference[target], landmarks, halves, landmarks, None, match_light=False)
    assert np.abs(frame.astype(int) - frames[target]).max() <= 1


def test_pixels_read_outside_a_source_crop_are_not_pasted(clip):
    """A crop that stops at its frame's edge (here through the mouth): output pixels whose composed
    map reads beyond it keep the background, the others get the crop's pixels."""
    frames, track = clip["bbaf2n"]
    target = 30
    landmarks = landmarks_in_mouth(track.to_reference[target], track.landmarks[target])
    cut = int(track.landmarks[target][13, 1])  # the crop ends at the inner upper lip's row
    crop = np.ascontiguousarray(255 - frames[target][:cut])  # another picture, to see what is pasted
    mouth = [MouthPixels(crop, mouth_to_image(track.to_reference[target]), 1.0)]
    frame = frames[target].copy()
    composite_frame(frame, track.to_reference[target], landmarks, mouth, landmarks, None, match_light=False)
    assert np.array_equal(frame[cut - 1:], frames[target][cut - 1:])
    assert np.abs(frame[:cut].astype(int) - frames[target][:cut]).max() > 100


def test_the_cross_fade_morph_is_composed_into_the_sampling_map(clip):
    """Sampling through the morph at the blend's landmarks reads the source at its own landmarks."""
    frames, track = clip["bbaf2n"]
    own = landmarks_in_mouth(track.to_reference[10], track.landmarks[10])
    points = tuple(MOUTH_POINTS)
    target = own.copy()
    target[list(points), 1] += 2.0  # the blend's lips sit 2 px lower
    field = warp.morph_field(SHAPE, own, target, points, mask.jaw_width(own))
    read = warp.crop_points(np.eye(3), np.ascontiguousarray(target[list(points)][None].astype(np.float32)), field)
    read_x, read_y = read[..., 0], read[..., 1]
    assert np.abs(read_y - own[list(points), 1]).max() < 0.3 and np.abs(read_x - own[list(points), 0]).max() < 0.3
