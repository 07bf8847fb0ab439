"""CMU Sphinx's speaker-independent US English acoustic model, read and scored by our own code.

The model (``models/sphinx-en-us``, from the ``pocketsphinx`` distribution, BSD-style licence in
its README) is a tied-state triphone HMM trained on many hours of many speakers: 3 emitting
states per phone, ~5000 senones (tied states), each a mixture over one of 42 codebooks of 128
diagonal Gaussians (one codebook per base phone: "phonetically tied mixtures", PTM) of the
39-dimensional features of :mod:`rewrite.audio.sphinx_features`. The files are read from the
formats of the CMU Sphinx sources (``bin_mdef.c``, ``ms_gauden.c``, ``ptm_mgau.c``, ``tmat.c``).

:class:`SphinxModel` plays the role :class:`rewrite.audio.acoustic.AcousticModel` plays for our
own GMMs, so the decoding graphs of :mod:`rewrite.audio.align` and :mod:`rewrite.audio.recognize`
are built the same way for both: ``states_of(phone, left, right, position)`` gives the three
senones of a phone in context (word-internal or cross-word triphone, falling back to the base
phone), and :meth:`SphinxModel.log_likelihoods` the per-frame senone scores. Scoring, as
PocketSphinx's ``ptm_mgau.c`` does: all Gaussians of the codebooks in use in one matrix product
per stream, then per frame, codebook and stream the :data:`TOP_N` best, and each senone's mixture
over those only (docs/decisions/2026-12-17-alignment-speed-round4-scoring.md).
"""

from __future__ import annotations

import copy
import functools
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numba
import numpy as np

from rewrite.audio.acoustic import PhoneModel
from rewrite.audio.fastexp import exp_parts
from rewrite.audio.phones import PHONEMES, SIL

if TYPE_CHECKING:
    from rewrite.audio.speaker import SpeakerModel

VARIANCE_FLOOR = 1e-4
"""Sphinx's ``-varfloor``."""

_LOG_BASE = float(np.log(1.0001))   # Sphinx's log base 1.0001; sendump keeps -log(w) >> 10 in it
_SENSCR_SHIFT = 10
_S3_MAGIC = 0x11223344
_BIN_MDEF_MAGIC = 0x46444D42          # "BMDF"
POSITIONS = {"i": 0, "b": 1, "e": 2, "s": 3}
TOP_N = 4
"""Gaussians of a codebook (per frame and stream) each senone's mixture sums: PocketSphinx's
``-topn`` default; the rest add 1.7 nats to a senone's score on average
(docs/decisions/2026-12-17-alignment-speed-round4-scoring.md). The kernels are written for 4."""
SCORE_BLOCK = 64
"""Frames scored at once: one block's densities (42 codebooks x 128 Gaussians) stay in cache."""
_INDEX_BITS = 7     # a Gaussian's index rides in the low mantissa bits of its log density
_LOW = np.float32(-3e38)
"""Word positions of a triphone (Sphinx's ``WORD_POSN_*``): internal, begin, end, single."""


def _s3_body(path: Path) -> tuple[bytes, str]:
    """The data after a Sphinx-3 binary header (``s3`` ... ``endhdr``), and its byte order."""
    raw = path.read_bytes()
    end = raw.index(b"endhdr\n") + len(b"endhdr\n")
    body = raw[end:]
    order = "<" if struct.unpack("<I", body[:4])[0] == _S3_MAGIC else ">"
    if struct.unpack(order + "I", body[:4])[0] != _S3_MAGIC:
        raise ValueError(f"{path}: not a Sphinx-3 binary file (no byte-order magic)")
    return body[4:], order


def _read_gaussians(path: Path) -> np.ndarray:
    """Means or variances: shape (n_codebooks, n_streams, n_density, stream_dims).

    Every stream (a sub-vector of the features, ``-svspec``) must have the same length.
    """
    body, order = _s3_body(path)
    n_mgau, n_feat, n_density = struct.unpack(order + "3i", body[:12])
    veclen = struct.unpack(order + f"{n_feat}i", body[12:12 + 4 * n_feat])
    if len(set(veclen)) != 1:
        raise ValueError(f"{path}: feature streams of different lengths {veclen} are not supported")
    pos = 12 + 4 * n_feat
    (count,) = struct.unpack(order + "i", body[pos:pos + 4])
    values = np.frombuffer(body, dtype=order + "f4", count=count, offset=pos + 4)
    return values.reshape(n_mgau, n_feat, n_density, veclen[0]).astype(np.float64)


def _read_tmats(path: Path) -> np.ndarray:
    """Transition matrices, shape (n_tmat, n_emitting, n_emitting + 1) (last column: exit)."""
    body, order = _s3_body(path)
    n_tmat, n_src, n_dst, count = struct.unpack(order + "4i", body[:16])
    return np.frombuffer(body, dtype=order + "f4", count=count, offset=16).reshape(n_tmat, n_src, n_dst).astype(np.float64)


def _read_sendump(path: Path, n_senones: int) -> np.ndarray:
    """Mixture weights as natural logs, shape (n_senones, n_streams, n_density): 8-bit quantised
    ``-log_1.0001(w) >> 10``, stored stream by stream and codeword by codeword after a few
    length-prefixed header strings (``ptm_mgau.c``'s ``read_sendump``)."""
    raw = path.read_bytes()
    pos, header = 0, {}
    while True:
        (n,) = struct.unpack("<i", raw[pos:pos + 4])
        pos += 4
        if n == 0:
            break
        key, _, value = raw[pos:pos + n - 1].decode("ascii", "replace").partition(" ")
        header[key] = value
        pos += n
    if int(header.get("cluster_count", "0")) != 0:
        raise ValueError(f"{path}: clustered (4-bit) mixture weights are not supported")
    n_feat = int(header.get("feature_count", "1"))
    rows, cols = struct.unpack("<2i", raw[pos:pos + 8])
    pos += 8
    if cols != n_senones:
        raise ValueError(f"{path}: {cols} senones, the model definition has {n_senones}")
    quantised = np.frombuffer(raw, dtype=np.uint8, count=n_feat * rows * cols, offset=pos).reshape(n_feat, rows, cols)
    weights = -(quantised.transpose(2, 0, 1).astype(np.float64)) * (1 << _SENSCR_SHIFT) * _LOG_BASE
    return np.ascontiguousarray(weights, dtype=np.float32)


@dataclass(frozen=True)
class ModelDefinition:
    """What ``mdef`` says: base phones, each phone's senones and transition matrix."""

    ci_phones: tuple[str, ...]
    senones: np.ndarray            # (n_phones, 3) senone ids of every CI and CD phone
    tmat: np.ndarray               # (n_phones,) transition matrix of each phone
    base: np.ndarray               # (n_phones,) base (CI) phone of each phone
    contexts: dict                 # (ci, left, right, position) -> phone id, for the CD phones
    filler: np.ndarray             # (n_ci,) True for filler phones (SIL, +NSN+, +SPN+)
    n_senones: int

    @classmethod
    def read(cls, path: Path) -> "ModelDefinition":
        """Read a binary ``mdef`` (``BMDF``, as ``bin_mdef_read``)."""
        raw = path.read_bytes()
        order = "<" if struct.unpack("<I", raw[:4])[0] == _BIN_MDEF_MAGIC else ">"
        if struct.unpack(order + "I", raw[:4])[0] != _BIN_MDEF_MAGIC:
            raise ValueError(f"{path}: not a binary Sphinx model definition")
        (skip,) = struct.unpack(order + "i", raw[8:12])
        pos = 12 + skip
        (n_ci, n_phone, n_emit, _n_ci_sen, n_sen, _n_tmat, n_sseq, _n_ctx, n_tree, _sil) = \
            struct.unpack(order + "10i", raw[pos:pos + 40])
        if n_emit != 3:
            raise ValueError(f"{path}: phones with {n_emit} states; only 3-state models are supported")
        pos += 40
        names = []
        for _ in range(n_ci):
            end = raw.index(b"\0", pos)
            names.append(raw[pos:end].decode("ascii"))
            pos = end + 1
        base = 12 + skip + 40
        pos = base + ((pos - base + 3) & ~3)
        pos += 8 * n_tree                                     # the lookup tree: rebuilt as a dict
        table = np.frombuffer(raw, dtype=np.dtype([("ssid", order + "i4"), ("tmat", order + "i4"),
                                                   ("info", "u1", (4,))]), count=n_phone, offset=pos)
        pos += 12 * n_phone
        (sseq_size,) = struct.unpack(order + "i", raw[pos:pos + 4])
        sseq = np.frombuffer(raw, dtype=order + "u2", count=sseq_size, offset=pos + 4).reshape(n_sseq, n_emit)
        info = table["info"]
        contexts = {(int(c), int(lc), int(rc), int(w)): pid
                    for pid, (w, c, lc, rc) in enumerate(info[n_ci:].tolist(), start=n_ci)}
        base = np.r_[np.arange(n_ci), info[n_ci:, 1]].astype(np.int32)
        return cls(tuple(names), sseq[table["ssid"]].astype(np.int32), table["tmat"].astype(np.int32),
                   base, contexts, info[:n_ci, 0].astype(bool), n_sen)


class SphinxModel(PhoneModel):
    """The Sphinx model in the role of an acoustic model of our decoder (see module docstring)."""

    name = "sphinx-en-us"
    phones: tuple[str, ...] = PHONEMES + (SIL,)
    mismatch_score = 0.10
    """Median word score below which a transcript is reported as not matching: right transcripts
    score 0.14-0.51 (``speech/`` recordings, GRID clips), "the quick brown fox ..." on a GRID clip 0.06."""
    alignment_beam = 700.0
    """Hypotheses 700 nats below the frame's best are dropped: every alignment of the ``speech/``
    recordings and held-out GRID clips, clean and degraded, first pass and adapted, came out as
    the exact one (some passes through the exact pass the beam falls back to when it leaves no
    path), in 1/3 of the time; 550 nats changed one of 607 passes
    (docs/decisions/alignment-2026-12-17-sphinx-path-speed.md, docs/decisions/2026-12-17-alignment-speed-round3.md)."""

    def __init__(self, folder: str | Path) -> None:
        folder = Path(folder)
        self.folder = folder
        self.mdef = ModelDefinition.read(folder / "mdef")
        self.means = _read_gaussians(folder / "means")
        self.variances = np.maximum(_read_gaussians(folder / "variances"), VARIANCE_FLOOR)
        self.log_weights = _read_sendump(folder / "sendump", self.mdef.n_senones)
        self._weights = np.exp(self.log_weights)
        tmats = _read_tmats(folder / "transition_matrices")
        self.n_states = self.mdef.n_senones
        # every senone belongs to one base phone (PTM: its codebook) and one state position
        self.senone_phone = np.zeros(self.n_states, dtype=np.int32)
        self.self_loop = np.zeros(self.n_states)
        for pid in range(self.mdef.senones.shape[0]):
            ci = self.mdef.base[pid]
            t = tmats[self.mdef.tmat[pid]]
            for k, sen in enumerate(self.mdef.senones[pid]):
                self.senone_phone[sen] = ci
                # the skip transitions are left out: our phone HMMs are strictly left to right
                self.self_loop[sen] = t[k, k] / (t[k, k] + t[k, k + 1])
        self._ci = {p: self.mdef.ci_phones.index(p) for p in PHONEMES}
        self._ci[SIL] = self.mdef.ci_phones.index("SIL")
        self._ci_senones = np.array([self.states_of(p) for p in self.phones]).reshape(-1)
        self._gauss = _expanded_gaussians(self.means, self.variances)
        our = np.array([self.phones.index(p) if p in self.phones else -1 for p in
                        [("sil" if c == "SIL" else c) for c in self.mdef.ci_phones]])
        self._senone_our_phone = our[self.senone_phone]

    def with_means(self, means: np.ndarray, name: str | None = None) -> "SphinxModel":
        """A copy with new codebook means (speaker adaptation changes only the means)."""
        adapted = copy.copy(self)
        adapted.means = means
        adapted.name = name or f"{self.name}+mllr"
        adapted._gauss = _expanded_gaussians(means, self.variances)
        return adapted

    def adapted(self, feats: np.ndarray, state_path: np.ndarray, *, method: str, tau: float,
                prior: float) -> "SphinxModel":
        """Its codebooks are adapted by MLLR only (:mod:`rewrite.audio.sphinx_adapt`): ``method``
        and ``tau`` do not apply."""
        from rewrite.audio.sphinx_adapt import mllr_adapt

        return mllr_adapt(self, feats, state_path, prior=prior)

    def for_speaker(self, speaker: SpeakerModel) -> "SphinxModel | None":
        """A copy with the speaker's MLLR transforms of the codebook means applied; None when
        they were made for codebooks of another shape (another Sphinx model)."""
        from rewrite.audio.sphinx_adapt import apply_transforms, codebook_classes

        n_cb, n_feat, n_density, d = self.means.shape
        if speaker.sphinx_transforms.shape != (len(codebook_classes(self)), n_feat, d, d + 1):
            return None
        return apply_transforms(self, speaker.sphinx_transforms, name=f"{self.name}+speaker")

    def graph_structure(self) -> tuple[object, ...]:
        """Its model definition and self-loops, shared by every copy with other means."""
        return (self.mdef, self.self_loop)

    def adapt_passes(self) -> int:
        from rewrite.audio.adapt import ADAPT_SPHINX_PASSES

        return ADAPT_SPHINX_PASSES

    def adapts_by_default(self, aligning: bool) -> bool:
        """Forced alignment: :data:`rewrite.audio.adapt.ADAPT_SPHINX_BY_DEFAULT`; free recognition
        is not adapted unless told (it measured better without)."""
        from rewrite.audio.adapt import ADAPT_SPHINX_BY_DEFAULT

        return aligning and ADAPT_SPHINX_BY_DEFAULT

    def recognition_settings(self) -> tuple[Path, float, float]:
        from rewrite.audio.recognize import SPHINX_INSERTION_PENALTY, SPHINX_LM_SCALE
        from rewrite.resources import model_path

        return model_path("sphinx-en-us", "phone_bigram.npz"), SPHINX_LM_SCALE, SPHINX_INSERTION_PENALTY

    def phone_index(self, phone: str) -> int:
        """Index of ``phone`` in :attr:`phones` (``sp`` maps to ``sil``)."""
        return self.phones.index(SIL if phone == "sp" else phone)

    def states_of(self, phone: str, left: str | None = None, right: str | None = None,
                  position: str | None = None) -> list[int]:
        """The three senones of ``phone`` between ``left`` and ``right`` at word ``position``
        (``b``, ``i``, ``e``, ``s``); the base phone's when a context is missing or the model
        has no such triphone (tried at the other word positions first)."""
        ci = self._ci[SIL if phone == "sp" else phone]
        pid = ci
        if left is not None and right is not None and not self.mdef.filler[ci]:
            lc, rc = self._context(left), self._context(right)
            key = (ci, lc, rc, POSITIONS[position or "i"])
            pid = self.mdef.contexts.get(key, -1)
            for other in ("i", "b", "e", "s"):
                if pid >= 0:
                    break
                pid = self.mdef.contexts.get((ci, lc, rc, POSITIONS[other]), -1)
            pid = ci if pid < 0 else pid
        return self.mdef.senones[pid].tolist()

    def _context(self, phone: str) -> int:
        return self._ci[SIL] if phone in (SIL, "sp") else self._ci[phone]

    def log_likelihoods(self, feats: np.ndarray, states: np.ndarray | None = None,
                        block: int = 1000) -> np.ndarray:
        """Per-frame log-likelihood of senones, shape (n_frames, n_states), float32.

        ``states`` (senone ids): score only those, in that order (a forced alignment needs a
        few hundred of the ~5000); None scores all. Only the codebooks those senones use are
        evaluated; each senone's mixture sums the :data:`TOP_N` best Gaussians of its codebook
        in each stream. ``block``: frames converted to float32 at once, rounded down to a multiple
        of :data:`SCORE_BLOCK` (the kernels' block, so the scores do not depend on it).
        """
        senones = np.arange(self.n_states) if states is None else np.asarray(states, dtype=np.int64)
        scoring = self._scoring(senones)
        step = max(SCORE_BLOCK, block - block % SCORE_BLOCK)
        out = np.empty((feats.shape[0], senones.size), dtype=np.float32)
        for start in range(0, feats.shape[0], step):
            out[start:start + step] = self._score(np.asarray(feats[start:start + step], dtype=np.float32), scoring)
        return out

    def _scoring(self, senones: np.ndarray) -> _Scoring:
        """What scoring ``senones`` takes whatever the frames: the codebooks they use, the
        senones grouped by codebook (and where each goes back to), their mixture weights and those
        codebooks' Gaussians as matrices."""
        n_cb, n_feat, n_density, d = self.means.shape
        if n_density > 1 << _INDEX_BITS or n_feat != 3:
            raise ValueError(f"scoring supports 3 streams of at most {1 << _INDEX_BITS} Gaussians, not {n_feat} of {n_density}")
        book_of = self.senone_phone[senones]
        order = np.argsort(book_of, kind="stable")
        books, row_book = np.unique(book_of[order], return_inverse=True)
        weights = np.ascontiguousarray(self._weights[senones[order]])
        rows = [np.ascontiguousarray(m.reshape(m.shape[0], n_cb, n_density)[:, books].reshape(m.shape[0], -1).T)
                for m in self._gauss]
        return _Scoring(books.size, row_book.astype(np.int32), np.argsort(order), weights, rows)

    def _score(self, x: np.ndarray, scoring: _Scoring) -> np.ndarray:
        """Log-likelihoods of the senones of ``scoring`` for the frames ``x``, :data:`SCORE_BLOCK` at a time."""
        n_density, d = self.means.shape[2:]
        out = np.empty((x.shape[0], scoring.weights.shape[0]), dtype=np.float32)
        for start in range(0, x.shape[0], SCORE_BLOCK):
            chunk = x[start:start + SCORE_BLOCK]
            n = chunk.shape[0]
            best = np.empty((len(scoring.rows), scoring.n_books, TOP_N, n), dtype=np.float32)
            for f, matrix in enumerate(scoring.rows):
                sub = chunk[:, f * d:(f + 1) * d]
                design = np.vstack([(sub * sub).T, sub.T, np.ones((1, n), dtype=np.float32)])
                _top_gaussians((matrix @ design).reshape(scoring.n_books, n_density, n), best[f])
            grouped = np.empty((scoring.weights.shape[0], n), dtype=np.float32)
            _top_mixtures(best, scoring.weights, scoring.row_book, grouped)
            out[start:start + n] = grouped.T[:, scoring.back]
        return out

    def filler_states(self) -> list[list[int]]:
        """The senones of the model's noise fillers (``+NSN+`` noise, ``+SPN+`` spoken noise:
        breaths, hums, lip smacks), which a pause between words may hold."""
        return [[int(s) for s in self.mdef.senones[self.mdef.ci_phones.index(name)]] for name in ("+NSN+", "+SPN+")]

    def run_on_states(self) -> list[list[int]]:
        """``+SPN+`` (spoken noise): a held "um"'s hum or "uh"'s vowel fits it better than the
        phone's own triphone (``+NSN+``, noise, fits the silence after it as well and measured worse)."""
        return self.filler_states()[1:]

    def frame_scores(self, feats: np.ndarray, states: np.ndarray, block: int = 1000) -> tuple[np.ndarray, np.ndarray]:
        """Log-likelihoods of ``states``, and the per-phone scores of the confidence measure
        (each phone's best base-phone senone: the same 120 senones for every transcript);
        scored ``block`` frames at a time, so nothing but the two results grows with the audio."""
        ci = self._ci_senones
        union = np.union1d(states, ci)
        at_states, at_ci = np.searchsorted(union, states), np.searchsorted(union, ci)
        state_ll = np.empty((feats.shape[0], len(states)), dtype=np.float32)
        phone_ll = np.empty((feats.shape[0], len(self.phones)), dtype=np.float32)
        scoring = self._scoring(np.asarray(union, dtype=np.int64))   # once, not per block
        for start in range(0, feats.shape[0], block):
            ll = self._score(np.asarray(feats[start:start + block], dtype=np.float32), scoring)
            state_ll[start:start + block] = ll[:, at_states]
            phone_ll[start:start + block] = ll[:, at_ci].reshape(ll.shape[0], len(self.phones), 3).max(axis=2)
        return state_ll, phone_ll

    def phone_log_likelihoods(self, state_ll: np.ndarray) -> np.ndarray:
        """Per-frame score of each of :attr:`phones`: the best of its senones."""
        order, cuts, owners = _phone_groups(self)
        grouped = np.maximum.reduceat(state_ll[:, order], cuts, axis=1)
        out = np.full((state_ll.shape[0], len(self.phones)), -1e30, dtype=np.float32)
        out[:, owners] = grouped
        return out


@dataclass(frozen=True)
class _Scoring:
    """The frame-independent part of scoring a set of senones (:meth:`SphinxModel._scoring`)."""

    n_books: int
    row_book: np.ndarray               # per grouped senone (senones grouped by codebook), its codebook's place in rows
    back: np.ndarray                   # the grouped row of each senone, in the caller's order
    weights: np.ndarray                # (grouped senones, streams, Gaussians) mixture weights, linear
    rows: list[np.ndarray]             # per stream, the used codebooks' Gaussians (:func:`_expanded_gaussians`)


@numba.njit(cache=True, fastmath=True)
def _top_gaussians(dens: np.ndarray, best: np.ndarray) -> None:  # pragma: no cover - compiled
    """``best`` (codebooks, 4, frames): the 4 highest of each codebook's log densities ``dens``
    (codebooks, Gaussians, frames) per frame, best first, each with its Gaussian's index in its
    low :data:`_INDEX_BITS` mantissa bits (written into ``dens`` first: the value moves by under
    2e-5 of itself, and the selection is four max/min pairs a value, which vectorise)."""
    n_books, n_density, n = dens.shape
    bits = dens.view(np.int32)
    keep = np.int32(-(1 << _INDEX_BITS))
    for b in range(n_books):
        for g in range(n_density):
            row = bits[b, g]
            for t in range(n):
                row[t] = (row[t] & keep) | np.int32(g)
    for b in range(n_books):
        v = best[b]
        for k in range(4):
            for t in range(n):
                v[k, t] = _LOW
        for g in range(n_density):
            row = dens[b, g]
            for t in range(n):
                x = row[t]
                a0, a1, a2, a3 = v[0, t], v[1, t], v[2, t], v[3, t]
                v[3, t] = max(a3, min(a2, x))
                v[2, t] = max(a2, min(a1, x))
                v[1, t] = max(a1, min(a0, x))
                v[0, t] = max(a0, x)


@numba.njit(cache=True, fastmath=True)
def _top_mixtures(best: np.ndarray, weights: np.ndarray, row_book: np.ndarray,
                  out: np.ndarray) -> None:  # pragma: no cover - compiled
    """``out`` (senones, frames): each senone's log-likelihood, the sum over the 3 streams of
    ``log(sum_k w[g_k] exp(d_k - d_0)) + d_0`` over the 4 best Gaussians ``best`` of
    :func:`_top_gaussians` (streams, codebooks, 4, frames); ``weights`` (senones, streams,
    Gaussians) linear, ``row_book`` each senone's codebook in ``best``. The three streams'
    mixtures are multiplied before the one log: each is at least its best Gaussian's weight
    (sendump's floor, e^-26), so the product stays a normal float32."""
    n_feat, n_books, n_top, n = best.shape
    scale = np.empty((n_feat, n_books, n_top, n), dtype=np.float32)
    index = np.empty((n_feat, n_books, n_top, n), dtype=np.int32)
    shift = np.empty(n, dtype=np.int32)
    top = np.zeros((n_books, n), dtype=np.float32)
    low = np.int32((1 << _INDEX_BITS) - 1)
    for f in range(n_feat):
        for b in range(n_books):
            first = best[f, b, 0]
            total = top[b]
            for t in range(n):
                total[t] += first[t]
            for k in range(n_top):
                row, value = scale[f, b, k], best[f, b, k]
                for t in range(n):
                    row[t], shift[t] = exp_parts(value[t] - first[t])
                row_bits = row.view(np.int32)
                for t in range(n):
                    row_bits[t] += shift[t]
                value_bits, at = value.view(np.int32), index[f, b, k]
                for t in range(n):
                    at[t] = value_bits[t] & low
    for r in range(weights.shape[0]):
        b = row_book[r]
        o, w0, w1, w2 = out[r], weights[r, 0], weights[r, 1], weights[r, 2]
        i00, i01, i02, i03 = index[0, b, 0], index[0, b, 1], index[0, b, 2], index[0, b, 3]
        i10, i11, i12, i13 = index[1, b, 0], index[1, b, 1], index[1, b, 2], index[1, b, 3]
        i20, i21, i22, i23 = index[2, b, 0], index[2, b, 1], index[2, b, 2], index[2, b, 3]
        e00, e01, e02, e03 = scale[0, b, 0], scale[0, b, 1], scale[0, b, 2], scale[0, b, 3]
        e10, e11, e12, e13 = scale[1, b, 0], scale[1, b, 1], scale[1, b, 2], scale[1, b, 3]
        e20, e21, e22, e23 = scale[2, b, 0], scale[2, b, 1], scale[2, b, 2], scale[2, b, 3]
        for t in range(n):
            m0 = w0[i00[t]] * e00[t] + w0[i01[t]] * e01[t] + w0[i02[t]] * e02[t] + w0[i03[t]] * e03[t]
            m1 = w1[i10[t]] * e10[t] + w1[i11[t]] * e11[t] + w1[i12[t]] * e12[t] + w1[i13[t]] * e13[t]
            m2 = w2[i20[t]] * e20[t] + w2[i21[t]] * e21[t] + w2[i22[t]] * e22[t] + w2[i23[t]] * e23[t]
            o[t] = np.log(m0 * m1 * m2) + top[b, t]


def _phone_groups(model: SphinxModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Senones sorted by our phone, the start of each group, and the phone of each group."""
    cached = getattr(model, "_groups", None)
    if cached is None:
        owner = model._senone_our_phone
        keep = np.flatnonzero(owner >= 0)
        order = keep[np.argsort(owner[keep], kind="stable")]
        sorted_owner = owner[order]
        cuts = np.flatnonzero(np.r_[True, sorted_owner[1:] != sorted_owner[:-1]])
        cached = (order, cuts, sorted_owner[cuts])
        model._groups = cached
    return cached


def _expanded_gaussians(means: np.ndarray, variances: np.ndarray) -> list[np.ndarray]:
    """Per feature stream, all its Gaussians as one matrix: ``[x^2, x, 1] @ M`` gives the log
    density of every Gaussian of every codebook, columns codebook-major."""
    n_cb, n_feat, n_density, d = means.shape
    out = []
    for f in range(n_feat):
        mu = means[:, f].reshape(-1, d)
        var = variances[:, f].reshape(-1, d)
        const = -0.5 * ((mu * mu / var).sum(axis=1) + np.log(2.0 * np.pi * var).sum(axis=1))
        out.append(np.ascontiguousarray(np.vstack([(-0.5 / var).T, (mu / var).T, const[None]]), dtype=np.float32))
    return out


@functools.lru_cache(maxsize=1)
def shipped_sphinx_model() -> SphinxModel:
    """The shipped Sphinx US English model, loaded once per process."""
    from rewrite.resources import models_dir

    return SphinxModel(models_dir() / "sphinx-en-us")
