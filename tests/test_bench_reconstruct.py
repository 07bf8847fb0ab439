"""The reconstruction benchmark's mouth-image cache on the sample subject: the same images and the
same cross-fade mismatch as decoding every time, within its memory budget."""

from __future__ import annotations

import numpy as np

from bench.reconstruct import MouthCache, crossfade_mismatch, without_video
from rewrite.select import select
from rewrite.timing import plan


def test_cache_returns_the_decoded_images_and_stays_within_its_budget(subject):
    last = len(subject.frames) - 1
    frames = np.array([[5, 80, 5, last], [last, 81, 4, 80]])  # repeats, two videos, out of order
    expected = subject.mouth_images(frames)
    one_image = expected[0, 0].nbytes
    cache = MouthCache(subject, max_bytes=2 * one_image)
    assert np.array_equal(cache.images(frames), expected)  # more frames than fit: still all returned
    assert len(cache._images) == 2 and cache._bytes <= 2 * one_image
    assert (cache.hits, cache.misses) == (0, 5)
    assert np.array_equal(cache.images(frames[1]), expected[1])
    assert cache.hits == 2  # the two most recent (81 and the last frame) were kept
    assert np.array_equal(MouthCache(subject, max_bytes=0).images(frames[:, :1]), expected[:, :1])


def test_crossfade_mismatch_is_the_same_with_and_without_the_cache(subject):
    segmentation = subject.segmentation(0)
    target = without_video(subject, 0)
    mouth_plan = plan(target, select(target, segmentation), segmentation, subject.videos[0].fps)
    assert (mouth_plan.weights[:, 2:].sum(axis=1) > 0).any()  # there are cross-fades to score
    uncached = crossfade_mismatch(MouthCache(subject, max_bytes=0), mouth_plan)
    cache = MouthCache(subject)
    assert crossfade_mismatch(cache, mouth_plan) == uncached > 0
    assert crossfade_mismatch(cache, mouth_plan) == uncached and cache.misses == cache.hits
