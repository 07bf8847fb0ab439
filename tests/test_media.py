"""rewrite.media: probe, streaming reader/writer, audio loading and bad-input errors.

Test media are generated at test time with the ffmpeg CLI that imageio-ffmpeg ships, an engine
independent of our in-process PyAV code, and results are checked against what that ffmpeg
decodes (its fps filter, its autorotation, its audio decoder) wherever a reference is needed.
"""

from __future__ import annotations

import math
import subprocess
import sys
import threading
from fractions import Fraction
from pathlib import Path

import imageio_ffmpeg
import numpy as np
import pytest

from rewrite.errors import (
    CorruptMediaError,
    EmptyMediaError,
    MediaError,
    MediaNotFoundError,
    NotMediaError,
    NoAudioStreamError,
    NoVideoStreamError,
    UserError,
)
from rewrite.media import VideoReader, VideoWriter, load_audio, probe
from rewrite.media.writer import TEXTURE_X264_PARAMS
from rewrite.resources import sample_dir
from support import hdr_clip, silent_wav

FFMPEG = imageio_ffmpeg.get_ffmpeg_exe()
GRID_CLIP = sample_dir() / "grid_s1" / "video" / "bbaf2n.mp4"
DAMAGED_CLIP = sample_dir() / "grid_s1" / "video" / "sgib8n.mp4"


# --- helpers: generate media and decode it with the reference ffmpeg --------------------------------

def ffmpeg(*args: str | Path) -> None:
    """Run the bundled ffmpeg CLI (quiet, overwrite, one thread: the machine is shared)."""
    subprocess.run([FFMPEG, "-hide_banner", "-loglevel", "error", "-y", *map(str, args)], check=True)


def ffmpeg_frames(path: Path, *filters: str, pix_fmt: str = "bgr24") -> np.ndarray:
    """All frames as ffmpeg decodes them (autorotation on), ``(N, H, W, C)`` uint8."""
    info = probe(path).video
    width, height = info.display_width, info.display_height
    vf = ["-vf", ",".join(filters)] if filters else []
    raw = subprocess.run([FFMPEG, "-loglevel", "error", "-i", str(path), *vf, "-fps_mode", "passthrough", "-f", "rawvideo",
                          "-pix_fmt", pix_fmt, "-"], check=True, capture_output=True).stdout
    channels = 1 if pix_fmt == "gray" else 3
    return np.frombuffer(raw, np.uint8).reshape(-1, height, width, channels)


def ffmpeg_audio(path: Path, sr: int = 16000) -> np.ndarray:
    """Mono float32 audio as ffmpeg decodes it."""
    raw = subprocess.run([FFMPEG, "-loglevel", "error", "-i", str(path), "-f", "f32le", "-ac", "1", "-ar", str(sr),
                          "-"], check=True, capture_output=True).stdout
    return np.frombuffer(raw, np.float32)


def flash_and_click_clip(path: Path, *, fps: str = "25", flash_frame: int = 50, seconds: float = 4.0,
                         size: str = "160x120") -> float:
    """A black clip with one white frame and a click in the audio at the same moment; returns its time."""
    at = flash_frame / float(Fraction(fps))
    ffmpeg("-f", "lavfi", "-i", f"color=c=black:s={size}:r={fps}:d={seconds},"
           f"drawbox=x=0:y=0:w=iw:h=ih:color=white:t=fill:enable='eq(n,{flash_frame})'",
           "-f", "lavfi", "-i", f"aevalsrc='if(between(t,{at},{at}+0.002),0.9,0)':s=44100:d={seconds}",
           "-c:v", "libx264", "-preset", "ultrafast", "-pix_fmt", "yuv420p", "-c:a", "aac", "-shortest", path)
    return at


def flash_time(reader: VideoReader) -> float:
    brightness = [frame.mean() for frame in reader]
    return reader.time_of(int(np.argmax(brightness)))


def click_time(samples: np.ndarray, sr: int) -> float:
    return float(np.argmax(np.abs(samples) > 0.3)) / sr


def copy_through(source: Path, out: Path, **writer_options) -> None:
    """Decode ``source`` with VideoReader and re-encode it with VideoWriter (its own audio by default)."""
    options = {"audio": source, **writer_options}
    with VideoReader(source) as reader, VideoWriter(out, reader.fps, reader.width, reader.height, **options) as writer:
        for frame in reader:
            writer.write(frame)


def rss_bytes() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise AssertionError("no VmRSS in /proc/self/status")


# --- probe -----------------------------------------------------------------------------------------

def test_probe_bundled_grid_clip():
    info = probe(GRID_CLIP)
    assert info.container.startswith("mov,mp4")
    assert info.duration == pytest.approx(3.0, abs=0.01)
    video = info.video
    assert (video.codec, video.width, video.height) == ("h264", 360, 288)
    assert video.fps == 25.0 and video.frame_count == 75
    assert not video.variable_frame_rate and video.rotation == 0 and video.pixel_aspect == 1
    assert [(a.codec, a.sample_rate, a.channels) for a in info.audio] == [("aac", 44100, 2)]


def test_probe_audio_only_file(tmp_path):
    ffmpeg("-f", "lavfi", "-i", "sine=frequency=440:sample_rate=22050:duration=1.5", "-ac", "1", tmp_path / "a.wav")
    info = probe(tmp_path / "a.wav")
    assert info.video is None
    assert [(a.codec, a.sample_rate, a.channels) for a in info.audio] == [("pcm_s16le", 22050, 1)]
    assert info.duration == pytest.approx(1.5, abs=0.01)


# --- reader ----------------------------------------------------------------------------------------

def test_reader_matches_ffmpeg_decode_of_grid_clip():
    with VideoReader(GRID_CLIP) as reader:
        frames = np.stack(list(reader))
        assert (reader.width, reader.height, reader.fps, reader.frame_count) == (360, 288, 25.0, 75)
    reference = ffmpeg_frames(GRID_CLIP)
    assert frames.shape == reference.shape == (75, 288, 360, 3) and frames.dtype == np.uint8
    # same decoder; only the YUV->BGR conversion may round differently
    assert np.abs(frames.astype(int) - reference).mean() < 1.0


def test_reader_start_is_frame_accurate_not_keyframe_rounded():
    with VideoReader(GRID_CLIP) as reader:
        frames = list(reader)
    for start in (1.0, 1.28, 2.96):  # GRID clips have one keyframe: every start needs decode-and-skip
        with VideoReader(GRID_CLIP, start=start) as reader:
            tail = list(reader)
        first = round(start * 25)
        assert len(tail) == 75 - first
        assert np.array_equal(tail[0], frames[first]) and np.array_equal(tail[-1], frames[-1])


def test_reader_rgb_is_bgr_reversed():
    with VideoReader(GRID_CLIP, rgb=True) as rgb, VideoReader(GRID_CLIP) as bgr:
        assert np.array_equal(next(iter(rgb)), next(iter(bgr))[..., ::-1])


def test_reader_resamples_like_ffmpeg_fps_filter(tmp_path):
    """Output rates below and above the source (drop and repeat) pick the frames ffmpeg's fps filter picks."""
    source = tmp_path / "counter.mp4"
    # frame n has brightness 3n, lossless, so each output frame names the source frame it shows
    ffmpeg("-f", "lavfi", "-i", "nullsrc=s=64x48:r=30:d=2,geq=lum='3*N':cb=128:cr=128",
           "-c:v", "libx264", "-qp", "0", "-pix_fmt", "yuv420p", source)
    for fps in (12.5, 25, 48):
        with VideoReader(source, fps=fps) as reader:
            ours = np.array([frame.mean() for frame in reader])
            assert len(ours) == reader.frame_count == round(2 * fps)
        reference = ffmpeg_frames(source, f"fps={fps}", pix_fmt="gray").mean(axis=(1, 2, 3))
        assert np.abs(ours - reference[: len(ours)]).max() < 1.5, fps


def test_variable_frame_rate_input_becomes_constant(tmp_path):
    source = tmp_path / "vfr.mp4"
    # 30 fps for the first second, then every third frame (10 fps); frame n has brightness 40 + 3n
    ffmpeg("-f", "lavfi", "-i", "nullsrc=s=64x48:r=30:d=2,geq=lum='40+3*N':cb=128:cr=128,"
           "select='lt(n\\,30)+not(mod(n\\,3))'", "-fps_mode", "vfr",
           "-c:v", "libx264", "-qp", "0", "-pix_fmt", "yuv420p", source)
    info = probe(source).video
    assert info.variable_frame_rate and info.frame_count == 30 + 10
    with VideoReader(source, fps=30) as reader:
        brightness = np.array([frame.mean() for frame in reader])
    # the mp4 gives the last frame 1/30 s, so the stream ends at 1.9 + 1/30 s: 58 ticks, as ffmpeg says
    reference = ffmpeg_frames(source, "fps=30", pix_fmt="gray").mean(axis=(1, 2, 3))
    assert len(brightness) == len(reference) == 58
    assert np.abs(brightness - reference).max() < 1.5
    # which source frame each output frame shows: repeated 3x after the first second
    shown = np.round((brightness * 219 / 255 + 16 - 40) / 3).astype(int)  # BGR -> video-range luma -> n
    ticks = np.arange(58)
    assert np.array_equal(shown, np.where(ticks < 30, ticks, ticks // 3 * 3))
    # the default output rate is the stream's average rate
    with VideoReader(source) as reader:
        assert reader.fps == pytest.approx(40 / (1.9 + 1 / 30), rel=1e-3)
        assert len(list(reader)) == reader.frame_count == 40
    # Matroska has no sample table: probe scans the packets instead, and agrees
    matroska = tmp_path / "vfr.mkv"
    ffmpeg("-i", source, "-c", "copy", matroska)
    info = probe(matroska).video
    assert info.variable_frame_rate and info.frame_count == 40
    with VideoReader(matroska, fps=30) as reader:
        assert len(list(reader)) == reader.frame_count == 58


@pytest.mark.parametrize("rotation", [90, 180, 270])
def test_rotation_metadata_is_applied_like_ffmpeg(tmp_path, rotation):
    plain, rotated = tmp_path / "plain.mp4", tmp_path / "rotated.mp4"
    ffmpeg("-f", "lavfi", "-i", "testsrc=s=96x64:r=10:d=0.5", "-c:v", "libx264", "-qp", "0", "-pix_fmt", "yuv444p",
           plain)
    ffmpeg("-display_rotation", str(rotation), "-i", plain, "-c", "copy", rotated)
    info = probe(rotated).video
    assert info.rotation == rotation and (info.width, info.height) == (96, 64)
    with VideoReader(rotated) as reader:
        frames = np.stack(list(reader))
        expected_size = (64, 96) if rotation in (90, 270) else (96, 64)
        assert (reader.width, reader.height) == expected_size
    reference = ffmpeg_frames(rotated)  # ffmpeg autorotates
    assert frames.shape == reference.shape
    assert np.abs(frames.astype(int) - reference).mean() < 1.0


def test_non_square_pixels_are_stretched_to_square(tmp_path):
    source = tmp_path / "anamorphic.mp4"
    ffmpeg("-f", "lavfi", "-i", "testsrc=s=64x48:r=10:d=0.5,setsar=2", "-c:v", "libx264", "-pix_fmt", "yuv420p", source)
    info = probe(source).video
    assert info.pixel_aspect == 2 and (info.display_width, info.display_height) == (128, 48)
    with VideoReader(source) as reader:
        assert next(iter(reader)).shape == (48, 128, 3)
    with VideoReader(source, square_pixels=False) as reader:
        assert next(iter(reader)).shape == (48, 64, 3)


def test_full_range_video_is_not_crushed(tmp_path):
    source = tmp_path / "full_range.webm"  # VP9 yuv420p tagged full range (no yuvj pixel format)
    ffmpeg("-f", "lavfi", "-i", "testsrc=s=64x48:r=10:d=0.5", "-vf", "scale=out_range=full", "-c:v", "libvpx-vp9",
           "-lossless", "1", "-pix_fmt", "yuv420p", "-color_range", "pc", source)
    with VideoReader(source) as reader:
        ours = np.stack(list(reader))
    reference = ffmpeg_frames(source)
    assert np.abs(ours.astype(int) - reference).mean() < 1.0
    assert ours.min() == 0 and ours.max() == 255


def test_decoded_frames_pass_through_and_edited_ones_keep_the_sources_colours(tmp_path):
    """Insert mode's path: frames re-encoded as decoded keep their exact pixels, BGR frames written
    beside them are converted with the source's BT.709 matrix (the stream says so), not BT.601."""
    from rewrite.media.writer import ColourTags

    source, out = tmp_path / "bt709.mp4", tmp_path / "out.mp4"
    ffmpeg("-f", "lavfi", "-i", "testsrc=s=96x64:r=10:d=2", "-vf", "scale=out_color_matrix=bt709", "-c:v", "libx264",
           "-qp", "0", "-pix_fmt", "yuv420p", "-colorspace", "bt709", "-color_primaries", "bt709",
           "-color_trc", "bt709", source)
    with VideoReader(source) as reader:
        import av
        with av.open(str(source)) as container:
            colour = ColourTags.of(container.streams.video[0].codec_context)
        assert reader.stored_geometry and colour.matrix == 1
        with VideoWriter(out, reader.fps, reader.width, reader.height, crf=0, colour=colour) as writer:
            for index, frame in enumerate(reader.decoded()):
                writer.write_decoded(frame) if index < 10 else writer.write(reader.image(frame))
    with av.open(str(out)) as container:
        assert ColourTags.of(container.streams.video[0].codec_context) == colour
    assert np.array_equal(ffmpeg_frames(out, pix_fmt="gray")[:10], ffmpeg_frames(source, pix_fmt="gray")[:10])
    difference = np.abs(ffmpeg_frames(out).astype(int) - ffmpeg_frames(source))
    assert difference[10:].mean() < 1.5


def test_stopping_early_ends_the_decoding_thread():
    with VideoReader(GRID_CLIP) as reader:
        for index, _ in enumerate(reader):
            if index == 3:
                break
    assert not [t for t in threading.enumerate() if t.name == "media-decode"]


def test_damaged_sample_clip_still_reads_every_frame():
    with VideoReader(DAMAGED_CLIP) as reader:
        assert sum(1 for _ in reader) == 75


def test_streaming_memory_is_bounded(tmp_path):
    source = tmp_path / "long.mp4"
    frames, width, height = 1500, 320, 240  # 345 MB if held as BGR arrays
    ffmpeg("-f", "lavfi", "-i", f"testsrc=s={width}x{height}:r=25:d={frames / 25}", "-c:v", "libx264",
           "-preset", "ultrafast", "-pix_fmt", "yuv420p", source)
    growth = 0
    with VideoReader(source) as reader:
        for index, _ in enumerate(reader):
            if index == 50:
                baseline = rss_bytes()
            elif index > 50 and index % 100 == 0:
                growth = max(growth, rss_bytes() - baseline)
        assert index + 1 == frames
    assert growth < 30 * 2**20, f"RSS grew by {growth / 2**20:.1f} MB while streaming"


def test_reader_rejects_bad_options():
    with pytest.raises(UserError, match="past the end"):
        VideoReader(GRID_CLIP, start=3.0)
    with pytest.raises(UserError, match=">= 0"):
        VideoReader(GRID_CLIP, start=-1)
    with pytest.raises(UserError, match="positive"):
        VideoReader(GRID_CLIP, fps=0)


# --- writer and round trips ------------------------------------------------------------------------

def test_round_trip_keeps_count_rate_size_and_av_sync(tmp_path):
    source, out = tmp_path / "flash.mp4", tmp_path / "copy.mp4"
    at = flash_and_click_clip(source)
    copy_through(source, out)
    info = probe(out)
    assert (info.video.width, info.video.height, info.video.fps, info.video.frame_count) == (160, 120, 25.0, 100)
    assert info.video.codec == "h264" and info.audio[0].codec == "aac"
    frame = 1 / 25
    with VideoReader(out) as reader:
        ours = flash_time(reader)
    assert ours == pytest.approx(at, abs=1e-6)
    # A/V offset measured on our decode and, independently, on ffmpeg's
    assert abs(click_time(load_audio(out), 16000) - ours) <= frame
    reference_flash = int(np.argmax(ffmpeg_frames(out, pix_fmt="gray").mean(axis=(1, 2, 3)))) / 25
    assert abs(click_time(ffmpeg_audio(out), 16000) - reference_flash) <= frame / 4


def test_round_trip_of_grid_clip_keeps_frames_and_quality(tmp_path):
    out = tmp_path / "grid.mp4"
    copy_through(GRID_CLIP, out)
    assert probe(out).video.frame_count == 75
    with VideoReader(GRID_CLIP) as a, VideoReader(out) as b:
        errors = [np.abs(x.astype(int) - y).mean() for x, y in zip(a, b, strict=True)]
    assert max(errors) < 4.0  # CRF 18 re-encode: visually the same
    original, copied = load_audio(GRID_CLIP), load_audio(out)
    lag = np.argmax(np.correlate(copied[:40000], original[4000:36000], "valid")) - 4000
    assert lag == 0


def test_writer_muxes_array_audio_in_sync_at_ntsc_rate(tmp_path):
    out = tmp_path / "ntsc.mp4"
    width, height, sr, flash = 96, 64, 22050, 40
    fps = Fraction(30000, 1001)
    audio = np.zeros(int(3 * sr), np.float32)
    click = round(flash / fps * sr)
    audio[click:click + 40] = 0.9
    with VideoWriter(out, 29.97, width, height, audio=(audio, sr)) as writer:
        for index in range(90):
            writer.write(np.full((height, width, 3), 255 if index == flash else 0, np.uint8))
    info = probe(out)
    assert info.video.fps == pytest.approx(30000 / 1001, abs=1e-9) and info.video.frame_count == 90
    assert (info.audio[0].sample_rate, info.audio[0].channels) == (22050, 1)
    with VideoReader(out) as reader:
        shown = flash_time(reader)
    assert shown == pytest.approx(float(flash / fps), abs=1e-6)
    assert abs(click_time(ffmpeg_audio(out), 16000) - shown) <= 1 / float(fps) / 4
    assert abs(click_time(load_audio(out), 16000) - shown) <= 1 / float(fps) / 4


def test_writer_scales_integer_pcm(tmp_path):
    out = tmp_path / "pcm.mp4"
    tone = (0.5 * 32767 * np.sin(2 * np.pi * 440 * np.arange(16000) / 16000)).astype(np.int16)
    with VideoWriter(out, 25, 32, 32, audio=(tone, 16000)) as writer:
        for _ in range(25):
            writer.write(np.zeros((32, 32, 3), np.uint8))
    level = np.sqrt(np.mean(load_audio(out)[2000:14000] ** 2))
    assert level == pytest.approx(0.5 / math.sqrt(2), rel=0.05)


def test_odd_size_is_padded_to_even_by_repeating_the_edge(tmp_path):
    out = tmp_path / "odd.mp4"
    rng = np.random.default_rng(0)
    blocks = np.repeat(np.repeat(rng.integers(16, 236, (11, 13), dtype=np.uint8), 7, axis=0), 7, axis=1)
    image = np.repeat(blocks[:77, :91, None], 3, axis=2)  # grey: 4:2:0 chroma loses nothing
    with VideoWriter(out, 25, 91, 77) as writer:
        assert (writer.width, writer.height) == (92, 78)
        for _ in range(5):
            writer.write(image)
    with VideoReader(out) as reader:
        decoded = next(iter(reader))
    assert decoded.shape == (78, 92, 3)
    assert np.abs(decoded[:77, :91].astype(int) - image).mean() < 6
    assert np.abs(decoded[:77, 91].astype(int) - image[:, 90]).mean() < 6  # padding repeats the edge


def test_texture_options_reach_x264_and_keep_fine_grain(tmp_path):
    rng = np.random.default_rng(0)
    base = np.repeat(np.linspace(60, 190, 128, dtype=np.float32)[None, :, None], 96, axis=0)
    frames = [np.clip(base + rng.normal(0, 4, (96, 128, 1)), 0, 255).repeat(3, axis=2).astype(np.uint8)
              for _ in range(6)]  # fresh fine grain every frame, as film or sensor noise
    errors = {}
    for params in ("", TEXTURE_X264_PARAMS):
        out = tmp_path / f"grain{len(params)}.mp4"
        with VideoWriter(out, 25, 128, 96, crf=14, x264_params=params) as writer:
            for frame in frames:
                writer.write(frame)
        assert (b"deadzone=3,3" in out.read_bytes()) == bool(params)  # x264's settings, in its SEI
        with VideoReader(out) as reader:
            errors[params] = np.mean([np.abs(d.astype(int) - f).mean() for d, f in zip(reader, frames)])
    assert errors[TEXTURE_X264_PARAMS] < 0.95 * errors[""]


def test_failed_write_keeps_the_existing_file(tmp_path):
    out = tmp_path / "keep.mp4"
    out.write_bytes(b"precious")
    with pytest.raises(RuntimeError):
        with VideoWriter(out, 25, 32, 32) as writer:
            writer.write(np.zeros((32, 32, 3), np.uint8))
            raise RuntimeError("render failed")
    assert out.read_bytes() == b"precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.mp4"]


def test_writer_rejects_bad_arguments(tmp_path):
    with pytest.raises(UserError, match=r"\.mp4"):
        VideoWriter(tmp_path / "x.avi", 25, 32, 32)
    with pytest.raises(UserError, match="positive"):
        VideoWriter(tmp_path / "x.mp4", 25, 0, 32)
    with pytest.raises(UserError, match="preset"):
        VideoWriter(tmp_path / "x.mp4", 25, 32, 32, preset="quick")
    (tmp_path / "file").write_text("")
    with pytest.raises(UserError, match="cannot write"):
        VideoWriter(tmp_path / "file" / "x.mp4", 25, 32, 32)
    with pytest.raises(UserError, match="array"):
        VideoWriter(tmp_path / "x.mp4", 25, 32, 32, audio=(np.zeros((10, 5), np.float32), 16000))
    with VideoWriter(tmp_path / "y.mp4", 25, 32, 32) as writer:
        with pytest.raises(ValueError, match="uint8"):
            writer.write(np.zeros((32, 32, 3), np.float32))
        writer.write(np.zeros((32, 32, 3), np.uint8))


def _silent_video(directory: Path) -> Path:
    path = directory / "silent.mp4"
    ffmpeg("-f", "lavfi", "-i", "testsrc=s=32x32:r=10:d=0.5", "-c:v", "libx264", "-pix_fmt", "yuv420p", path)
    return path


# --- load_audio ------------------------------------------------------------------------------------

@pytest.mark.parametrize("suffix, codec", [(".wav", "pcm_s16le"), (".mp3", "libmp3lame"), (".m4a", "aac"),
                                           (".flac", "flac"), (".ogg", "libopus")])
def test_load_audio_common_formats(tmp_path, suffix, codec):
    path = tmp_path / f"tone{suffix}"
    # 0.5 s silence, then 1 s of 440 Hz, stereo 48 kHz
    ffmpeg("-f", "lavfi", "-i", "aevalsrc='if(gte(t,0.5),0.5*sin(2*PI*440*t),0)|if(gte(t,0.5),0.5*sin(2*PI*440*t),0)'"
           ":s=48000:d=1.5", "-c:a", codec, path)
    samples = load_audio(path)
    assert samples.dtype == np.float32 and samples.ndim == 1
    assert len(samples) == pytest.approx(24000, abs=1200)  # 1.5 s at 16 kHz (codec padding at the end)
    onset = np.argmax(np.abs(samples) > 0.1) / 16000
    assert onset == pytest.approx(0.5, abs=0.005)  # encoder priming removed: timing kept
    tone = samples[12000:20000]
    spectrum = np.abs(np.fft.rfft(tone * np.hanning(tone.size)))
    assert np.argmax(spectrum) * 16000 / tone.size == pytest.approx(440, abs=3)
    assert np.sqrt(np.mean(tone**2)) == pytest.approx(0.5 / math.sqrt(2), rel=0.1)


def test_load_audio_of_video_matches_ffmpeg():
    ours = load_audio(GRID_CLIP)
    reference = ffmpeg_audio(GRID_CLIP)
    assert abs(len(ours) - len(reference)) <= 16
    n = min(len(ours), len(reference))
    assert np.corrcoef(ours[:n], reference[:n])[0, 1] > 0.999
    assert load_audio(GRID_CLIP, sr=8000).shape[0] == pytest.approx(len(ours) / 2, abs=2)


# --- bad input ---------------------------------------------------------------------------------------

def _bad_files(directory: Path) -> dict[str, Path]:
    grid = GRID_CLIP.read_bytes()
    files = {
        "text": ("notes.mp4", b"this is not a video, just text\n" * 20),
        "random": ("noise.mov", np.random.default_rng(1).integers(0, 256, 4096, dtype=np.uint8).tobytes()),
        "empty": ("empty.mp4", b""),
        "truncated": ("cut.mp4", grid[: len(grid) // 2]),
    }
    paths = {}
    for key, (name, data) in files.items():
        paths[key] = directory / name
        paths[key].write_bytes(data)
    return paths


@pytest.mark.parametrize("case, error", [("text", NotMediaError), ("random", NotMediaError),
                                         ("empty", EmptyMediaError), ("truncated", CorruptMediaError)])
def test_bad_files_raise_specific_errors_everywhere(tmp_path, case, error):
    path = _bad_files(tmp_path)[case]
    for use in (probe, VideoReader, load_audio, lambda p: VideoWriter(tmp_path / "o.mp4", 25, 8, 8, audio=p)):
        with pytest.raises(error) as raised:
            use(path)
        assert str(path) in str(raised.value) and ";" in str(raised.value)  # what is wrong; what to do


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(MediaNotFoundError, match="no such file"):
        probe(tmp_path / "nope.mp4")
    with pytest.raises(MediaNotFoundError, match="directory"):
        load_audio(tmp_path)


def test_truncated_file_without_index_up_front(tmp_path):
    whole, cut = tmp_path / "whole.mp4", tmp_path / "cut.mp4"
    ffmpeg("-f", "lavfi", "-i", "testsrc=s=64x48:r=25:d=2", "-c:v", "libx264", "-pix_fmt", "yuv420p", whole)
    cut.write_bytes(whole.read_bytes()[: whole.stat().st_size // 2])  # the index (moov) was at the end
    with pytest.raises(CorruptMediaError, match="damaged or truncated"):
        probe(cut)


def test_truncated_matroska_is_caught_from_its_stated_duration(tmp_path):
    whole, cut = tmp_path / "whole.mkv", tmp_path / "cut.mkv"
    ffmpeg("-f", "lavfi", "-i", "testsrc=s=64x48:r=25:d=4", "-f", "lavfi", "-i", "sine=duration=4",
           "-c:v", "libx264", "-pix_fmt", "yuv420p", "-c:a", "libopus", whole)
    assert probe(whole).video.frame_count == 100
    cut.write_bytes(whole.read_bytes()[: whole.stat().st_size // 2])
    for use in (probe, VideoReader, load_audio):
        with pytest.raises(CorruptMediaError, match="truncated"):
            use(cut)


def test_still_image_is_not_media(tmp_path):
    image = tmp_path / "face.png"
    ffmpeg("-f", "lavfi", "-i", "testsrc=s=32x32:d=0.1", "-frames:v", "1", image)
    with pytest.raises(NotMediaError, match="still image"):
        VideoReader(image)


def test_zero_length_wav(tmp_path):
    path = silent_wav(tmp_path / "nothing.wav")
    with pytest.raises(EmptyMediaError):
        load_audio(path)


def test_missing_streams(tmp_path):
    audio_only = tmp_path / "speech.wav"
    ffmpeg("-f", "lavfi", "-i", "sine=duration=0.5", audio_only)
    with pytest.raises(NoVideoStreamError, match="no video stream"):
        VideoReader(audio_only)
    video_only = _silent_video(tmp_path)
    with pytest.raises(NoAudioStreamError, match="no audio"):
        load_audio(video_only)
    with pytest.raises(NoAudioStreamError):
        VideoWriter(tmp_path / "out.mp4", 25, 8, 8, audio=video_only)
    assert issubclass(NoAudioStreamError, MediaError) and issubclass(MediaError, UserError)


def psnr(reference: np.ndarray, frames: np.ndarray) -> float:
    return float(10 * np.log10(255.0 ** 2 / np.mean((reference.astype(np.float64) - frames) ** 2)))


@pytest.mark.parametrize("transfer, kind", [("arib-std-b67", "HLG"), ("smpte2084", "PQ")])
def test_hdr_footage_is_tone_mapped_to_sdr(tmp_path, transfer, kind):
    # swscale alone shows these frames grey (PSNR 15.7 dB HLG, 12.8 dB PQ, a third of the colour
    # saturation); through zscale + tonemap they match the SDR original (26 dB, same saturation)
    clip = hdr_clip(tmp_path / f"{kind}.mov", transfer)
    info = probe(clip).video
    assert info.hdr == kind and info.warnings == [f"HDR ({kind}) footage tone-mapped to SDR BT.709 with the ffmpeg binary"]
    assert probe(GRID_CLIP).video.hdr is None and probe(GRID_CLIP).video.warnings == []
    with VideoReader(clip, rgb=True) as reader:
        assert not reader.stored_geometry  # insert mode must not pass the HDR frames through
        frames = np.stack(list(reader))
    with VideoReader(GRID_CLIP, rgb=True) as reader:
        reference = np.stack([frame for _, frame in zip(range(len(frames)), reader)])
    assert frames.shape == reference.shape == (12, 288, 360, 3)
    assert psnr(reference, frames) > 24
    saturation = [float(np.mean(np.ptp(x, axis=-1))) for x in (reference, frames)]
    assert saturation[1] > 0.9 * saturation[0]


def test_hdr_reader_keeps_timing_and_stops_early(tmp_path):
    clip = hdr_clip(tmp_path / "hlg.mov", "arib-std-b67")
    with VideoReader(clip, start=0.2, fps=50) as reader:  # seeking and rate conversion as for any video
        frames = list(reader)
    assert len(frames) == reader.frame_count == round((0.48 - 0.2) * 50) and frames[0].shape == (288, 360, 3)
    with VideoReader(clip) as reader:
        first = next(iter(reader))  # leaving early ends the ffmpeg process without hanging
    assert first.dtype == np.uint8
    ffmpeg("-display_rotation", "90", "-i", clip, "-c", "copy", tmp_path / "portrait.mov")  # a phone held upright
    with VideoReader(tmp_path / "portrait.mov") as reader:
        assert next(iter(reader)).shape == (360, 288, 3) and (reader.width, reader.height) == (288, 360)


@pytest.mark.parametrize("binary, message", [("missing", "cannot be run"), ("python", "failed")])
def test_hdr_without_a_working_ffmpeg_binary_is_a_user_error(tmp_path, monkeypatch, binary, message):
    clip = hdr_clip(tmp_path / "pq.mov", "smpte2084", frames=3)
    # a misconfigured IMAGEIO_FFMPEG_EXE: a path to nothing, or a program that is not ffmpeg
    monkeypatch.setenv("IMAGEIO_FFMPEG_EXE", str(tmp_path / "ffmpeg") if binary == "missing" else sys.executable)
    with VideoReader(clip) as reader, pytest.raises(UserError, match=f"HDR footage.*{message}.*SDR BT.709"):
        list(reader)
