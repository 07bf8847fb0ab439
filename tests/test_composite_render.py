"""rewrite.composite.render end to end: a real subject (bundled clips), a real plan, real encoded output.

Variant footage (other frame rates, sizes from 224 to 1920 pixels wide, frames without a face) is
made from the bundled clips with the real VideoReader/VideoWriter; the output is checked with
:func:`rewrite.media.probe` and by decoding it again.
"""

from __future__ import annotations

import sys
import threading

import av
import cv2
import numpy as np
import pytest
import soundfile

from rewrite.audio import segment
from rewrite.composite import render
from rewrite.composite.blend import mouth_to_image
from rewrite.composite.blend import composite_frame
from rewrite.composite.color import GainSmoother
from rewrite.composite.render import (GAIN_RATE, OUTPUT_CRF, Background, Footage, background_frames,
                                      choose_background, planned_mouths, prepare, render_frames, subject_footage,
                                      subject_library, write_rendered)
from rewrite.face.reference import to_mouth
from rewrite.media import VideoReader, VideoWriter, load_audio, probe
from rewrite.select import select
from rewrite.timing import plan
from support import SAMPLE_SUBJECT_CLIPS, blanked_copy, joined_edit
from support import sample_text as text
from support import sample_video as video

SUBJECT_CLIPS = SAMPLE_SUBJECT_CLIPS
AUDIO_CLIP = "bbaf2n"  # held out: never part of the subject


@pytest.fixture(scope="module")
def selected(subject):
    """Segmentation and selection of the held-out clip's audio."""
    segmentation = segment(video(AUDIO_CLIP), text(AUDIO_CLIP))
    return segmentation, select(subject, segmentation)


def make_plan(subject, selected, fps):
    segmentation, selection = selected
    return plan(subject, selection, segmentation, fps)


def retimed(source, out, *, fps=None, width=None, seconds=None):
    """A variant of a clip: another frame rate (frames repeated or dropped), scaled to ``width``, cut short."""
    with VideoReader(source, fps=fps) as reader:
        w = width or reader.width
        h = int(round(reader.height * w / reader.width / 2)) * 2
        n = int(round(seconds * reader.fps)) if seconds else reader.frame_count
        with VideoWriter(out, reader.fps, w, h, preset="ultrafast") as writer:  # test input: fast to make
            for _, frame in zip(range(n), reader):
                shrink = w < reader.width
                writer.write(cv2.resize(frame, (w, h), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_CUBIC))
    return out


def decoded(path) -> np.ndarray:
    with VideoReader(path) as reader:
        return np.stack(list(reader))


def region_changes(reference, other, regions) -> np.ndarray:
    """``float[frames, regions]``: mean absolute difference of each region, frame by frame (streamed:
    the 1920-pixel case would need gigabytes as whole int arrays)."""
    with VideoReader(reference) as a, VideoReader(other) as b:
        return np.array([[np.abs(x[r].astype(np.int16) - y[r]).mean() for r in regions] for x, y in zip(a, b)])


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((a.astype(np.float64) - b) ** 2))
    return 10 * np.log10(255.0 ** 2 / max(mse, 1e-9))


def test_output_has_footage_size_rate_and_audio_duration_in_sync(subject, selected, tmp_path):
    out = tmp_path / "out.mp4"
    audio = video(AUDIO_CLIP)
    written = render(subject, make_plan(subject, selected, 25.0), audio, out,
                     debug=("side_by_side", "contact_sheet"))
    info = probe(out)
    assert (info.video.width, info.video.height) == (360, 288)
    assert info.video.codec == "h264" and info.video.fps == pytest.approx(25.0)
    assert info.audio and info.audio[0].codec == "aac"
    assert abs(info.video.frame_count / 25.0 - probe(audio).duration) <= 1 / 25
    # audio in sync: the output's soundtrack lines up with the new audio at lag 0 (within 5 ms)
    new, got = load_audio(audio), load_audio(out)
    n = min(len(new), len(got))
    lags = range(-400, 401, 8)
    best = max(lags, key=lambda lag: float(np.dot(new[max(0, lag):n + min(0, lag)], got[max(0, -lag):n - max(0, lag)])))
    assert abs(best) <= 80
    # the side-by-side is original | result over their mouth crops at full resolution (whole-factor
    # zoom); the contact sheet is a real picture
    side = probe(written["side_by_side.mp4"]).video
    assert side.width == 720 and 288 < side.height <= 288 + 360
    sheet = cv2.imread(str(written["contact_sheet.png"]))
    assert sheet is not None and sheet.shape[0] > 400 and sheet.std() > 20


def test_background_shorter_than_audio_plays_back_and_forth(subject, selected, tmp_path):
    audio = np.concatenate([load_audio(video(AUDIO_CLIP)), load_audio(video("bbbm3a"))])
    path = tmp_path / "long.wav"
    soundfile.write(path, audio, 16000)
    n_out = int(round(len(audio) / 16000 * 25))
    chosen = choose_background(subject_footage(subject, [subject.track(v) for v in range(len(subject.videos))]),
                               n_out, 25.0)
    assert len(chosen.frames) == n_out and np.all(np.abs(np.diff(chosen.frames)) == 1)  # turns, never jumps
    assert chosen.frames.max() - chosen.frames.min() + 1 < n_out                        # so it did turn
    # the frames served are exactly the footage's frames in ping-pong order
    footage = decoded(chosen.footage.path)
    served = list(background_frames(chosen.footage.path, 25.0, chosen.frames[:100]))
    assert all(np.array_equal(a, footage[i]) for a, i in zip(served, chosen.frames[:100]))
    out = tmp_path / "long.mp4"
    render(subject, make_plan(subject, selected, 25.0), path, out)   # the plan is shorter too: last row repeats
    assert abs(probe(out).video.frame_count / 25.0 - len(audio) / 16000) <= 1 / 25


def test_other_audio_rate_and_footage_rate(subject, selected, tmp_path):
    audio = tmp_path / "speech48k.wav"
    soundfile.write(audio, load_audio(video(AUDIO_CLIP), sr=48000), 48000)
    background = retimed(video(SUBJECT_CLIPS[0]), tmp_path / "bg30.mp4", fps=30)
    out = tmp_path / "out30.mp4"
    render(subject, make_plan(subject, selected, 30.0), audio, out, background=background)
    info = probe(out)
    assert info.video.fps == pytest.approx(30.0)
    assert abs(info.video.frame_count / 30.0 - probe(audio).duration) <= 1 / 30
    assert info.audio and info.audio[0].sample_rate in (44100, 48000)


def test_frames_without_a_face_pass_through_unchanged(subject, selected, tmp_path):
    blank = range(20, 30)
    background = blanked_copy(video(SUBJECT_CLIPS[1]), tmp_path / "gap.mp4", blank)
    out = tmp_path / "gap_out.mp4"
    render(subject, make_plan(subject, selected, 25.0), video(AUDIO_CLIP), out, background=background)
    before, after = decoded(background).astype(int), decoded(out).astype(int)
    for i in blank:   # only re-encoding differs (a couple of levels on the flat wall)
        assert np.abs(before[i] - after[i]).max() <= 4
    lower_face = (slice(170, 250), slice(130, 230))
    changed = [np.abs(before[i][lower_face] - after[i][lower_face]).mean() for i in range(40, 60)]
    assert np.median(changed) > 3     # elsewhere the mouth was replaced


def test_background_avoids_frames_without_a_face(subject):
    tracks = [subject.track(v) for v in range(len(subject.videos))]
    for n_out in (40, 200):
        chosen = choose_background(subject_footage(subject, tracks), n_out, 25.0)
        assert chosen.footage.track.present[chosen.frames].all()


def test_a_clips_two_frames_are_not_averaged_but_two_clips_are_cross_faded(subject):
    """Of a clip's two frames around the source time only the nearer one's pixels are shown
    (averaging them would halve the fine detail), morphed onto the in-between landmarks; two clips
    are still cross-faded, each registered onto their mean landmarks."""
    tracks = [subject.track(v) for v in range(len(subject.videos))]
    frames = subject.frames
    pairs = frames.present[:-1] & frames.present[1:] & (frames.video[:-1] == frames.video[1:])
    motion = np.where(pairs, np.abs(np.diff(frames.lip, axis=0)).sum(axis=1), 0.0)
    a = int(np.argmax(motion))  # the mouth moves between a and a + 1: the in-between needs a morph
    b = int(np.argmax(np.where(frames.video[:-1] != frames.video[a], motion, 0.0)))
    library = subject_library(subject, tracks, np.array([a, a + 1, b, b + 1]))

    def shown(mouths):
        return [next(f for f in (a, a + 1, b, b + 1) if np.array_equal(m.pixels, subject.mouth_crops([f])[0][0]))
                for m in mouths]

    one_clip = planned_mouths(library, np.array([a, a + 1, a, a + 1]), np.array([0.4, 0.6, 0.0, 0.0]))
    assert shown(one_clip) == [a + 1] and one_clip[0].weight == 1.0 and one_clip[0].morph is not None
    two_clips = planned_mouths(library, np.array([a, a + 1, b, b + 1]), np.array([0.45, 0.15, 0.1, 0.3]))
    assert dict(zip(shown(two_clips), [m.weight for m in two_clips])) == pytest.approx({a: 0.6, b + 1: 0.4})
    assert all(m.morph is not None for m in two_clips)


def test_a_mouth_shown_on_its_own_frame_maps_onto_it_exactly(subject):
    """The mouths' transforms are smoothed as the background's are, so the identity (a frame's own
    mouth on itself) is a whole-pixel shift into the crop: nothing is resampled at a sub-pixel
    offset, which would soften fine detail (before, the background's smoothing alone left such offsets)."""
    tracks = [subject.track(v) for v in range(len(subject.videos))]
    track = tracks[0]
    frames = np.flatnonzero(track.present)
    library = subject_library(subject, tracks, frames)
    own = np.stack([frames] * 4, axis=1)
    weights = np.tile(np.array([1.0, 0.0, 0.0, 0.0], np.float32), (len(frames), 1))
    prepared = prepare(Background(Footage(subject.footage(0), track), frames), library, own, weights)
    _, to_crop = library.crops(frames)
    rows = library.rows(frames)
    offsets = []
    for n, row in enumerate(rows):  # output pixel -> background mouth image -> source frame -> crop
        composed = to_crop[n] @ mouth_to_image(library.to_reference[row]) @ to_mouth(prepared.to_reference[n])
        assert np.allclose(composed[:2, :2], np.eye(2), atol=1e-5)
        offsets.append(composed[:2, 2] - np.round(composed[:2, 2]))
    assert np.abs(offsets).max() < 0.01


def test_the_render_pipeline_composites_every_frame_in_order_and_stops_cleanly(subject, monkeypatch):
    """render_frames runs decoding, mouths and compositing on threads of their own: the frames are
    those of the one-thread loop, bit for bit and in order; a caller that stops early leaves no
    thread running, and an error in a stage reaches the caller."""
    tracks = [subject.track(v) for v in range(len(subject.videos))]
    track = tracks[0]
    frames = np.flatnonzero(track.present)[:30]
    sources = np.stack([frames[::-1], frames[::-1]], axis=1)  # other frames' mouths: a real paste
    weights = np.tile(np.array([1.0, 0.0], np.float32), (len(frames), 1))
    library = subject_library(subject, tracks, sources)
    background = Background(Footage(subject.footage(0), track), frames)
    prepared = prepare(background, library, sources, weights)
    assert prepared.pasted.sum() > 20
    piped = [result for _, result, _ in render_frames(background, library, sources, weights, keep_original=False)]
    smoother = GainSmoother(GAIN_RATE)
    for n, frame in enumerate(background_frames(subject.footage(0), track.fps, frames)):
        if prepared.pasted[n]:
            composite_frame(frame, prepared.to_reference[n], prepared.background_landmarks[n],
                            planned_mouths(library, sources[n], weights[n]), prepared.mouth_landmarks[n], smoother)
        else:
            smoother.reset()
        assert np.array_equal(frame, piped[n])
    assert len(piped) == len(frames)

    running = threading.active_count()
    threads = cv2.getNumThreads()
    early = render_frames(background, library, sources, weights, keep_original=False)
    next(early)
    early.close()
    assert threading.active_count() == running and cv2.getNumThreads() == threads

    def failing(*args, **kwargs):
        raise RuntimeError("compositing failed")

    monkeypatch.setattr(sys.modules["rewrite.composite.render"], "composite_frame", failing)
    with pytest.raises(RuntimeError, match="compositing failed"):
        list(render_frames(background, library, sources, weights, keep_original=False))
    assert threading.active_count() == running


def test_frames_edited_in_yuv_match_the_bgr_loop_and_the_rest_passes_through_exactly(subject, tmp_path):
    """write_rendered keeps frames in the decoder's YUV: a frame without a paste is encoded as it
    was decoded, a pasted one is changed only where the mask touches, and there it is the BGR
    loop's frame as the writer encodes it (OpenCV's I420) within a few grey levels: the two paths
    convert the background to BGR with OpenCV's and swscale's rounding. The writer is lossless
    here (CRF 0), so the decoded output is exactly what was handed to x264."""
    tracks = [subject.track(v) for v in range(len(subject.videos))]
    track = tracks[0]
    frames = np.flatnonzero(track.present)[:24]
    sources = np.stack([frames[::-1], frames[::-1]], axis=1)
    weights = np.tile(np.array([1.0, 0.0], np.float32), (len(frames), 1))
    weights[:4] = 0  # no mouth planned: these pass through
    library = subject_library(subject, tracks, sources)
    background = Background(Footage(subject.footage(0), track), frames)
    prepared = prepare(background, library, sources, weights)
    assert not prepared.pasted[:4].any() and prepared.pasted[4:].sum() > 15
    bgr = list(render_frames(background, library, sources, weights, keep_original=False))
    out = tmp_path / "yuv.mp4"
    with VideoWriter(out, track.fps, track.width, track.height, crf=0) as writer:
        write_rendered(writer, background, library, sources, weights)
    with VideoReader(subject.footage(0)) as reader:
        source = [frame.to_ndarray() for frame in reader.decoded()]
    reader = VideoReader(out)
    assert reader.plain_yuv420p
    with reader:
        written = [(frame.to_ndarray(), reader.image(frame)) for frame in reader.decoded()]
    assert len(written) == len(frames)
    height = track.height
    for n, ((yuv, image), (_, result, composite)) in enumerate(zip(written, bgr)):
        original = source[frames[n]]
        if composite.roi is None:
            assert np.array_equal(yuv, original)
            continue
        x0, y0, x1, y1 = composite.roi
        changed = np.argwhere(yuv[:height] != original[:height])
        assert len(changed) and changed.min(axis=0).tolist() >= [y0, x0] and changed.max(axis=0).tolist() < [y1, x1]
        encoded = av.VideoFrame.from_ndarray(cv2.cvtColor(result, cv2.COLOR_BGR2YUV_I420), format="yuv420p")
        difference = np.abs(image[y0:y1, x0:x1].astype(np.int16) - reader.image(encoded)[y0:y1, x0:x1])
        assert difference.mean() < 1.5 and difference.max() <= 6


@pytest.mark.parametrize(("width", "fps"), [(224, 22.0), (640, 24.0), (1920, 30.0)])
def test_footage_of_any_size_and_common_rates(subject, selected, tmp_path, width, fps):
    # 0.6 s of audio into 0.8 s of footage keeps the 1920-pixel case affordable
    background = retimed(video(SUBJECT_CLIPS[2]), tmp_path / f"bg{width}.mp4", fps=fps, width=width, seconds=0.8)
    out = tmp_path / f"out{width}.mp4"
    audio = (load_audio(video(AUDIO_CLIP))[16000:25600], 16000)
    render(subject, make_plan(subject, selected, fps), audio, out, background=background)
    info, source = probe(out).video, probe(background).video
    assert (info.width, info.height) == (source.width, source.height)
    assert info.fps == pytest.approx(fps)
    assert abs(info.frame_count / fps - 0.6) <= 1 / fps
    # the mouth region changed, the eyes did not, beyond what re-encoding alone changes (at 224
    # pixels that is 2-3 grey levels a pixel, as much as a closed mouth pasted over a closed one);
    # re-encoded as the dub is: its decoded YUV straight to x264 (render.write_rendered)
    reencoded = tmp_path / f"reencoded{width}.mp4"
    with (VideoReader(background) as reader,
          VideoWriter(reencoded, fps, reader.width, reader.height, crf=OUTPUT_CRF) as writer):
        assert reader.plain_yuv420p
        for frame in reader.decoded():
            writer.write_decoded(frame)
    h, w = source.height, source.width
    eyes = (slice(int(0.3 * h), int(0.42 * h)), slice(int(0.3 * w), int(0.7 * w)))
    mouth = (slice(int(0.68 * h), int(0.8 * h)), slice(int(0.4 * w), int(0.6 * w)))
    rendered = region_changes(background, out, [eyes, mouth])
    noise = region_changes(background, reencoded, [eyes, mouth])[: len(rendered)]
    eyes_excess, mouth_excess = np.median(rendered - noise, axis=0)
    assert abs(eyes_excess) < 0.5 and mouth_excess > 1.5


def test_person_picks_each_of_two_people_and_leaves_the_other_unchanged(sample_subject_dir, tmp_path):
    """Two talking clips side by side; insert mode with --person 0 then 1 changes that mouth only."""
    from rewrite.pipeline import dub

    two = joined_edit([video("bbbm1s")], tmp_path / "two.mp4", side_by_side=video("pgbrzn"))
    changed = {}
    for person in (0, 1):
        out = tmp_path / f"person{person}.mp4"
        result = dub(sample_subject_dir, video("bbaf2n"), out, transcript=text("bbaf2n"), background=two,
                     at=0.5, until=2.0, person=person)
        assert result.insert["person"] == str(person) and result.insert["frames_changed"] > 30
        window = result.insert["windows"][0]
        halves = []
        with VideoReader(two) as before, VideoReader(out) as after:
            for x, y in zip(before, after):
                w = x.shape[1] // 2
                halves.append([cv2.PSNR(x[:, :w], y[:, :w]), cv2.PSNR(x[:, w:], y[:, w:])])
        halves = np.array(halves)
        inside = slice(window["first_frame"] + 5, window["first_frame"] + window["frames"] - 5)
        other = 1 - person
        assert halves[:, other].min() >= 40  # the other face: the input's frames, frame for frame
        assert halves[inside, person].min() < halves[:, other].min() - 3  # this face: a new mouth
        changed[person] = halves[inside, person].mean()
    assert set(changed) == {0, 1}
