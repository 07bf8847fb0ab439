"""Clip selection on a real subject: exact reproduction, fallbacks, D_s values."""

from __future__ import annotations

import numpy as np
import pytest
from support import SAMPLE_SUBJECT_CLIPS, sample_text, sample_video

from rewrite.audio import segment
from rewrite.audio.segmentation import Interval, Segmentation
from rewrite.errors import NoSpeechError
from rewrite.select import (CONSENSUS_CLIPS, CONSENSUS_MARGIN, DEFAULT_ALPHA, DEFAULT_BETA, EXACT_CONTEXT, EXACT_RUN,
                            _CandidateFinder, centre_seconds, consensus_distance, consensus_members, evaluate,
                            lip_shape_distance, overlap_vectors, same_speech, select, stretch)
from rewrite.subject.clips import contexts, phone_timeline
from rewrite.subject.visemes import VISEME_OF, context_distance

HELD_OUT = "bbaf2n"  # "bin blue at f two now": never in the subject


@pytest.fixture(scope="module")
def held_out():
    return segment(sample_video(HELD_OUT), sample_text(HELD_OUT))


@pytest.mark.parametrize("alpha", [0.5, DEFAULT_ALPHA])
def test_a_sentence_of_the_subject_is_reproduced_by_its_own_clips(subject, alpha):
    video = 2  # lbaq5s "lay blue at q five soon", a sentence no other clip of the subject says
    seg = subject.segmentation(video)
    chosen = select(subject, seg, alpha=alpha)
    rows = np.flatnonzero(subject.clips.video == video)
    assert np.array_equal(chosen.clips, rows)
    assert not chosen.fallback.any() and chosen.available.all()
    assert np.all(chosen.d_p == 0) and np.allclose(chosen.d_s, 0) and np.allclose(chosen.d_t, 0, atol=1e-5)
    # and the consensus term: the footage of this very speech is its own consensus (EXACT_RUN)
    assert np.allclose(chosen.d_c, 0) and chosen.cost == pytest.approx(0.0, abs=1e-6)


def test_without_continuity_each_position_costs_no_more_than_the_own_clip(subject):
    # alpha = 1: positions are independent, and another rendition of the same context may tie with
    # the sentence's own clip (the consensus of two renditions lies half-way between them: "soon"'s
    # UW-N-sil here), so only optimality is defined, not which of the tied clips wins
    video = 2
    seg = subject.segmentation(video)
    rows = np.flatnonzero(subject.clips.video == video)
    chosen, own = select(subject, seg, alpha=1.0), evaluate(subject, seg, rows, alpha=1.0)
    per_clip = [s.d_p + s.beta * s.d_t + s.gamma * s.d_c for s in (chosen, own)]
    assert np.all(per_clip[0] <= per_clip[1] + 1e-6)
    assert np.all(chosen.d_p == 0) and not chosen.fallback.any()
    # without the consensus term the own clips cost nothing (D_p = D_t = 0), so the choice does not
    # either: the same contexts said as long (bbbm1s's "soon" has the same final N)
    exact = select(subject, seg, alpha=1.0, gamma=0.0)
    assert exact.cost == pytest.approx(0.0, abs=1e-6) and np.all(exact.d_p == 0)
    assert np.allclose(exact.d_t, 0, atol=1e-5)


def test_the_same_audio_segmented_again_gives_the_same_clips(subject):
    clip = SAMPLE_SUBJECT_CLIPS[4]
    seg = segment(sample_video(clip), sample_text(clip))
    # the recording's own clips run on as a whole (D_s = 0); with the default alpha other renditions
    # of the same contexts may be more typical (D_c) at the start and end
    chosen = select(subject, seg, alpha=0.5)
    assert np.all(subject.clips.video[chosen.clips] == 4)
    assert np.mean(subject.clips.video[select(subject, seg).clips] == 4) > 0.75


def test_missing_triphones_fall_back_to_the_closest_clip(subject, held_out):
    chosen = select(subject, held_out, alpha=1.0, beta=0.0, gamma=0.0)  # the paper's D_p alone
    names = chosen.timeline.names
    have = {subject.clips.name(i) for i in np.flatnonzero(subject.clips.usable)}
    assert np.array_equal(chosen.available, [n in have for n in names])
    assert (~chosen.available).any(), "the held-out sentence has triphones this small subject lacks"
    assert np.all(chosen.fallback[~chosen.available])
    chosen_names = [subject.clips.name(c) for c in chosen.clips]
    assert np.array_equal(chosen.fallback, [a != b for a, b in zip(chosen_names, names)])
    # D_p only: every choice is a clip of least D_p among the usable ones
    pool = np.flatnonzero(subject.clips.usable)
    for t in range(len(chosen)):
        best = context_distance(subject.clips.phones[pool], chosen.contexts[t]).min()
        assert chosen.d_p[t] == pytest.approx(best)
    # where the centre phoneme exists, a fallback keeps it (or at least its viseme class)
    centres = {n.split("-")[1] for n in have}
    for t in np.flatnonzero(chosen.fallback):
        want, got = names[t].split("-")[1], chosen_names[t].split("-")[1]
        if want in centres:
            assert VISEME_OF[got] == VISEME_OF[want], (names[t], chosen_names[t])


def test_full_selection_costs_no_more_than_d_p_only(subject, held_out):
    full = select(subject, held_out, alpha=0.5)
    d_p_only = evaluate(subject, held_out, select(subject, held_out, alpha=1.0).clips, alpha=0.5)
    assert full.cost <= d_p_only.cost + 1e-6
    again = evaluate(subject, held_out, full.clips, alpha=0.5)
    for name in ("d_p", "d_s", "d_t", "d_c"):
        assert np.allclose(getattr(again, name), getattr(full, name)), name
    assert np.all(full.d_t >= 0) and full.d_t.max() > 0
    assert not np.any(subject.clips.usable[full.clips] == 0)


def per_clip_ranking(subject, target: np.ndarray, duration: float) -> np.ndarray:
    """Every usable clip by ``D_p + beta * D_t`` (ties in table order), computed clip by clip."""
    pool = np.flatnonzero(subject.clips.usable)
    cost = (context_distance(subject.clips.phones[pool], target)
            + DEFAULT_BETA * stretch(centre_seconds(subject)[pool], duration))
    return pool[np.lexsort((pool, cost))]


@pytest.mark.parametrize("k", [1, 8, 64])
def test_candidates_are_the_usable_clips_of_least_per_clip_cost(subject, held_out, k):
    """The finder ranks contexts, not clips, and stops at a D_p bound: it must still give exactly
    the k best clips."""
    timeline = phone_timeline(held_out)
    targets, durations = contexts(timeline.labels), np.diff(timeline.bounds)
    finder = _CandidateFinder(subject, k, DEFAULT_BETA)
    for t in range(len(targets)):
        expected = per_clip_ranking(subject, targets[t], durations[t])[:k]
        assert np.array_equal(finder.best(targets[t], durations[t]), expected), t


@pytest.mark.parametrize(("clips", "margin"), [(CONSENSUS_CLIPS, CONSENSUS_MARGIN), (8, CONSENSUS_MARGIN), (CONSENSUS_CLIPS, 1.0)])
def test_consensus_term_is_the_distance_to_the_mean_of_the_best_fit_class(subject, held_out, clips, margin):
    """The consensus is the mean of those of the ``clips`` best-ranked clips whose D_p is within
    ``margin`` of the best D_p (``margin=1``: all of them); this sentence is not the subject's, so
    no rendition is footage of its speech (:func:`same_speech`), not even where the subject has
    the exact five phones."""
    chosen = select(subject, held_out, consensus=clips, margin=margin)
    timeline = phone_timeline(held_out)
    durations = np.diff(timeline.bounds)
    centre = subject.clips.lip[:, 1] / subject.lip_scale  # the centre phone's lip samples, lip-scale units
    for t in range(len(chosen)):
        ranked = per_clip_ranking(subject, chosen.contexts[t], durations[t])[:clips]
        d_p = context_distance(subject.clips.phones[ranked], chosen.contexts[t])
        members = d_p <= d_p.min() + margin + 1e-6
        consensus = centre[ranked[members]].mean(axis=0)
        expected = np.sqrt(np.mean(np.sum((centre[chosen.clips[t]] - consensus) ** 2, axis=1)))
        assert chosen.d_c[t] == pytest.approx(expected, rel=1e-4, abs=1e-6), t
    assert chosen.d_c.max() > 0.1  # the chosen renditions are not all the typical one
    samples = np.random.default_rng(0).normal(size=(5, 4, 4))
    assert np.allclose(consensus_distance(samples, samples), 0)
    assert consensus_distance(samples[0], samples[0] + [0.0, 3.0, 0.0, 4.0]) == pytest.approx(5.0)


def test_the_consensus_of_a_position_uses_only_its_best_fit_class(subject, held_out):
    """On this 32-clip subject the 32 best-ranked clips of most positions include clips of other
    contexts; they must not enter the consensus (they pull it towards a generic mouth)."""
    timeline = phone_timeline(held_out)
    targets, durations = contexts(timeline.labels), np.diff(timeline.bounds)
    mixed = 0
    for t in range(len(targets)):
        ranked = per_clip_ranking(subject, targets[t], durations[t])[:CONSENSUS_CLIPS]
        d_p = context_distance(subject.clips.phones[ranked], targets[t])
        members = consensus_members(ranked, d_p, CONSENSUS_CLIPS, CONSENSUS_MARGIN)
        member_d_p = context_distance(subject.clips.phones[members], targets[t])
        assert ranked[np.argmin(d_p)] in members and member_d_p.max() <= d_p.min() + CONSENSUS_MARGIN + 1e-6, t
        assert np.array_equal(members, ranked[d_p <= d_p.min() + CONSENSUS_MARGIN + 1e-6]), t
        exact = d_p <= EXACT_CONTEXT  # the footage of this very speech alone, when there is any
        same = np.zeros(len(ranked), dtype=bool)
        same[:3] = exact[:3]
        expected = ranked[same] if same.any() else ranked[d_p <= d_p.min() + CONSENSUS_MARGIN + 1e-6]
        assert np.array_equal(consensus_members(ranked, d_p, CONSENSUS_CLIPS, CONSENSUS_MARGIN, same), expected), t
        mixed += len(members) < len(ranked)
    assert mixed > len(targets) // 2
    # and the selection's D_c is measured against that consensus, not against all 32
    wide = select(subject, held_out, margin=1.0)
    narrow = select(subject, held_out)
    assert not np.allclose(evaluate(subject, held_out, narrow.clips, margin=1.0).d_c, narrow.d_c)
    assert np.allclose(evaluate(subject, held_out, wide.clips, margin=1.0).d_c, wide.d_c)


def same_speech_by_hand(subject, target, t, clip, run):
    """Whether ``clip``'s footage says ``min(T, run)`` consecutive contexts of the target, ``t``'s among them."""
    table = subject.clips

    def says(step):
        other = clip + step
        return (0 <= t + step < len(target) and 0 <= other < len(table) and table.video[other] == table.video[clip]
                and np.array_equal(table.phones[other], target[t + step]))

    if not says(0):
        return False
    left = next(k for k in range(1, len(target) + 1) if not says(-k)) - 1
    right = next(k for k in range(1, len(target) + 1) if not says(k)) - 1
    return left + 1 + right >= min(len(target), run)


def test_dubbed_with_its_own_audio_every_rendition_is_its_own_consensus(subject, held_out):
    """Its own audio: the footage says the whole sentence, so at every position its own rendition
    alone is the consensus (D_c = 0); other renditions of the same five phones (other sentences)
    are not (they are with ``exact_run=1``, the rule of d14d3b0), nor is a held-out sentence's."""
    seg = subject.segmentation(2)
    rows = np.flatnonzero(subject.clips.video == 2)
    target = contexts(phone_timeline(seg).labels)
    own = evaluate(subject, seg, rows)
    assert np.all(own.d_p == 0) and np.allclose(own.d_c, 0)
    assert not np.allclose(evaluate(subject, seg, rows, exact_run=1).d_c, 0)  # "soon"'s UW-N-sil, said twice
    assert not np.allclose(evaluate(subject, seg, rows, exact_run=None).d_c, own.d_c)  # the fit class
    phones = subject.clips.phones
    for speech, run in ((target, EXACT_RUN), (target, 3), (contexts(phone_timeline(held_out).labels), 3)):
        for t in range(len(speech)):
            clips = np.flatnonzero(np.all(phones == speech[t], axis=1))
            same = same_speech(phones, subject.clips.video, clips, np.ones(len(clips), bool), speech, t, run)
            assert same.tolist() == [same_speech_by_hand(subject, speech, t, c, run) for c in clips], (run, t)
            assert speech is not target or rows[t] in clips[same]
    held = contexts(phone_timeline(held_out).labels)
    assert not any(same_speech(phones, subject.clips.video, np.arange(len(phones)), np.ones(len(phones), bool),
                               held, t, EXACT_RUN).any() for t in range(len(held)))


def test_the_consensus_term_picks_typical_renditions(subject, held_out):
    """Raising gamma (per-clip cost alone) lowers D_c and never at a smaller total per-clip cost."""
    plain = select(subject, held_out, alpha=1.0, gamma=0.0)
    typical = select(subject, held_out, alpha=1.0, gamma=1.0)
    assert typical.d_c.sum() < plain.d_c.sum()
    assert (typical.d_p + typical.beta * typical.d_t).sum() >= (plain.d_p + plain.beta * plain.d_t).sum() - 1e-6


def test_lip_shape_distance_values(subject):
    lips = subject.clips.lip / subject.lip_scale
    rows = np.flatnonzero(subject.clips.video == 0)[3:6]
    weights = np.array([0.25, 0.75])
    right = overlap_vectors(lips[rows], "right", weights)
    left = overlap_vectors(lips[rows], "left", weights)
    d = lip_shape_distance(right, left)
    # a clip and its natural successor show the same frames where they overlap
    assert d[0, 1] == pytest.approx(0, abs=1e-5) and d[1, 2] == pytest.approx(0, abs=1e-5)
    # otherwise: root of the duration-weighted mean squared lip-vector distance, sample by sample
    a, b = lips[rows[0], 1:3], lips[rows[2], 0:2]
    expected = np.sqrt(np.sum(weights * np.mean(np.sum((a - b) ** 2, axis=-1), axis=-1)))
    assert d[0, 2] == pytest.approx(expected, rel=1e-4) and d[0, 2] > 0.05


def test_bad_arguments(subject):
    with pytest.raises(NoSpeechError):
        select(subject, Segmentation([], [], 0.0))
    with pytest.raises(ValueError, match="alpha"):
        select(subject, Segmentation([], [Interval("sil", 0, 1)], 1.0), alpha=1.5)
    silence = Segmentation([], [Interval("sil", 0, 1)], 1.0)
    for bad in ({"consensus": 0}, {"candidates": 0}, {"beta": -0.1}, {"gamma": -1.0}, {"margin": float("nan")}):
        name = next(iter(bad))
        with pytest.raises(ValueError, match=name):
            select(subject, silence, **bad)
        with pytest.raises(ValueError, match=name):
            evaluate(subject, silence, np.zeros(3, dtype=np.int64), **bad)


def test_a_clip_and_its_natural_successor_have_no_lip_shape_distance(subject):
    successor = subject.clips.successors()
    clips = np.flatnonzero(successor >= 0)
    lips = subject.clips.lip / subject.lip_scale
    weights = np.array([0.3, 0.7])
    previous = overlap_vectors(lips[clips], "right", weights)
    following = overlap_vectors(lips[successor[clips]], "left", weights)
    distances = lip_shape_distance(previous, following)
    assert np.abs(np.diagonal(distances)).max() < 1e-5   # the same frames seen from both clips
    assert np.median(distances) > 0.5                     # other pairs differ


def test_silence_only_audio_selects_a_resting_mouth(subject):
    chosen = select(subject, Segmentation([], [Interval("sil", 0.0, 2.0)], 2.0))
    assert len(chosen) == 1 and subject.clips.name(int(chosen.clips[0])).split("-")[1] == "sil"
    assert len(phone_timeline(Segmentation([], [], 2.0))) == 1
