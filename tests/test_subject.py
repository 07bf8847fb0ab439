"""The subject database on real footage: format round trip, version check, append, coverage report."""

from __future__ import annotations

import json
import shutil
import time

import numpy as np
import pytest
from support import BLANKED_FRAMES, SAMPLE_SUBJECT_CLIPS, sample_text, sample_video, with_version

from rewrite.errors import SubjectError, UserError
from rewrite.face import MOUTH_BOX, MOUTH_SIZE, FaceTrack
from rewrite.media import VideoReader, VideoWriter
from rewrite.subject import VERSION, Subject, build, reindex
from rewrite.subject.clips import phone_timeline
from rewrite.subject.mouths import (CRF, MAX_CROP_WIDTH, WIDE_CROP, WIDE_CRF, CropGeometry, CropRecorder, covers,
                                    crop_geometry, cut, write_store)
from rewrite.subject.report import coverage, summary
from rewrite.subject.visemes import PHONES, VISEME_NUMBER


def test_loads_fast_and_stores_the_footages_own_mouth_pixels(sample_subject_dir, subject):
    start = time.perf_counter()
    Subject.load(sample_subject_dir)
    assert time.perf_counter() - start < 0.5
    # global frame numbers address the right video's crops, out of order, across GOPs
    second = subject.videos[1]
    frames = np.array([second.offset + 40, 3, second.offset + 3, 30, 2])
    crops, to_crop = subject.mouth_crops(frames)
    with VideoReader(subject.footage(1)) as reader:
        decoded = [f for _, f in zip(range(41), reader)]
    for crop, matrix, local in zip(crops[::2], to_crop[::2], (40, 3)):
        x, y = -matrix[:2, 2].astype(int)  # step 1 at 360x288: a plain crop
        assert matrix[0, 0] == 1.0 and crop.shape[0] > 100 and crop.shape[1] > 130
        footage = decoded[local][y:y + crop.shape[0], x:x + crop.shape[1]].astype(float)
        assert 10 * np.log10(255 ** 2 / np.mean((footage - crop) ** 2)) > 38  # no resampling, light coding
        # the crop holds the whole mouth box
        corners = np.linalg.inv(subject.track(1).to_reference[local]) @ np.array(
            [[MOUTH_BOX[0], MOUTH_BOX[2]], [MOUTH_BOX[1], MOUTH_BOX[3]], [1, 1]])
        assert np.all(corners[0] >= x) and np.all(corners[0] < x + crop.shape[1])
        assert np.all(corners[1] >= y) and np.all(corners[1] < y + crop.shape[0])
    images = subject.mouth_images(frames)
    assert images.shape == (len(frames), MOUTH_SIZE[1], MOUTH_SIZE[0], 3) and images[0].mean() > 40
    # the store is small: a fraction of the footage it comes from (0.62 with the deadzone at 3 / 3,
    # which keeps 0.93 of 360x288 GRID's lips-box detail; a 360x288 subject stays within 2x its footage)
    mouths = sum((sample_subject_dir / v.mouths).stat().st_size for v in subject.videos)
    footage = sum((sample_subject_dir / v.footage).stat().st_size for v in subject.videos)
    assert mouths < 0.7 * footage


def test_manifest_and_tables_are_consistent(sample_subject_dir, subject):
    manifest = json.loads((sample_subject_dir / "subject.json").read_text())
    assert manifest["format"] == "video-rewrite-subject" and manifest["version"] == VERSION
    assert [v.id for v in subject.videos] == list(SAMPLE_SUBJECT_CLIPS) + ["swih6n_blanked"]
    assert sum(v.frames for v in subject.videos) == len(subject.frames)
    for v in subject.videos:
        for key in ("footage", "segmentation", "track", "mouths"):
            assert (sample_subject_dir / getattr(v, key)).is_file()
    clips = subject.clips
    assert np.array_equal(clips.visemes, VISEME_NUMBER[clips.phones])
    assert np.all(np.diff(clips.bounds.astype(np.float64), axis=1) >= 0)
    first, stop = clips.frames[:, 0], clips.frames[:, 1]
    offsets, counts = subject.video_offsets[clips.video], subject.video_frames[clips.video]
    assert np.all((first >= offsets) & (stop <= offsets + counts) & (stop > first))


def test_clips_follow_the_stored_segmentation(subject):
    """One clip per phone of the video's timeline, with that phone's context and boundaries."""
    seg = subject.segmentation(1)
    timeline = phone_timeline(seg)
    rows = np.flatnonzero(subject.clips.video == 1)
    assert len(rows) == len(timeline)
    names = [subject.clips.name(i) for i in rows]
    assert names == timeline.names
    fps = subject.videos[1].fps
    assert np.allclose(subject.clips.bounds[rows, 1], timeline.bounds[:-1] * fps, atol=1e-3)
    assert np.allclose(subject.clips.bounds[rows, 2], timeline.bounds[1:] * fps, atol=1e-3)
    # the forced alignment used the transcript: its words are the words of the clip
    assert [w.label for w in seg.words] == sample_text(SAMPLE_SUBJECT_CLIPS[1]).split()


def test_frames_without_a_face_make_their_clips_unusable(subject):
    v = [x.id for x in subject.videos].index("swih6n_blanked")
    video = subject.videos[v]
    present = subject.frames.present[video.offset:video.offset + video.frames]
    assert not present[list(BLANKED_FRAMES)].any() and present[:25].all()
    rows = np.flatnonzero(subject.clips.video == v)
    faces = [subject.frames.present[a:b].all() for a, b in subject.clips.frames[rows]]
    assert np.array_equal(subject.clips.usable[rows], faces)
    assert 0 < (~subject.clips.usable[rows]).sum() < len(rows)
    original = np.flatnonzero(subject.clips.video == [x.id for x in subject.videos].index("swih6n"))
    assert subject.clips.usable[original].all()


def test_coverage_report(sample_subject_dir, subject):
    report = json.loads((sample_subject_dir / "report.json").read_text())
    assert report["videos"] == len(subject.videos) and report["frames"] == len(subject.frames)
    usable = subject.clips.usable
    centres = [PHONES[p] for p in subject.clips.phones[usable, 2]]
    assert report["phonemes"]["B"] == centres.count("B") > 0
    assert sum(report["phonemes"].values()) == sum(c != "sil" for c in centres)
    assert sum(report["triphones"].values()) == usable.sum()
    # GRID's vocabulary has no ZH, SH, OY ...: reported missing, with sentences that bring them
    assert {"ZH", "SH", "OY"} <= set(report["missing_phonemes"])
    assert "/CH JH SH ZH/" not in report["missing_visemes"]  # CH occurs (the letter "h")
    suggested = report["suggested_sentences"]
    assert suggested and {"ZH", "OY"} <= {p for s in suggested for p in s["new_phonemes"]}
    # the blanked frames (and the tracker's restart after them, a new shot) are unusable, and say why
    unusable = report["unusable_frames"]
    assert unusable["total"] == int((~subject.frames.present).sum())
    assert len(BLANKED_FRAMES) <= unusable["total"] <= len(BLANKED_FRAMES) + 2
    assert list(unusable["by_video"]) == ["swih6n_blanked"]
    assert sum(unusable["by_reason"].values()) == unusable["total"] and "no_face" in unusable["by_reason"]
    text = summary(subject)
    assert "missing" in text and "ZH" in text and "record" in text and f"Unusable frames: {unusable['total']}" in text
    assert coverage(subject)["triphones"] == report["triphones"]


def test_wrong_version_and_missing_directory_are_clear_errors(sample_subject_dir, tmp_path):
    with pytest.raises(SubjectError, match="no such subject directory"):
        Subject.load(tmp_path / "nowhere")
    with pytest.raises(SubjectError, match="not a subject directory"):
        Subject.load(tmp_path)
    copy = tmp_path / "old"
    shutil.copytree(sample_subject_dir, copy, ignore=shutil.ignore_patterns("mouths", "footage"))
    with_version(copy, VERSION + 1)
    with pytest.raises(SubjectError, match=f"version {VERSION + 1} .*'rewrite subject reindex {copy}'.*rebuild"):
        Subject.load(copy)


def test_build_refuses_to_overwrite(sample_subject_dir, tmp_path):
    with pytest.raises(SubjectError, match="already holds a subject.*--append"):
        build([sample_video("bgwb7a")], sample_subject_dir)
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(SubjectError, match="not empty"):
        build([sample_video("bgwb7a")], tmp_path)
    with pytest.raises(UserError, match="no videos"):
        build([], tmp_path / "new")


def test_append_extends_the_subject(tmp_path):
    out = tmp_path / "subject"
    first = build([sample_video("lbwr2n")], out, transcripts=[sample_text("lbwr2n")], workers=1)
    assert first.generation == 1 and (out / "index-0001.npz").is_file()
    assert summary(first).startswith("Subject: 1 video, ")
    extended = build([sample_video("sgiv2p"), sample_video("lbwr2n")], out,
                     transcripts=[sample_text("sgiv2p"), sample_text("lbwr2n")], append=True, workers=1)
    assert extended.generation == 2 and not (out / "index-0001.npz").exists()
    assert not (out / "landmarks-0001.npy").exists() and summary(extended).startswith("Subject: 2 videos, ")
    assert [v.id for v in extended.videos] == ["lbwr2n", "sgiv2p"]
    assert any("already in the subject" in w for w in extended.warnings)  # the duplicate was skipped
    n = len(first.clips)
    assert np.array_equal(extended.clips.phones[:n], first.clips.phones) and len(extended.clips) > n
    assert extended.videos[1].offset == first.videos[0].frames
    reloaded = Subject.load(out)
    assert np.array_equal(reloaded.frames.lip, extended.frames.lip)
    # the appended generation's landmarks are the old ones followed by the new video's
    assert np.array_equal(reloaded.landmarks[:len(first.frames)], first.track(0).landmarks)
    assert np.array_equal(reloaded.track(1).landmarks, FaceTrack.load(out / reloaded.videos[1].track).landmarks)
    assert json.loads((out / "report.json").read_text())["videos"] == 2

    # re-indexing from the stored files (and re-segmenting the footage copies) gives the same tables
    again = reindex(out, resegment=True, workers=1)
    assert again.generation == 3 and not (out / "index-0002.npz").exists()
    for name in ("phones", "bounds", "frames", "usable"):
        assert np.array_equal(getattr(again.clips, name), getattr(extended.clips, name)), name


def test_mouth_crops_follow_the_face_at_its_own_resolution_and_decimate_only_huge_faces():
    def faces(scale: float, shifts: list[float]) -> np.ndarray:
        """M of a face ``scale`` times the reference size, moving right by ``shifts`` pixels."""
        out = np.zeros((len(shifts), 3, 3), np.float32)
        for i, shift in enumerate(shifts):
            to_image = np.array([[scale, 0, 300 + shift], [0, scale, 100], [0, 0, 1]])
            out[i] = np.linalg.inv(to_image)
        return out

    present = np.array([True, False, True])
    close_up = crop_geometry(faces(3.0, [0, 0, 41]), present, 1920, 1080)  # a 1080p close-up: 528 px box
    assert close_up.step == 1 and close_up.size[0] >= 3 * MOUTH_SIZE[0] and close_up.size[1] >= 3 * MOUTH_SIZE[1]
    assert close_up.origin[2, 0] - close_up.origin[0, 0] in (40, 42)  # follows the face by whole, even pixels
    assert np.array_equal(close_up.origin[1], close_up.origin[0])  # no face: the nearest frame's place
    huge = crop_geometry(faces(6.0, [0, 0, 0]), present, 3840, 2160)  # 4K: a 1056 px box
    assert huge.step == 2 and huge.stored_size[0] <= MAX_CROP_WIDTH
    frame = np.random.default_rng(0).integers(0, 256, (2160, 3840, 3), dtype=np.uint8)
    crop = cut(frame, huge, 0)
    assert crop.shape == (huge.stored_size[1], huge.stored_size[0], 3)
    # stored pixel (u, v) is the mean of its 2x2 block; to_crop maps the block's centre onto it
    (x, y), (u, v) = huge.origin[0], (10, 7)
    block = frame[y + 2 * v:y + 2 * v + 2, x + 2 * u:x + 2 * u + 2].reshape(-1, 3).mean(axis=0)
    assert np.allclose(crop[v, u], block, atol=1)
    centre = huge.to_crop(np.array([0]))[0] @ np.array([x + 2 * u + 0.5, y + 2 * v + 0.5, 1])
    assert np.allclose(centre[:2], (u, v))


def test_wide_crops_are_stored_at_the_finer_crf_and_read_back_closer(tmp_path):
    """An HD face's crops (at least WIDE_CROP wide) get WIDE_CRF and WIDE_PRESET: the per-frame
    tables leave the store room there, and the finer coding keeps more of the footage's fine texture."""
    rng = np.random.default_rng(0)
    base = np.repeat(np.linspace(60, 190, 640, dtype=np.float32)[None, :, None], 360, axis=0)
    footage = tmp_path / "footage.mp4"
    with VideoWriter(footage, 25, 640, 360, crf=0) as writer:
        for _ in range(6):  # fresh fine grain every frame, as sensor noise
            writer.write(np.clip(base + rng.normal(0, 4, (360, 640, 1)), 0, 255).repeat(3, axis=2).astype(np.uint8))
    with VideoReader(footage) as reader:
        frames = list(reader)
    errors = {}
    for scale in (1.0, 1.6):  # mouth box footprints of 176 and 282 pixels
        to_reference = np.tile(np.linalg.inv(np.array([[scale, 0, 40], [0, scale, -60], [0, 0, 1]])), (6, 1, 1))
        store = tmp_path / f"mouths{scale}.mp4"
        geometry = write_store(footage, to_reference.astype(np.float32), np.ones(6, bool), 25, store,
                               tmp_path / f"mouths{scale}.npz")
        wide = geometry.stored_size[0] >= WIDE_CROP
        assert wide == (scale > 1.0)
        settings = store.read_bytes()  # x264's settings, in its SEI
        assert f"crf={WIDE_CRF if wide else CRF}.0".encode() in settings
        # WIDE_PRESET (ultrafast: CAVLC, no deblocking, a fifth of veryfast's CPU) only for wide crops
        assert (b"cabac=0" in settings and b"deblock=0" in settings) == wide
        with VideoReader(store) as reader:
            errors[scale] = np.mean([np.abs(d.astype(int) - cut(f, geometry, i)).mean()
                                     for i, (d, f) in enumerate(zip(reader, frames))])
    assert errors[1.6] < 0.95 * errors[1.0]


def test_hd_crops_are_cut_during_tracking_and_checked_against_the_final_poses(tmp_path):
    """CropRecorder: frames of at least ONE_PASS_PIXELS get their store while tracking (one decode);
    the crops serve the final poses or the recorder gives up (the build then decodes again)."""
    rng = np.random.default_rng(1)
    frames = [rng.integers(0, 256, (720, 1280, 1), dtype=np.uint8).repeat(3, axis=2) for _ in range(8)]  # grey grain

    def pose(scale: float, shift: float) -> np.ndarray:
        return np.linalg.inv(np.array([[scale, 0, 400 + shift], [0, scale, 100], [0, 0, 1]]))

    raw = [None, None] + [pose(2.0, 3 * i) for i in range(6)]  # no face in the first two frames
    recorder = CropRecorder(tmp_path / "mouths.mp4", 25.0)
    for frame, m in zip(frames, raw):
        recorder(frame, m)
    final = np.array([pose(2.0, 3 * i + 0.7) for i in range(-2, 6)], np.float32)  # smoothed: a little apart
    present = np.array([False, False] + [True] * 6)
    geometry = recorder.finish(final, present, tmp_path / "mouths.npz")
    assert geometry is not None and geometry.step == 1
    assert covers(geometry, final[2:], np.arange(2, 8), 1280, 720)
    assert np.array_equal(CropGeometry.load(tmp_path / "mouths.npz").origin, geometry.origin)
    with VideoReader(tmp_path / "mouths.mp4") as reader:
        stored = list(reader)
    assert len(stored) == 8 and stored[0].max() < 20  # before the first face: black
    for i in range(2, 8):  # the footage's own pixels where the crop says (elsewhere: ~85 grey levels off)
        assert np.abs(stored[i].astype(int) - cut(frames[i], geometry, i)).mean() < 10
    grown = final.copy()
    grown[5] = pose(2.6, 9)  # the face comes closer than the crops allow: no store, the caller decodes again
    again = CropRecorder(tmp_path / "again.mp4", 25.0)
    for frame, m in zip(frames, raw):
        again(frame, m)
    assert again.finish(grown, present, tmp_path / "again.npz") is None
    assert not (tmp_path / "again.mp4").exists() and not (tmp_path / "again.npz").exists()
    small = CropRecorder(tmp_path / "small.mp4", 25.0)  # small frames: decoding twice costs little
    for m in raw:
        small(np.zeros((288, 360, 3), np.uint8), m)
    assert small.finish(final, present, tmp_path / "small.npz") is None and not (tmp_path / "small.mp4").exists()


def test_a_video_whose_audio_fails_is_left_out_once_though_tracked_meanwhile(tmp_path):
    """Segmenting and tracking run at once: a video the segmenter refuses (silent) was tracked too,
    and is still left out with one warning and no files."""
    silent = tmp_path / "silent.mp4"
    quiet = (np.zeros(48000 * 3, np.float32), 48000)
    with VideoReader(sample_video("lbwr2n")) as reader, \
            VideoWriter(silent, reader.fps, reader.width, reader.height, audio=quiet) as writer:
        for frame in reader:
            writer.write(frame)
    out = tmp_path / "subject"
    subject = build([sample_video("sgiv2p"), silent], out, transcripts=[sample_text("sgiv2p"), sample_text("lbwr2n")],
                    workers=2)
    assert [v.id for v in subject.videos] == ["sgiv2p"]
    assert len(subject.warnings) == 1 and "silent.mp4: left out" in subject.warnings[0]
    assert not any(p.name.startswith("silent") for p in out.rglob("*"))
