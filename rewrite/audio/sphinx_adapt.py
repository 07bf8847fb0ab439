"""Speaker adaptation of the Sphinx model to one recording: MLLR of its codebook means.

The Sphinx model's Gaussians sit in 42 codebooks (one per base phone) shared by all senones of
the phone, so adapting them moves every triphone at once. From a first-pass alignment (a senone
per frame) each frame is shared among its senone's codebook Gaussians by their posteriors (the
senone's mixture weights times the densities, per feature stream); one MLLR transform per stream
and class (silence and noise codebooks; speech codebooks) is then estimated from those statistics
with :func:`rewrite.audio.acoustic.mllr_transform`, the same solver as our GMMs', and applied to
every mean of the class (Leggetter & Woodland 1995).
"""

from __future__ import annotations

import numba
import numpy as np

from rewrite.audio.acoustic import apply_mllr, mllr_transform
from rewrite.audio.fastexp import exp_below_max
from rewrite.audio.sphinx_model import SphinxModel

BLOCK_FRAMES = 2000
"""Frames of one codebook whose Gaussian posteriors are held at once."""


def codebook_statistics(model: SphinxModel, feats: np.ndarray, state_path: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Occupancy (n_cb, n_streams, n_density) and first-order sums (..., dims) of every Gaussian."""
    n_cb, n_feat, n_density, d = model.means.shape
    occupancy = np.zeros((n_cb, n_feat, n_density))
    sums = np.zeros((n_cb, n_feat, n_density, d))
    keep = state_path >= 0
    x_all = np.asarray(feats, dtype=np.float32)[keep]
    senones = state_path[keep]
    books = model.senone_phone[senones]
    for book in np.unique(books):
        rows = np.flatnonzero(books == book)
        for start in range(0, rows.size, BLOCK_FRAMES):   # bounded temporaries on long audio
            block = rows[start:start + BLOCK_FRAMES]
            _accumulate(model, book, x_all[block], senones[block], occupancy, sums)
    return occupancy, sums


def _accumulate(model: SphinxModel, book: int, x: np.ndarray, sen: np.ndarray,
                occupancy: np.ndarray, sums: np.ndarray) -> None:
    """Add the statistics of frames ``x`` (aligned to senones ``sen`` of codebook ``book``).

    The log densities are one float32 matrix product with the codebook's columns of the model's
    expanded Gaussians (``[x^2, x, 1] @ M``, as in scoring); their constant ``log 2 pi`` terms
    cancel in the posteriors."""
    n_feat, n_density, d = model.means.shape[1:]
    columns = slice(book * n_density, (book + 1) * n_density)
    for f in range(n_feat):
        sub = x[:, f * d:(f + 1) * d]
        design = np.hstack([sub * sub, sub, np.ones((sub.shape[0], 1), dtype=np.float32)])
        post = design @ model._gauss[f][:, columns]
        post += model.log_weights[sen, f]
        _normalise_exp(post)
        occupancy[book, f] += post.sum(axis=0, dtype=np.float64)
        sums[book, f] += post.T @ sub


def mllr_adapt(model: SphinxModel, feats: np.ndarray, state_path: np.ndarray, prior: float) -> SphinxModel:
    """A copy of ``model`` whose codebook means are MLLR-adapted to the aligned frames."""
    occupancy, sums = codebook_statistics(model, feats, state_path)
    return apply_transforms(model, mllr_transforms(model, occupancy, sums, prior))


def codebook_classes(model: SphinxModel) -> list[np.ndarray]:
    """Codebooks sharing one transform: the silence and noise fillers; every speech phone."""
    return [np.flatnonzero(model.mdef.filler), np.flatnonzero(~model.mdef.filler)]


def mllr_transforms(model: SphinxModel, occupancy: np.ndarray, sums: np.ndarray, prior: float) -> np.ndarray:
    """MLLR transforms (n_classes, n_streams, d, d + 1) of :func:`codebook_classes` from the
    statistics of :func:`codebook_statistics` (of one recording, or summed over several: a
    speaker's footage, :mod:`rewrite.audio.speaker`)."""
    n_cb, n_feat, n_density, d = model.means.shape
    classes = codebook_classes(model)
    out = np.zeros((len(classes), n_feat, d, d + 1))
    for c, books in enumerate(classes):
        for f in range(n_feat):
            seen = books[occupancy[books, f].any(axis=1)]   # codebooks without a frame add nothing
            out[c, f] = mllr_transform(occupancy[seen, f].reshape(-1), model.means[seen, f].reshape(-1, d),
                                       1.0 / model.variances[seen, f].reshape(-1, d), sums[seen, f].reshape(-1, d), prior)
    return out


def apply_transforms(model: SphinxModel, transforms: np.ndarray, name: str | None = None) -> SphinxModel:
    """A copy of ``model`` with :func:`mllr_transforms` applied to its codebook means."""
    means = model.means.copy()
    for c, books in enumerate(codebook_classes(model)):
        for f in range(model.means.shape[1]):
            means[books, f] = apply_mllr(transforms[c, f], model.means[books, f])
    return model.with_means(means, name)


@numba.njit(cache=True, fastmath=True, nogil=True)
def _normalise_exp(post: np.ndarray) -> None:  # pragma: no cover - compiled
    """In place, each row of float32 log scores to its softmax (the exp:
    :func:`rewrite.audio.fastexp.exp_below_max`, a third of numpy's time per value)."""
    n = post.shape[1]
    diff = np.empty(n, dtype=np.float32)
    shift = np.empty(n, dtype=np.int32)
    for t in range(post.shape[0]):
        row = post[t]
        _, total = exp_below_max(row, row, diff, shift)
        for k in range(n):
            row[k] /= total
