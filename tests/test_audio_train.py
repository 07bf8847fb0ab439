"""Training-side pieces of the audio stage: perturbed copies, the acoustic model's evaluation, adaptation."""

from __future__ import annotations

import numpy as np
import pytest

from rewrite.audio.acoustic import AcousticModel, mllr_adapt_means
from rewrite.audio.features import features
from tools.train import Perturbation, Span, perturb, scale_spans, speech_power
from rewrite.media import load_audio
from rewrite.resources import sample_dir

SR = 16000


@pytest.fixture(scope="module")
def wave() -> np.ndarray:
    return load_audio(sample_dir() / "grid_s1" / "video" / "bbaf2n.mp4")


def test_speed_perturbation_shortens_and_noise_has_the_requested_snr(wave):
    fast = perturb(wave, Perturbation(speed=1.1))
    assert fast.size == pytest.approx(wave.size / 1.1, abs=2)
    for slope in (0.0, 2.0):
        noisy = perturb(wave, Perturbation(snr_db=10.0, noise_slope=slope, seed=3))
        noise = noisy - wave
        assert 10 * np.log10(speech_power(wave) / np.mean(noise ** 2)) == pytest.approx(10.0, abs=0.2)
    spectrum = np.abs(np.fft.rfft(perturb(wave, Perturbation(snr_db=0.0, noise_slope=2.0, seed=3)) - wave)) ** 2
    freqs = np.fft.rfftfreq(wave.size, 1 / SR)
    assert spectrum[(freqs > 100) & (freqs < 200)].mean() > 100 * spectrum[(freqs > 4000) & (freqs < 8000)].mean()
    # the same perturbation gives the same audio (training is reproducible)
    assert np.array_equal(perturb(wave, Perturbation(1.1, 15.0, 1.0, 7)), perturb(wave, Perturbation(1.1, 15.0, 1.0, 7)))


def test_spans_follow_the_speed_change():
    spans = [Span("sil", 0, 50, (("sil",),)), Span("bin", 50, 80, (("B", "IH", "N"),)), Span("sil", 80, 110, (("sil",),))]
    fast = scale_spans(spans, 1.1, n_frames=100)
    assert [(s.start, s.end) for s in fast] == [(0, 45), (45, 73), (73, 100)]
    assert fast[1].pronunciations == spans[1].pronunciations


def test_log_likelihoods_skip_unused_components_exactly(wave):
    """States with fewer components than the widest (weight 0) score as the dense mixture does."""
    rng = np.random.default_rng(0)
    s, k, d = 6, 4, 39
    weights = rng.uniform(0.1, 1.0, (s, k))
    weights[2, 1:] = 0.0
    weights[4, 3] = 0.0
    weights /= weights.sum(axis=1, keepdims=True)
    model = AcousticModel(("AA", "sil"), rng.standard_normal((s, k, d)), rng.uniform(0.5, 2.0, (s, k, d)),
                          weights, np.full(s, 0.5))
    x = features(wave)[:200]
    got = model.log_likelihoods(x)
    comp = (-0.5 * (((x[:, None, None] - model.means[None]) ** 2 / model.variances[None]).sum(axis=3)
                    + np.log(2 * np.pi * model.variances).sum(axis=2)[None]))
    with np.errstate(divide="ignore"):
        comp += np.log(weights)[None]
    top = comp.max(axis=2)
    dense = top + np.log(np.exp(comp - top[..., None]).sum(axis=2))
    assert np.allclose(got, dense, atol=1e-3)


def test_mllr_recovers_a_shifted_speaker():
    """Frames drawn from the model's own Gaussians, moved by an affine map: MLLR maps the means there."""
    rng = np.random.default_rng(1)
    s, k, d = 9, 2, 3
    model = AcousticModel(("AA", "B", "sil"), rng.standard_normal((s, k, d)) * 3, np.full((s, k, d), 0.05),
                          np.full((s, k), 0.5), np.full(s, 0.5))
    a, b = np.array([[1.1, 0.1, 0.0], [0.0, 0.9, 0.0], [0.0, 0.0, 1.0]]), np.array([0.5, -0.3, 0.2])
    path = np.repeat(np.arange(s), 400)
    comps = rng.integers(0, k, path.size)
    x = model.means[path, comps] + rng.normal(0, np.sqrt(0.05), (path.size, d))
    x = x @ a.T + b
    adapted = mllr_adapt_means(model, x, path, [np.arange(s)], prior=1.0)
    assert np.allclose(adapted.means, model.means @ a.T + b, atol=0.05)
    assert np.array_equal(adapted.variances, model.variances)  # MLLR moves means only
