"""The reconstruction benchmark on the sample subject: its mouth-image cache gives the same images
and the same cross-fade mismatch as decoding every time, within its memory budget; its variants
(``--variants``) are the shipped scores with one rule undone."""

from __future__ import annotations

import numpy as np

from bench.reconstruct import (VARIANTS, Bench, MouthCache, chosen_variant, crossfade_mismatch, leave_one_out_targets,
                               variant_comparison, without_video)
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


def test_variants_score_the_shipped_code_with_one_rule_undone(subject):
    targets = leave_one_out_targets(subject, 3)
    bench = Bench(subject, paper_alpha=1.0)
    results = variant_comparison(bench, targets[:2], targets[2:])
    assert list(results) == list(VARIANTS) and all(len(r["validation"]) == 2 and len(r["test"]) == 1 for r in results.values())
    assert results["shipped"]["test"][0] == bench.score("full", targets[2])
    # the same selection, cross-fades never cut: at least the double mouth the cut removed
    for split in ("validation", "test"):
        for shipped, uncut in zip(results["shipped"][split], results["no registered cut"][split]):
            assert uncut["xfade"] >= shipped["xfade"]
    assert any(u["xfade"] > s["xfade"] for u, s in zip(results["no registered cut"]["validation"], results["shipped"]["validation"]))
    best, chosen, se = chosen_variant(results)
    assert best in VARIANTS and chosen in (best, "shipped") and se[best] == 0
