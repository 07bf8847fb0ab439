"""Subject format version 3 on real footage: the frame table serves every face track, and subjects
of format versions 1 (face tracks only per video) and 2 (mouths as 176x112 images, no mouth store)
are refused with a clear error and upgraded by a re-index, by ``rewrite subject reindex``, by the subject cache of ``rewrite run`` and, in place,
by ``dub`` (``load_or_upgrade``), which the service's stored subjects need."""

from __future__ import annotations

import json
import shutil
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from support import SAMPLE_SUBJECT_CLIPS, sample_text, sample_video, with_version

from rewrite.cli import main
from rewrite.errors import SubjectError, UserError
from rewrite.face import MOUTH_SIZE, FaceTrack
from rewrite.pipeline import cached_subject, dub, subject_cache_key
from rewrite.subject import VERSION, Subject, build, load_or_upgrade, reindex

TRACK_FIELDS = ("present", "status", "landmarks", "to_reference", "lip", "score")


def as_version_1(directory: Path) -> Path:
    """Turn a subject directory into the layout format version 1 had: no landmark file, no
    transforms or scores in the index, no ``landmarks`` key in the manifest."""
    manifest_path = directory / "subject.json"
    manifest = json.loads(manifest_path.read_text())
    (directory / manifest.pop("landmarks")).unlink()
    index = directory / manifest["index"]
    with np.load(index) as data:
        arrays = {k: data[k] for k in data.files if k not in ("frame_to_reference", "frame_score")}
    with open(index, "wb") as f:
        np.savez(f, **arrays)
    manifest["version"] = 1
    manifest_path.write_text(json.dumps(manifest))
    return directory


def as_version_2(directory: Path) -> Path:
    """Turn a subject directory into the layout format version 2 had: mouths as 176x112 ``.npy``
    images in reference space, no mouth store."""
    subject = Subject.load(directory)
    manifest_path = directory / "subject.json"
    manifest = json.loads(manifest_path.read_text())
    for record in manifest["videos"]:
        store = directory / record["mouths"]
        np.save(directory / "mouths" / f"{record['id']}.npy",
                subject.mouth_images(record["offset"] + np.arange(record["frames"])))
        store.unlink()
        store.with_suffix(".npz").unlink()
        record["mouths"] = f"mouths/{record['id']}.npy"
    manifest.pop("mouth_store")
    manifest.update(version=2, mouth_shape=[MOUTH_SIZE[1], MOUTH_SIZE[0], 3])
    manifest_path.write_text(json.dumps(manifest))
    return directory


def assert_same_tables(a: Subject, b: Subject) -> None:
    for table in ("frames", "clips"):
        for name, column in vars(getattr(a, table)).items():
            assert np.array_equal(column, getattr(getattr(b, table), name)), (table, name)
    assert np.array_equal(a.landmarks, b.landmarks)


def test_tracks_come_from_the_frame_table_as_stored(sample_subject_dir, subject, tmp_path):
    assert subject.landmarks.shape == (len(subject.frames), 468, 2) and isinstance(subject.landmarks, np.memmap)
    for v, video in enumerate(subject.videos):
        stored, served = FaceTrack.load(sample_subject_dir / video.track), subject.track(v)
        assert (served.fps, served.width, served.height) == (stored.fps, stored.width, stored.height)
        for name in TRACK_FIELDS:  # the index is made from the stored track: a re-index changes nothing
            assert getattr(served, name).dtype == getattr(stored, name).dtype, name
            assert np.array_equal(getattr(served, name), getattr(stored, name)), name
    # no per-video track file is read: a copy without them serves the same tracks
    copy = tmp_path / "no-tracks"
    shutil.copytree(sample_subject_dir, copy, ignore=shutil.ignore_patterns("tracks", "footage", "mouths"))
    last = len(subject.videos) - 1
    assert np.array_equal(Subject.load(copy).track(last).landmarks, subject.track(last).landmarks)


def test_a_version_1_subject_says_to_reindex_and_reindex_upgrades_it(sample_subject_dir, subject, tmp_path, capsys):
    old = as_version_1(shutil.copytree(sample_subject_dir, tmp_path / "old"))
    with pytest.raises(SubjectError, match=f"version 1 .*'rewrite subject reindex {old}'") as caught:
        Subject.load(old)
    assert isinstance(caught.value, UserError)
    assert main(["subject", "report", str(old)]) == 2
    assert f"rewrite subject reindex {old}" in capsys.readouterr().err

    assert main(["-q", "subject", "reindex", str(old)]) == 0
    assert capsys.readouterr().out.strip() == str(old)
    manifest = json.loads((old / "subject.json").read_text())
    assert manifest["version"] == VERSION and manifest["generation"] == subject.generation + 1
    assert not (old / f"index-{subject.generation:04d}.npz").exists()
    assert_same_tables(Subject.load(old), subject)


def test_reindex_without_a_face_track_is_a_clear_error(sample_subject_dir, tmp_path):
    old = as_version_1(shutil.copytree(sample_subject_dir, tmp_path / "old", ignore=shutil.ignore_patterns("footage")))
    (old / "tracks" / f"{SAMPLE_SUBJECT_CLIPS[1]}.npz").unlink()
    with pytest.raises(SubjectError, match=f"{SAMPLE_SUBJECT_CLIPS[1]}.npz: the subject's face track is missing.*rebuild"):
        reindex(old)
    assert json.loads((old / "subject.json").read_text())["version"] == 1  # left as it was


def test_a_missing_landmark_file_says_to_reindex(sample_subject_dir, subject, tmp_path):
    copy = shutil.copytree(sample_subject_dir, tmp_path / "copy", ignore=shutil.ignore_patterns("footage"))
    (copy / subject.landmarks_file).unlink()
    with pytest.raises(SubjectError, match=f"{subject.landmarks_file}: missing or damaged .*'rewrite subject reindex {copy}'"):
        Subject.load(copy)
    assert_same_tables(reindex(copy), subject)


def test_a_file_is_not_a_subject_directory(tmp_path):
    path = tmp_path / "subject.mp4"
    path.write_bytes(b"not a directory")
    with pytest.raises(SubjectError, match="is a file, not a subject directory"):
        Subject.load(path)
    with pytest.raises(SubjectError, match="is a file, not a subject directory"):
        reindex(path)


def test_the_run_cache_rebuilds_an_entry_that_does_not_load(sample_subject_dir, sample_subject_sources, subject,
                                                            tmp_path):
    # the key holds the format version, so an old release's entry is never found under a new key;
    # what can be found is an entry that no longer loads (here: one in the old layout)
    videos, texts = sample_subject_sources
    cache = tmp_path / "cache"
    entry = cache / subject_cache_key(videos, texts)
    as_version_1(shutil.copytree(sample_subject_dir, entry))
    assert cached_subject(videos, texts, cache_dir=cache) == entry
    rebuilt = Subject.load(entry)
    assert json.loads((entry / "subject.json").read_text())["version"] == VERSION
    assert np.array_equal(rebuilt.clips.phones, subject.clips.phones)
    assert [p.name for p in cache.iterdir()] == [entry.name]


def test_a_version_1_subject_is_upgraded_once_by_concurrent_loads(sample_subject_dir, subject, tmp_path):
    old = as_version_1(shutil.copytree(sample_subject_dir, tmp_path / "old", ignore=shutil.ignore_patterns("footage")))
    with ThreadPoolExecutor(3) as pool:  # three workers picking up jobs on the same old subject
        loaded = list(pool.map(lambda _: load_or_upgrade(old), range(3)))
    assert {s.generation for s in loaded} == {subject.generation + 1}  # one re-index, not three
    for each in loaded:
        assert_same_tables(each, subject)
    assert load_or_upgrade(old).generation == subject.generation + 1  # current: left alone


def test_dub_upgrades_a_version_1_subject_in_place(sample_subject_dir, tmp_path):
    old = as_version_1(shutil.copytree(sample_subject_dir, tmp_path / "old"))  # with footage: the background
    result = dub(old, sample_video("bgan4n"), tmp_path / "out.mp4", transcript=sample_text("bgan4n"))
    assert result.video.is_file()
    assert json.loads((old / "subject.json").read_text())["version"] == VERSION


def test_a_version_2_subject_gets_its_mouth_store_from_the_footage(sample_subject_dir, subject, tmp_path):
    old = as_version_2(shutil.copytree(sample_subject_dir, tmp_path / "old"))
    with pytest.raises(SubjectError, match=f"version 2 .*'rewrite subject reindex {old}'"):
        Subject.load(old)
    upgraded = load_or_upgrade(old)
    assert_same_tables(upgraded, subject)
    assert not list((old / "mouths").glob("*.npy"))  # the old images are gone, the store replaces them
    frames = np.array([5, subject.videos[-1].offset + 20])
    (a, b), (c, d) = upgraded.mouth_crops(frames)[0], subject.mouth_crops(frames)[0]
    assert np.array_equal(a, c) and np.array_equal(b, d)


def test_a_version_2_subject_without_footage_says_to_rebuild(sample_subject_dir, tmp_path):
    old = as_version_2(shutil.copytree(sample_subject_dir, tmp_path / "old"))
    shutil.rmtree(old / "footage")
    with pytest.raises(SubjectError, match="version 2 to 3: .*footage copy is missing.*rewrite subject build"):
        load_or_upgrade(old)
    assert json.loads((old / "subject.json").read_text())["version"] == 2  # left as it was
    assert not list((old / "mouths").glob("*.mp4"))


def test_a_newer_subject_version_is_refused_not_upgraded(sample_subject_dir, tmp_path):
    newer = shutil.copytree(sample_subject_dir, tmp_path / "newer", ignore=shutil.ignore_patterns("footage"))
    manifest = with_version(newer, VERSION + 1)
    with pytest.raises(SubjectError, match=f"version {VERSION + 1} is not supported"):
        load_or_upgrade(newer)
    assert json.loads((newer / "subject.json").read_text()) == manifest


def test_concurrent_reindexes_take_turns(sample_subject_dir, subject, tmp_path):
    copy = shutil.copytree(sample_subject_dir, tmp_path / "copy", ignore=shutil.ignore_patterns("footage"))
    with ThreadPoolExecutor(2) as pool:  # at once they would write the same temporary files
        done = list(pool.map(lambda _: reindex(copy), range(2)))
    assert sorted(s.generation for s in done) == [subject.generation + 1, subject.generation + 2]
    assert_same_tables(Subject.load(copy), subject)
    assert not list(copy.glob("*.tmp")) and not list(copy.glob(".*.partial*"))
    assert len(list(copy.glob("index-*.npz"))) == 1


def test_an_append_and_a_reindex_of_one_subject_take_turns(sample_subject_dir, subject, tmp_path):
    copy = shutil.copytree(sample_subject_dir, tmp_path / "copy")
    new = "bgan4n"  # a held-out clip, not in the subject yet
    with ThreadPoolExecutor(2) as pool:  # the append re-indexes too: at once one would overwrite the other
        appending = pool.submit(build, [sample_video(new)], copy, transcripts=[sample_text(new)], append=True, workers=1)
        reindexing = pool.submit(reindex, copy)
        done = [appending.result(), reindexing.result()]
    assert sorted(s.generation for s in done) == [subject.generation + 1, subject.generation + 2]
    final = Subject.load(copy)
    assert final.generation == subject.generation + 2 and new in [v.id for v in final.videos]
    assert len(final.clips) > len(subject.clips)
    assert len(list(copy.glob("index-*.npz"))) == 1 and not list(copy.glob(".*.partial*"))
