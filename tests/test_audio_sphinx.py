"""The Sphinx model path: our front end against Sphinx's own features, the model files read,
and forced alignment against PocketSphinx's alignment of the same recording."""

from pathlib import Path

import numpy as np
import pytest

from rewrite.audio import align, segment, sphinx_features
from rewrite.audio.lexicon import default_lexicon
from rewrite.audio.sphinx_model import shipped_sphinx_model

DATA = Path(__file__).parent / "data" / "sphinx"

# PocketSphinx 5.1.1's two-pass forced alignment of goforward.raw (bench/align.py's Sphinx class,
# same model files): word (start, end) in seconds.
POCKETSPHINX_WORDS = [("go", 0.46, 0.64), ("forward", 0.64, 1.17), ("ten", 1.17, 1.53), ("meters", 1.53, 2.12)]


@pytest.fixture(scope="module")
def goforward() -> np.ndarray:
    return (np.fromfile(DATA / "goforward.raw", dtype="<i2") / 32768.0).astype(np.float32)


def test_front_end_matches_sphinx_number_for_number(goforward):
    reference = np.fromfile(DATA / "goforward.mfc", dtype="<f4", offset=4).reshape(-1, 13)
    ours = sphinx_features.cepstra(goforward)
    assert ours.shape[0] >= reference.shape[0]
    # the reference holds the frames of the whole windows before the recording's last 13
    np.testing.assert_allclose(ours[:reference.shape[0]], reference, atol=1e-3, rtol=0)


def test_deltas_are_sphinx_1s_c_d_dd():
    cep = np.arange(10.0)[:, None] ** 2 * np.ones((1, 13))
    feats = sphinx_features.deltas_1s_c_d_dd(cep)
    t = 5
    assert feats[t, 13] == cep[t + 2, 0] - cep[t - 2, 0]
    assert feats[t, 26] == (cep[t + 3, 0] - cep[t - 1, 0]) - (cep[t + 1, 0] - cep[t - 3, 0])
    assert feats[0, 13] == cep[2, 0] - cep[0, 0]   # the first frame repeated before the start


def test_model_files_read():
    model = shipped_sphinx_model()
    assert model.n_states == 5126 and model.means.shape == (42, 3, 128, 13)
    weights = np.exp(model.log_weights.astype(np.float64)).sum(axis=2)
    assert np.all((weights > 0.85) & (weights < 1.01))   # 8-bit quantised mixtures sum to ~1
    # a word-internal triphone has its own senones; a missing context falls back to the base phone
    assert model.states_of("AH", "K", "T", "i") != model.states_of("AH")
    assert model.states_of("AH", None, "T", "i") == model.states_of("AH")
    assert model.states_of("sil", "K", "T", "i") == model.states_of("sil")
    # scoring a subset gives the same numbers as scoring all
    feats = np.random.default_rng(0).normal(size=(20, 39)).astype(np.float32)
    subset = np.array([5, 700, 4000])
    np.testing.assert_allclose(model.log_likelihoods(feats, subset), model.log_likelihoods(feats)[:, subset], rtol=1e-5)


def test_senone_scores_are_the_mixtures_of_their_definition(goforward):
    """Each senone's score is the log of its exact mixture, summed over the streams, computed here
    in float64 from the model's means, variances and weights (the kernel's float32 exp and
    matrix products within 1e-3 nats)."""
    model = shipped_sphinx_model()
    feats = sphinx_features.features(goforward)[::25].astype(np.float64)
    senones = np.array([0, 5, 700, 2500, 4000, 5125])
    n_cb, n_feat, n_density, d = model.means.shape
    expected = np.zeros((feats.shape[0], senones.size))
    for j, sen in enumerate(senones):
        book = model.senone_phone[sen]
        for f in range(n_feat):
            x = feats[:, f * d:(f + 1) * d]
            mu, var = model.means[book, f], model.variances[book, f]
            log_dens = -0.5 * ((((x[:, None, :] - mu[None]) ** 2) / var[None]).sum(axis=2)
                               + np.log(2 * np.pi * var).sum(axis=1))
            expected[:, j] += np.logaddexp.reduce(log_dens + model.log_weights[sen, f].astype(np.float64), axis=1)
    np.testing.assert_allclose(model.log_likelihoods(feats, senones), expected, atol=1e-3, rtol=0)


def test_exp_kernel_is_exp_below_each_codebooks_best():
    from rewrite.audio.sphinx_model import _exp_below_top

    dens = np.random.default_rng(1).normal(-60.0, 30.0, size=(3, 128, 50)).astype(np.float32)
    dens[0, 7, 3] = dens[0, :, 3].max() - 200.0   # far below the best: underflows to (almost) 0
    top = np.empty((3, 50), dtype=np.float32)
    expected = np.exp(dens.astype(np.float64) - dens.max(axis=1, keepdims=True))
    _exp_below_top(dens, top)
    np.testing.assert_allclose(dens, expected, rtol=1e-5, atol=1e-37)   # float32 differences: 4e-6 at -70
    assert dens.max(axis=1).min() == 1.0


def test_sphinx_alignment_beam_changes_nothing(goforward, monkeypatch):
    """The Sphinx model's Viterbi beam keeps the exact alignment (here, and on every recording
    measured: docs/decisions/alignment-2026-12-17-sphinx-path-speed.md)."""
    from rewrite.audio.sphinx_model import SphinxModel

    model = shipped_sphinx_model()
    text = default_lexicon().transcribe("go forward ten meters")
    feats = sphinx_features.features(goforward)

    def aligned() -> np.ndarray:
        return align.align_features(model, feats, text.words, [e.pronunciations for e in text.entries]).state_path

    assert np.isfinite(model.alignment_beam)
    beamed = aligned()
    monkeypatch.setattr(SphinxModel, "alignment_beam", np.inf)
    np.testing.assert_array_equal(beamed, aligned())


def test_alignment_matches_pocketsphinx(goforward):
    model = shipped_sphinx_model()
    text = default_lexicon().transcribe("go forward ten meters")
    result = align.align_features(model, sphinx_features.features(goforward), text.words,
                                  [e.pronunciations for e in text.entries])
    assert [w.label for w in result.words] == [w for w, _, _ in POCKETSPHINX_WORDS]
    for ours, (_, start, end) in zip(result.words, POCKETSPHINX_WORDS):
        assert abs(ours.start - start) <= 0.011 and abs(ours.end - end) <= 0.011


def test_segment_with_each_model_choice(goforward):
    for kind in ("sphinx", "auto"):
        seg = segment(goforward, "go forward ten meters", acoustic=kind)
        assert [w.label for w in seg.words] == ["go", "forward", "ten", "meters"]
        assert abs(seg.words[0].start - 0.46) < 0.05


def test_mllr_raises_the_likelihood_of_the_aligned_frames(goforward):
    from rewrite.audio.sphinx_adapt import mllr_adapt

    model = shipped_sphinx_model()
    text = default_lexicon().transcribe("go forward ten meters")
    feats = sphinx_features.features(goforward)
    first = align.align_features(model, feats, text.words, [e.pronunciations for e in text.entries])
    adapted = mllr_adapt(model, feats, first.state_path, prior=200.0)
    assert not np.allclose(adapted.means, model.means) and adapted.means.shape == model.means.shape
    keep = first.state_path >= 0
    states = first.state_path[keep]
    before = model.log_likelihoods(feats[keep], np.unique(states))
    after = adapted.log_likelihoods(feats[keep], np.unique(states))
    column = np.searchsorted(np.unique(states), states)
    rows = np.arange(states.size)
    assert after[rows, column].mean() > before[rows, column].mean()
    again = align.align_features(adapted, feats, text.words, [e.pronunciations for e in text.entries])
    assert [w.label for w in again.words] == text.words


def test_the_sphinx_model_is_tried_only_when_the_gmms_alignment_is_doubtful(goforward):
    """``auto`` keeps the GMMs' first pass on their own speaker's voice (a GRID clip) without
    aligning with the Sphinx model; on another voice (goforward) both align."""
    from rewrite.audio import choice
    from rewrite.media import load_audio
    from rewrite.resources import sample_dir

    sample = sample_dir() / "grid_s1"
    cases = [(load_audio(sample / "video" / "bgan4n.mp4"), (sample / "transcripts" / "bgan4n.txt").read_text(), True),
             (goforward, "go forward ten meters", False)]
    for wave, transcript, settles in cases:
        text = default_lexicon().transcribe(transcript)
        grid, kinds = choice.candidates(wave, "auto")
        assert kinds == ["grid", "sphinx"] and choice.candidate("grid", wave, grid) is grid
        first = align.align_features(grid.model, grid.feats, text.words, [e.pronunciations for e in text.entries],
                                     loglik=grid.loglik)
        assert choice.settled(grid, choice.fit([w.score for w in first.words])) is settles


def test_a_transcript_graph_is_built_once_for_a_model_and_its_adapted_copies(goforward):
    """The first and the adapted pass share one graph (the same states); another model's is its own,
    and the shared graph is the one :func:`align.transcript_graph` builds."""
    from rewrite.audio.adapt import shipped_models

    model = shipped_sphinx_model()
    text = default_lexicon().transcribe("go forward ten meters")
    prons = [e.pronunciations for e in text.entries]
    adapted = model.with_means(model.means + 0.1)
    graph = align._graph(model, prons, recover=True)
    assert align._graph(adapted, prons, recover=True) is graph
    assert align._graph(model, prons, recover=False) is not graph
    assert align._graph(model, prons[:2], recover=True) is not graph
    gmm = shipped_models()["male"]
    assert align._graph(gmm, prons, recover=True) is not align._graph(shipped_models()["female"], prons, recover=True)
    fresh = align.transcript_graph(model, prons, recover=range(len(prons)))
    for name in ("node_state", "pred_ptr", "pred_node", "pred_logp", "init_logp", "final_logp", "node_word"):
        np.testing.assert_array_equal(getattr(graph, name), getattr(fresh, name))


def test_a_recovery_path_that_took_no_recovery_is_the_plain_graphs_alignment(goforward):
    """The GMMs fit goforward's voice poorly (median word score below RECOVER_MIN_SCORE with the
    recovery paths): the male voice's path through the recovery graph takes no skip and no
    garbage, so its one pass stands; the female voice's takes one, so the plain graph is aligned
    after it. Either way the result is the plain graph's alignment."""
    from rewrite.audio.adapt import shipped_models
    from rewrite.audio.features import features

    text = default_lexicon().transcribe("go forward ten meters")
    prons = [e.pronunciations for e in text.entries]
    feats = features(goforward)
    for name in ("male", "female"):
        model = shipped_models()[name]
        both = align.align_features(model, feats, text.words, prons)
        plain = align.align_features(model, feats, text.words, prons, recover=False)
        assert not both.recovery and not plain.recovery
        assert both.phones == plain.phones and both.words == plain.words and both.warnings == plain.warnings
