"""rewrite.face on real GRID footage (the bundled sample) and on videos composed from it.

Composed inputs (two faces side by side, a rolled head, a small face on a 1280x720 canvas, a
face-less crop of the background) are made from the real clips with the real VideoWriter, so
every test runs the whole path: decode, detection, mesh, smoothing, M, lip shape.
"""

from __future__ import annotations

import json
import subprocess

import cv2
import numpy as np
import pytest

from tools.corpus import read_grid_align
from rewrite.cli import main
from rewrite.errors import NoFaceError
from rewrite.face import MOUTH_BOX, MOUTH_SIZE, REFERENCE_IOD, FaceTrack, Status, track_video
from rewrite.face import reference
from rewrite.face.detect import FaceDetector, anchors, tiles
from rewrite.face.lips import LIP_NAMES
from rewrite.face.smooth import MOUTH, one_euro, one_euro_zero_phase
from rewrite.face.track import eye_distance, finish, follow
from rewrite.media import VideoReader, VideoWriter
from rewrite.resources import sample_dir

SAMPLE = sample_dir() / "grid_s1"
VIDEO = SAMPLE / "video"
CLIPS = ("bbbm1s", "pbiu8n", "lgaz8p", "swih6n", "brbg4p", "bbwm4n")


def frames_of(name: str) -> np.ndarray:
    with VideoReader(VIDEO / f"{name}.mp4") as reader:
        return np.stack(list(reader))


def write_video(path, frames, fps=25.0):
    writer = VideoWriter(path, fps, frames[0].shape[1], frames[0].shape[0])
    for frame in frames:
        writer.write(frame)
    writer.close()
    return path


def word_frames(name: str) -> list[tuple[int, int, str]]:
    """The corpus word alignment of a sample clip as (first frame, end frame, word), 25 fps."""
    words = read_grid_align(SAMPLE / "align" / f"{name}.align").words
    return [(round(w.start * 25), round(w.end * 25), w.label) for w in words]


@pytest.fixture(scope="module")
def tracks() -> dict[str, FaceTrack]:
    return {name: track_video(VIDEO / f"{name}.mp4") for name in CLIPS}


# --- detector -----------------------------------------------------------------------------------

def test_anchor_grid_matches_the_model_outputs():
    grid = anchors()
    assert grid.shape == (896, 2)
    assert np.allclose(grid[0], [1 / 32, 1 / 32]) and np.allclose(grid[512], [1 / 16, 1 / 16])
    assert grid.min() > 0 and grid.max() < 1


def test_detector_finds_the_one_face_with_eyes_in_order():
    frame = frames_of("bbbm1s")[0]
    faces = FaceDetector().detect(frame)
    assert len(faces) == 1
    face = faces[0]
    x0, y0, x1, y1 = face.box
    assert 60 < x0 < x1 < 240 and 90 < y0 < y1 < 288 and face.score > 0.8
    right_eye, left_eye, nose = face.keypoints[:3]
    assert right_eye[0] < nose[0] < left_eye[0]  # the subject's right eye is on the image's left
    assert nose[1] > right_eye[1]


def test_tiles_cover_a_large_frame_with_overlap():
    cover = np.zeros((720, 1280), int)
    for x, y, side in tiles(1280, 720):
        cover[y:y + side, x:x + side] += 1
    assert cover.min() >= 1
    assert tiles(360, 288) == [(0, 0, 144), (96, 0, 144), (192, 0, 144), (216, 0, 144), (0, 96, 144), (96, 96, 144),
                               (192, 96, 144), (216, 96, 144), (0, 144, 144), (96, 144, 144), (192, 144, 144),
                               (216, 144, 144)]


# --- tracks of real clips -----------------------------------------------------------------------

def test_face_found_on_at_least_99_percent_of_frames(tracks):
    for name, track in tracks.items():
        assert len(track) == 75 and track.fps == 25
        assert track.present.mean() >= 0.99, (name, track.summary())
        assert np.isfinite(track.lip).all() and np.isfinite(track.to_reference).all()


#: GRID words (a small closed vocabulary) that start with a lip closure /P B M/ ...
CLOSURE_WORDS = {"bin", "blue", "by", "place", "please", "b", "p"}
#: ... and those with an open vowel (AA AE AH AO AW AY EH EY) in them, from CMUdict.
OPEN_VOWEL_WORDS = {"lay", "place", "set", "red", "white", "at", "by", "again", "now", "one", "five", "seven",
                    "nine", "a", "f", "h", "i", "j", "k", "l", "m", "n", "r", "s", "x", "y"}


def vowel_silence_closure(tracks: dict[str, FaceTrack], column: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One lip measure at the middle of open-vowel words, over the leading silence, and at its
    minimum around the onset of /P B M/ words (the lips shut there), from the corpus alignments."""
    vowel, silence, closure = [], [], []
    for name, track in tracks.items():
        values = track.lip[:, column]
        words = word_frames(name)
        silence.extend(values[2:max(3, words[0][0] - 3)])  # leading silence, before the speaker prepares
        for first, end, word in words:
            if word in CLOSURE_WORDS:
                closure.append(values[max(0, first - 1):first + 2].min())
            if word in OPEN_VOWEL_WORDS and end - first >= 3:
                vowel.append(values[(first + end) // 2])
    return np.array(vowel), np.array(silence), np.array(closure)


def test_inner_lip_height_is_larger_in_vowels_than_in_silence_and_closures(tracks):
    vowel, silence, closure = vowel_silence_closure(tracks, LIP_NAMES.index("inner_height"))
    assert len(vowel) > 10 and len(closure) > 5 and len(silence) > 20
    assert np.median(vowel) > 2 * np.median(silence), (np.median(vowel), np.median(silence))
    assert np.median(vowel) > 2 * np.median(closure), (np.median(vowel), np.median(closure))
    assert np.median(closure) < 0.05  # a closure is (nearly) shut: under 5 % of the eye distance


def test_teeth_show_in_some_vowels_and_never_in_closures(tracks):
    vowel, silence, closure = vowel_silence_closure(tracks, LIP_NAMES.index("teeth"))
    assert closure.max() < 0.005 and np.median(silence) < 0.002
    assert np.mean(vowel > 0.02) >= 0.3  # the speaker shows his teeth in a good part of his vowels


def still_head_jitter(landmarks: np.ndarray, silence_end: int) -> float:
    """Landmark noise of the stable points over the leading silence, in eye distances per frame.

    The RMS second difference over sqrt(6) (the standard deviation of white noise), so the slow
    drift of a real head does not count as jitter.
    """
    still = landmarks[2:silence_end - 3]
    accel = np.linalg.norm(np.diff(still[:, reference.STABLE_POINTS], n=2, axis=0), axis=-1)
    return float(np.sqrt((accel ** 2).mean() / 6) / eye_distance(still).mean())


def test_landmark_jitter_on_a_still_head_is_below_a_fifth_of_a_percent_of_the_eye_distance():
    """The leading silence of a clip: the head barely moves, so fast motion is measurement noise.

    The bound, 0.2 % of the inter-ocular distance, is an eighth of a reference pixel (IOD 64):
    mouth images of a still head shimmer by far less than the bilinear resampling's own blur, and
    on HD footage (IOD ~150 pixels) it is 0.3 pixel. The raw mesh measures 0.2-0.9 %, so the
    smoothing must also halve it. Clips with at least 11 frames of leading silence.
    """
    for name in ("bbbm1s", "pbiu8n", "bbwm4n"):
        with VideoReader(VIDEO / f"{name}.mp4") as reader:
            raw = follow(reader, reader.fps)
        track = finish(raw, 25.0, 360, 288)
        silence_end = word_frames(name)[0][0]
        smoothed = still_head_jitter(track.landmarks, silence_end)
        unsmoothed = still_head_jitter(raw.landmarks, silence_end)
        assert smoothed < 0.002 and smoothed < 0.5 * unsmoothed, (name, smoothed, unsmoothed)


def test_lip_shape_is_in_eye_distance_units(tracks):
    for track in tracks.values():
        width, height, inner, teeth = np.median(track.lip[track.present], axis=0)
        assert 0.6 < width < 1.1       # a mouth is about as wide as the eye distance
        assert 0.15 < height < 0.5
        assert 0 <= inner < height and 0 <= teeth < height


def test_reference_space_puts_the_eyes_and_mouth_where_documented(tracks):
    track = tracks["bbbm1s"]
    points = reference.apply(track.to_reference[0].astype(np.float64), track.landmarks[0])
    eyes = [(points[a] + points[b]) / 2 for a, b in reference.EYES]
    assert np.allclose(eyes[0], (96, 101.4), atol=4) and np.allclose(eyes[1], (160, 101.4), atol=4)
    x0, y0, x1, y1 = MOUTH_BOX
    for index in (61, 291, 0, 17, 152, 58, 288):  # mouth corners and centre, chin, jaw
        assert x0 < points[index, 0] < x1 and y0 < points[index, 1] < y1, index
    assert all(x0 < x < x1 and y0 < y < y1 for x, y in reference.MOUTH_REGION_POINTS)
    assert MOUTH_SIZE == (x1 - x0, y1 - y0) and REFERENCE_IOD == 64


def test_mouth_images_are_written_memory_mappable(tmp_path):
    out = tmp_path / "mouths.npy"
    track = track_video(VIDEO / "bgwb7a.mp4", mouth_images=out)
    mouths = np.load(out, mmap_mode="r")
    assert mouths.shape == (len(track), MOUTH_SIZE[1], MOUTH_SIZE[0], 3) and mouths.dtype == np.uint8
    mean = mouths[track.present].mean(axis=(0, 3))
    assert mean.min() > 20  # every pixel is real footage; the lips sit in the middle
    centre = mouths[0][40:70, 60:116].astype(np.float32)
    lab = cv2.cvtColor(centre.astype(np.uint8), cv2.COLOR_BGR2LAB)
    assert np.median(lab[..., 1]) > 135  # reddish lips at the centre of the box
    frames = frames_of("bgwb7a")
    for i in (0, 30):  # as warping the frame with the final M directly (the raw M's differ by 2-3 levels)
        direct = reference.mouth_image(frames[i], track.to_reference[i].astype(np.float64)).astype(int)
        assert np.abs(direct[3:-3, 3:-3] - mouths[i][3:-3, 3:-3]).mean() < 0.8
    assert list(tmp_path.iterdir()) == [out]  # no scratch file left behind


# --- composed inputs ----------------------------------------------------------------------------

def test_no_face_video_raises_naming_the_frames(tmp_path):
    background = frames_of("bbbm1s")[:20, :, 260:360]  # the blue wall right of the speaker
    path = write_video(tmp_path / "wall.mp4", background)
    with pytest.raises(NoFaceError, match=r"frames 0-19 \(no face\)"):
        track_video(path)


def test_two_faces_follow_the_chosen_person(tmp_path):
    left, right = frames_of("bbbm1s")[:40], frames_of("pbiu8n")[:40]
    path = write_video(tmp_path / "two.mp4", np.concatenate([left, right], axis=2))
    alone = track_video(VIDEO / "pbiu8n.mp4")
    chosen = {person: track_video(path, person=person) for person in (0, 1)}
    for person, track in chosen.items():
        assert track.present.mean() >= 0.99
        xs = track.landmarks[track.present][..., 0]
        assert (xs < 360).all() if person == 0 else (xs > 360).all()
    shifted = chosen[1].landmarks[:40] - np.array([360, 0])
    assert np.abs(shifted - alone.landmarks[:40]).mean() < 1.0  # the same face as tracked alone
    small_left = np.concatenate([cv2.resize(f, (180, 144)) for f in left]).reshape(40, 144, 180, 3)
    padded = np.zeros((40, 288, 360, 3), np.uint8)
    padded[:, 72:216, 90:270] = small_left
    path = write_video(tmp_path / "big_small.mp4", np.concatenate([padded, right], axis=2))
    largest = track_video(path, person="largest")
    assert (largest.landmarks[largest.present][..., 0] > 360).all()
    with pytest.raises(NoFaceError, match="never a face number 2 .*choose a smaller index"):
        track_video(write_video(tmp_path / "two-short.mp4", np.concatenate([left[:5], right[:5]], axis=2)), person=2)


def test_rolled_head_gives_the_same_lip_shape(tmp_path, tracks):
    frames = frames_of("bbbm1s")
    rotation = cv2.getRotationMatrix2D((180, 144), 25, 1.0)
    rolled = np.stack([cv2.warpAffine(f, rotation, (360, 288), borderMode=cv2.BORDER_REPLICATE) for f in frames])
    track = track_video(write_video(tmp_path / "rolled.mp4", rolled))
    assert track.present.mean() >= 0.99
    upright = tracks["bbbm1s"]
    both = track.present & upright.present
    assert np.abs(track.lip[both, :3] - upright.lip[both, :3]).mean() < 0.01
    angle = np.degrees(np.arctan2(*track.to_reference[both][:, 1, 0:1].T, track.to_reference[both][:, 0, 0]))
    assert np.allclose(np.median(angle), 25, atol=3)  # M undoes the 25 degree roll


def test_phone_footage_stored_sideways_with_rotation_metadata(tmp_path, tracks):
    """Pixels stored rotated, upright only through the container's display rotation (as phones do)."""
    import imageio_ffmpeg

    sideways = np.stack([cv2.rotate(f, cv2.ROTATE_90_CLOCKWISE) for f in frames_of("bbbm1s")])
    stored = write_video(tmp_path / "stored.mp4", sideways)
    rotated = tmp_path / "rotated.mp4"
    subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-y", "-display_rotation", "90", "-i", str(stored),
                    "-c", "copy", str(rotated)], check=True)
    track = track_video(rotated)
    assert (track.width, track.height) == (360, 288) and track.present.mean() >= 0.99
    upright = tracks["bbbm1s"]
    assert np.abs(track.lip[:, :3] - upright.lip[:, :3]).mean() < 0.01
    assert np.abs(track.landmarks - upright.landmarks).mean() < 1.0


def test_small_face_in_a_1280x720_frame(tmp_path, tracks):
    frames = frames_of("bbbm1s")
    canvas = np.full((len(frames), 720, 1280, 3), 40, np.uint8)
    for i, frame in enumerate(frames):
        canvas[i, 300:660, 820:1270] = cv2.resize(frame, (450, 360), interpolation=cv2.INTER_LINEAR)
    track = track_video(write_video(tmp_path / "small.mp4", canvas))
    assert track.present.mean() >= 0.99
    xs, ys = track.landmarks[track.present][..., 0], track.landmarks[track.present][..., 1]
    assert xs.min() > 820 and xs.max() < 1270 and ys.min() > 300 and ys.max() < 660
    upright = tracks["bbbm1s"]
    both = track.present & upright.present
    assert np.abs(track.lip[both, :3] - upright.lip[both, :3]).mean() < 0.02


def test_shot_cut_is_flagged_and_tracking_restarts(tmp_path):
    wide = frames_of("bbbm1s")[:30]
    close_up = np.stack([cv2.resize(f, None, fx=1.6, fy=1.6)[60:348, 108:468] for f in frames_of("pbiu8n")[:30]])
    track = track_video(write_video(tmp_path / "cut.mp4", np.concatenate([wide, close_up])))
    assert track.status[30] == Status.SHOT_CUT and not track.present[30]
    assert track.present[:30].all() and track.present[31:].all()
    assert track.summary() == {"OK": 59, "SHOT_CUT": 1}


def test_hidden_mouth_and_covered_face_are_flagged_not_guessed(tmp_path):
    frames = frames_of("bbbm1s").copy()
    for i in range(30, 45):  # a skin-coloured 'hand' (the speaker's own forehead) over the mouth
        frames[i, 195:255, 120:240] = cv2.resize(frames[i, 100:125, 125:185], (120, 60))
    frames[55:60, 40:288, 60:300] = (200, 200, 200)  # a card in front of the whole face
    track = track_video(write_video(tmp_path / "hidden.mp4", frames))
    assert (track.status[30:45] == Status.OCCLUDED).all() and not track.present[30:45].any()
    assert not track.present[55:60].any() and track.status[56] == Status.NO_FACE
    assert track.present[:30].all() and track.present[46:54].all() and track.present[61:].all()
    assert (track.lip[~track.present] == 0).all() and (track.landmarks[~track.present] == 0).all()


def test_damaged_clip_is_tracked(tmp_path):
    track = track_video(VIDEO / "sgib8n.mp4")
    assert track.present.mean() >= 0.95, track.summary()


# --- storage and command line -------------------------------------------------------------------

def test_save_load_npz_and_json_round_trip(tmp_path, tracks):
    track = tracks["lgaz8p"]
    track.status[5] = Status.PROFILE
    track.present[5] = False
    for suffix in (".npz", ".json"):
        loaded = FaceTrack.load(track.save(tmp_path / f"t{suffix}"))
        assert (loaded.present == track.present).all() and (loaded.status == track.status).all()
        assert np.abs(loaded.landmarks[track.present] - track.landmarks[track.present]).max() < 0.07
        assert np.abs(loaded.lip - track.lip).max() < 1e-3
        assert np.allclose(loaded.to_reference[track.present], track.to_reference[track.present], atol=1e-5)
    npz_size = (tmp_path / "t.npz").stat().st_size
    assert npz_size < 40_000 * len(track) / 75 * 3  # compact: well under 4 bytes per coordinate


def test_cli_writes_json_with_the_documented_schema(tmp_path):
    out = tmp_path / "track.json"
    preview = tmp_path / "overlay.mp4"
    assert main(["--quiet", "track", str(VIDEO / "bbaf2n.mp4"), "-o", str(out), "--preview", str(preview)]) == 0
    doc = json.loads(out.read_text())
    assert {"fps", "width", "height", "frames"} <= set(doc) and doc["fps"] == 25
    frame = doc["frames"][10]
    assert {"t", "present", "lip"} <= set(frame) and set(frame["lip"]) == set(LIP_NAMES)
    assert frame["t"] == pytest.approx(0.4)
    with VideoReader(preview) as reader:
        assert reader.frame_count == 75 and reader.height == 360


def test_cli_rejects_bad_names_in_one_line(tmp_path, capsys):
    assert main(["track", str(VIDEO / "bbaf2n.mp4"), "-o", str(tmp_path / "track.txt")]) == 2
    assert main(["track", str(tmp_path / "missing.mp4"), "-o", str(tmp_path / "track.npz")]) == 2
    lines = capsys.readouterr().err.strip().split("\n")
    assert len(lines) == 2 and all(line.startswith("rewrite: error:") for line in lines)
    assert ".npz or .json" in lines[0] and "missing.mp4" in lines[1]


# --- smoothing ----------------------------------------------------------------------------------

def test_zero_phase_one_euro_removes_jitter_without_lag():
    rate = 25.0
    t = np.arange(200) / rate
    rng = np.random.default_rng(1)
    clean = 0.1 * np.clip(np.sin(2 * np.pi * 1.5 * t), 0, None)  # lip-like opening pulses, 1.5 Hz
    noisy = clean + rng.normal(0, 0.003, len(t))
    causal, zero_phase = one_euro(noisy, rate), one_euro_zero_phase(noisy, rate)

    def lag_frames(x):
        shifts = range(-5, 6)
        return shifts[int(np.argmax([np.dot(np.roll(x, -s), clean) for s in shifts]))]

    assert lag_frames(causal) >= 1 and lag_frames(zero_phase) == 0
    still = rng.normal(0, 0.003, 100)
    assert np.std(np.diff(one_euro_zero_phase(still, rate))) < 0.3 * np.std(np.diff(still))


def test_mouth_smoothing_keeps_a_three_frame_closure_shut():
    opening = np.full(40, 0.08)
    opening[20:23] = 0.015  # /B/: lips shut for three frames (120 ms)
    smoothed = one_euro_zero_phase(opening + np.random.default_rng(2).normal(0, 0.002, 40), 25.0, MOUTH)
    assert smoothed[20:23].min() < 0.025 and abs(smoothed[5:15].mean() - 0.08) < 0.003


def test_warp_region_matches_a_plain_warp_of_a_smooth_image_and_does_not_alias():
    from rewrite.face.warp import warp_region

    ys, xs = np.mgrid[0:720, 0:1280]
    smooth_image = np.dstack([(xs / 5.0) % 256, (ys / 3.0) % 256, (xs + ys) / 8.0 % 256]).astype(np.uint8)
    angle, scale = np.radians(20), 0.2
    linear = scale * np.array([[np.cos(angle), np.sin(angle)], [-np.sin(angle), np.cos(angle)]])
    affine = np.hstack([linear, (np.array([75, 50]) - linear @ [640, 360])[:, None]])  # frame centre to output centre
    plain = cv2.warpAffine(smooth_image, affine, (150, 100)).astype(int)
    shrunk = warp_region(smooth_image, affine, (150, 100)).astype(int)
    inner = (slice(10, -10), slice(10, -10))
    assert np.median(np.abs(plain[inner] - shrunk[inner])) <= 2  # same geometry
    stripes = np.zeros((720, 1280, 3), np.uint8)
    stripes[:, ::2] = 255  # one-pixel stripes: a plain bilinear 5x shrink picks them at random
    flat = warp_region(stripes, affine, (150, 100))[inner]
    assert np.abs(flat.astype(int) - 128).max() < 20


def test_yaw_estimate_follows_a_turned_canonical_face():
    from rewrite.face.track import MAX_YAW_DEGREES, yaw_degrees

    canonical = {33: (-4.445859, 2.663991, 3.173422), 263: (4.445859, 2.663991, 3.173422),
                 1: (0.0, -1.126865, 7.475604)}  # outer eye corners and nose tip, cm
    for degrees in (0, 10, 20, 30, 40, -25):
        a = np.radians(degrees)
        landmarks = np.zeros((468, 2))
        for index, (x, y, z) in canonical.items():  # turn about the vertical axis, project orthographically
            landmarks[index] = (100 + 10 * (x * np.cos(a) + z * np.sin(a)), 100 - 10 * y)
        assert abs(yaw_degrees(landmarks) - degrees) < 2.5, degrees
    assert 30 < MAX_YAW_DEGREES < 45


def test_progress_is_reported_and_cancel_stops_tracking(tmp_path):
    from rewrite.errors import Canceled

    seen = []
    track_video(VIDEO / "bbaf2n.mp4", mouth_images=tmp_path / "m.npy",
                progress=lambda stage, f: seen.append((stage, f)))
    fractions = [f for stage, f in seen if stage == "track"]
    assert fractions[0] == 0 and fractions[-1] == 1 and fractions == sorted(fractions) and len(fractions) >= 4

    def cancel(stage: str, fraction: float) -> None:
        if fraction > 0.2:
            raise Canceled("stop")

    with pytest.raises(Canceled):
        track_video(VIDEO / "bbaf2n.mp4", progress=cancel)


def test_person_options_read_as_rules_indices_and_points():
    from rewrite.errors import UserError
    from rewrite.face.detect import Detection
    from rewrite.face.track import PersonAt, choose_person, parse_person, person_text

    assert [parse_person(v) for v in ("auto", "Centre", "2")] == ["auto", "center", 2]
    assert parse_person("540,150@1.5") == PersonAt(540.0, 150.0, 1.5) and parse_person("10,20") == PersonAt(10, 20, 0)
    assert person_text(parse_person("540,150@1.5")) == "540,150@1.5"
    for bad in ("left", "1,2,3", "1,2@x", "-1,5"):
        with pytest.raises(UserError, match="a point X,Y"):
            parse_person(bad)
    faces = [Detection(box=np.array([x, 100, x + 80, 180.0]), score=0.9, keypoints=np.zeros((6, 2)))
             for x in (40, 400)]
    assert choose_person(faces, PersonAt(450, 120), 720, 288) is faces[1]
    assert choose_person(faces, PersonAt(10, 10), 720, 288) is faces[0]


def test_preview_grid_lays_images_out_row_by_row_and_fills_the_rest():
    from rewrite.face.preview import grid

    images = np.stack([np.full((4, 6, 3), value, np.uint8) for value in (10, 20, 30)])
    sheet = grid(images, 2, 255)
    assert sheet.shape == (8, 12, 3) and sheet.dtype == np.uint8
    assert (sheet[:4, :6] == 10).all() and (sheet[:4, 6:] == 20).all() and (sheet[4:, :6] == 30).all()
    assert (sheet[4:, 6:] == 255).all()
    assert grid(images, 3, 0).shape == (4, 18, 3)
