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
phone), and :meth:`SphinxModel.log_likelihoods` the per-frame senone scores. Scoring: all
Gaussians of the codebooks in use in one matrix product per stream, then each senone's mixture
as one more (Sphinx sums only the top 4 Gaussians of a codebook; the exact sum costs no more here:
docs/decisions/2026-12-17-alignment-speed-round2.md).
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
    alignment_beam = 300.0
    """Hypotheses 300 nats below the frame's best are dropped: every ``segment`` output of 10
    held-out GRID clips and the six ``speech/`` recordings, clean and in 12 degradations (208
    inputs), is the one 700 and 400 nats give (700 had given the exact alignment on all of them;
    some passes go through the exact pass the beam falls back to when it leaves no path), the
    Viterbi in 0.5x the time of 700; 200 nats changed one
    (docs/decisions/2026-12-17-alignment-speed-round4-passes.md)."""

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
        evaluated. Each senone's mixture is summed exactly, as matrix products: per codebook
        and stream, ``log(exp(density - max) @ weights.T) + max``.
        """
        senones = np.arange(self.n_states) if states is None else np.asarray(states, dtype=np.int64)
        return self._score(np.asarray(feats, dtype=np.float32), self._scoring(senones), block)

    def _scoring(self, senones: np.ndarray) -> _Scoring:
        """What scoring ``senones`` takes whatever the frames: the codebooks they use, the
        senones grouped by codebook (and where each goes back to), their mixture weights and those
        codebooks' Gaussians as matrices."""
        n_cb, n_feat, n_density, d = self.means.shape
        book_of = self.senone_phone[senones]
        order = np.argsort(book_of, kind="stable")
        books, starts = np.unique(book_of[order], return_index=True)
        spans = list(zip(starts.tolist(), np.r_[starts[1:], senones.size].tolist()))
        grouped = senones[order]
        weights = [[np.ascontiguousarray(self._weights[grouped[a:b], f]) for f in range(n_feat)] for a, b in spans]
        rows = [np.ascontiguousarray(m.reshape(m.shape[0], n_cb, n_density)[:, books].reshape(m.shape[0], -1).T)
                for m in self._gauss]
        return _Scoring(senones.size, books.size, spans, np.argsort(order), weights, rows)

    def _score(self, x: np.ndarray, scoring: _Scoring, block: int) -> np.ndarray:
        """Log-likelihoods of the senones of ``scoring`` for the frames ``x``, ``block`` at a time."""
        n_density, d = self.means.shape[2:]
        out = np.empty((x.shape[0], scoring.n_senones), dtype=np.float32)
        for start in range(0, x.shape[0], block):
            chunk = x[start:start + block]
            n = chunk.shape[0]
            total = np.zeros((scoring.n_senones, n), dtype=np.float32)   # grouped by codebook
            top = np.empty((scoring.n_books, n), dtype=np.float32)
            for f, matrix in enumerate(scoring.rows):
                sub = chunk[:, f * d:(f + 1) * d]
                design = np.vstack([(sub * sub).T, sub.T, np.ones((1, n), dtype=np.float32)])
                dens = (matrix @ design).reshape(scoring.n_books, n_density, n)   # codebook-major, contiguous
                _exp_below_top(dens, top)
                for k, (a, b) in enumerate(scoring.spans):
                    mixture = scoring.weights[k][f] @ dens[k]
                    np.log(mixture, out=mixture)
                    mixture += top[k]
                    total[a:b] += mixture
            out[start:start + n] = total.T[:, scoring.back]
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
            ll = self._score(np.asarray(feats[start:start + block], dtype=np.float32), scoring, block)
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

    n_senones: int
    n_books: int
    spans: list[tuple[int, int]]       # per codebook used, its senones' rows (senones grouped by codebook)
    back: np.ndarray                   # the grouped row of each senone, in the caller's order
    weights: list[list[np.ndarray]]    # per codebook used and stream, the senones' mixture weights
    rows: list[np.ndarray]             # per stream, the used codebooks' Gaussians (:func:`_expanded_gaussians`)


@numba.njit(cache=True, fastmath=True)
def _exp_below_top(dens: np.ndarray, top: np.ndarray) -> None:  # pragma: no cover - compiled
    """In place, ``dens`` (codebooks, Gaussians, frames) to ``exp(dens - top)``, ``top`` (codebooks,
    frames) set to each codebook's best log density per frame (the exp:
    :func:`rewrite.audio.fastexp.exp_parts`)."""
    n_books, n_density, n = dens.shape
    shift = np.empty(n, dtype=np.int32)
    for b in range(n_books):
        best = top[b]
        best[:] = dens[b, 0]
        for k in range(1, n_density):
            for t in range(n):
                best[t] = max(best[t], dens[b, k, t])
        for k in range(n_density):
            row = dens[b, k]
            for t in range(n):
                row[t], shift[t] = exp_parts(row[t] - best[t])
            bits = row.view(np.int32)
            for t in range(n):
                bits[t] += shift[t]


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
