"""Phone HMMs with GMM emissions: the acoustic model shared by alignment and recognition.

Every phone is a left-to-right HMM of three emitting states; each state emits through a
diagonal-covariance Gaussian mixture over the 39-dimensional features of
:mod:`rewrite.audio.features`. States are numbered ``3 * phone_index + k`` (k = 0, 1, 2) so one
matrix of per-frame state log-likelihoods serves every decoding graph. The parameters are
re-estimated with hmmlearn (see :mod:`tools.train`); this module only evaluates them,
which must be fast: alignment has to run far faster than real time.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, ClassVar

import numba
import numpy as np

from rewrite.audio.fastexp import exp_into

if TYPE_CHECKING:
    from rewrite.audio.speaker import SpeakerModel

STATES_PER_PHONE = 3
_LOG_2PI = float(np.log(2.0 * np.pi))


class PhoneModel(ABC):
    """An acoustic model the decoder runs (as hmmlearn's ``BaseHMM`` is for its HMMs): our GMMs
    (:class:`AcousticModel`) or CMU Sphinx's senones (:class:`rewrite.audio.sphinx_model.SphinxModel`).

    Besides scoring frames for the graphs of :mod:`rewrite.audio.decode`, each kind says how it is
    adapted to a speaker and with which settings it is decoded, so no caller asks which kind it holds.
    """

    name: str
    phones: tuple[str, ...]
    mismatch_score: ClassVar[float]
    """Median word score below which a transcript is reported as probably not matching the audio."""
    alignment_beam: ClassVar[float]
    """Beam (nats below the frame's best hypothesis) of forced alignment's Viterbi
    (:func:`rewrite.audio.decode.viterbi`); infinite: exact."""

    @abstractmethod
    def phone_index(self, phone: str) -> int:
        """Index of ``phone`` in :attr:`phones` (``sp`` maps to ``sil``)."""

    @abstractmethod
    def states_of(self, phone: str, left: str | None = None, right: str | None = None,
                  position: str | None = None) -> list[int]:
        """The three states of ``phone`` (in context, for a model with triphones)."""

    @abstractmethod
    def filler_states(self) -> list[list[int]]:
        """State chains of non-speech fillers a pause between words may hold."""

    def run_on_states(self) -> list[list[int]]:
        """State chains a held phone of a filled pause may run on through (its hum or vowel
        after the phone's own HMM): none unless the model has a spoken-noise filler."""
        return []

    @abstractmethod
    def frame_scores(self, feats: np.ndarray, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Log-likelihoods of ``states``, and the per-phone scores of the confidence measure."""

    @abstractmethod
    def phone_log_likelihoods(self, state_ll: np.ndarray) -> np.ndarray:
        """Per-frame score of each of :attr:`phones`: the best of its states."""

    @abstractmethod
    def adapted(self, feats: np.ndarray, state_path: np.ndarray, *, method: str, tau: float,
                prior: float) -> PhoneModel:
        """A copy adapted to the speaker of ``feats``, from their state alignment ``state_path``
        (arguments of :func:`rewrite.audio.adapt.adapt_to_alignment`)."""

    @abstractmethod
    def for_speaker(self, speaker: SpeakerModel) -> PhoneModel | None:
        """A copy adapted to a subject's speaker (:mod:`rewrite.audio.speaker`), which
        :func:`rewrite.audio.segment` tries beside this model; None when the speaker model has
        nothing for this kind."""

    @abstractmethod
    def adapt_passes(self) -> int:
        """Adapt-and-realign rounds of :func:`rewrite.audio.segment` when adaptation is on."""

    @abstractmethod
    def adapts_by_default(self, aligning: bool) -> bool:
        """Whether :func:`rewrite.audio.segment` adapts this model unless told (``aligning``:
        forced alignment, else free recognition)."""

    @abstractmethod
    def recognition_settings(self) -> tuple[Path, float, float]:
        """Free recognition with this model: phone bigram file, language-model scale and insertion penalty."""

    def graph_structure(self) -> tuple[object, ...]:
        """The objects a decoding graph of this model is built from (its states and their
        self-loops): copies that share them (adapted means) share graphs
        (:func:`rewrite.audio.align.align_features` builds a transcript's graph once for both)."""
        return (self.phones, self.self_loop)


@dataclass(frozen=True)
class AcousticModel(PhoneModel):
    """Parameters of all phone HMMs of one voice (e.g. ``male`` or ``female``).

    Attributes
    ----------
    phones : tuple of str
        Model units in state order: the 39 ARPAbet phonemes and ``sil`` (``sp`` is decoded with
        the middle state of ``sil``).
    means, variances : ndarray, shape (n_states, n_mix, n_dims)
        Diagonal Gaussian mixture components of each emitting state.
    weights : ndarray, shape (n_states, n_mix)
        Mixture weights (rows sum to 1; unused components have weight 0).
    self_loop : ndarray, shape (n_states,)
        Probability of staying in a state for one more 10 ms frame; ``1 - self_loop`` leaves it.
    name : str
        Which voice the model was trained for (``male``, ``female``, or an adapted variant).
    info : dict
        Provenance (training data, command, date) stored with the parameters.
    """

    phones: tuple[str, ...]
    means: np.ndarray
    variances: np.ndarray
    weights: np.ndarray
    self_loop: np.ndarray
    name: str = "male"
    info: dict = field(default_factory=dict)
    mismatch_score: ClassVar[float] = 0.05   # the Sphinx model's is higher: its posteriors are flatter
    alignment_beam: ClassVar[float] = 1000.0
    """Hypotheses 1000 nats below the frame's best are dropped: on the six ``speech/`` recordings
    (voices the GMMs fit poorly) every GMM path equals the exact one and none is left without a
    path (at 400 nats three were: the locally best hypotheses can lag behind the one that
    reaches the end of the transcript for seconds), and the 208 ``segment`` outputs of
    docs/decisions/2026-12-17-alignment-speed-round4-passes.md are unchanged; the Viterbi in
    0.65x the time of none. A pass the beam leaves without a path runs again exactly."""

    @property
    def n_states(self) -> int:
        return self.means.shape[0]

    def phone_index(self, phone: str) -> int:
        """Index of ``phone`` in :attr:`phones` (``sp`` maps to ``sil``)."""
        return self.phones.index("sil" if phone == "sp" else phone)

    def states_of(self, phone: str, left: str | None = None, right: str | None = None,
                  position: str | None = None) -> list[int]:
        """The three state indices of ``phone``, entry to exit (context-independent: the
        neighbours and word position a triphone model would use are ignored)."""
        first = STATES_PER_PHONE * self.phone_index(phone)
        return list(range(first, first + STATES_PER_PHONE))

    def log_likelihoods(self, feats: np.ndarray, block: int = 2000) -> np.ndarray:
        """Per-frame log-likelihood of every state, shape (n_frames, n_states), float32.

        The diagonal Gaussian exponent is expanded into one matrix product
        (``[x^2, x, 1] @ [-1/(2 var); mu/var; const]``) so the evaluation is one BLAS call plus
        a log-sum-exp over each state's mixture components (a numba kernel, :func:`_log_sum_exp`). Frames are scored
        ``block`` at a time, so the per-component scores never exist for long audio at once.
        """
        x = np.asarray(feats, dtype=np.float32)
        out = np.empty((x.shape[0], self.n_states), dtype=np.float32)
        for start in range(0, x.shape[0], block):
            out[start:start + block] = self._block_log_likelihoods(x[start:start + block])
        return out

    def _block_log_likelihoods(self, x: np.ndarray) -> np.ndarray:
        design = np.hstack([x * x, x, np.ones((x.shape[0], 1), dtype=np.float32)])
        expanded = _expanded(self)
        comp = design @ expanded.matrix
        top = np.empty((x.shape[0], self.n_states), dtype=np.float32)
        total = np.empty_like(top)
        _log_sum_exp(comp, expanded.full, expanded.states, expanded.states_ptr, top, total)
        np.log(total, out=total)
        total += top
        return total

    def filler_states(self) -> list[list[int]]:
        """State chains of non-speech fillers a pause may hold: none (``sil`` is the only one)."""
        return []

    def frame_scores(self, feats: np.ndarray, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Log-likelihoods of ``states``, and the per-phone scores of the confidence measure."""
        full = self.log_likelihoods(feats)
        return full[:, states], self.phone_log_likelihoods(full)

    def phone_log_likelihoods(self, state_ll: np.ndarray) -> np.ndarray:
        """Per-frame score of each phone: the best of its states, shape (n_frames, n_phones)."""
        return state_ll.reshape(state_ll.shape[0], len(self.phones), STATES_PER_PHONE).max(axis=2)

    def with_means(self, means: np.ndarray, name: str) -> "AcousticModel":
        """A copy with new Gaussian means (speaker adaptation changes only the means)."""
        return replace(self, means=means.astype(np.float32), name=name)

    def adapted(self, feats: np.ndarray, state_path: np.ndarray, *, method: str, tau: float,
                prior: float) -> "AcousticModel":
        """MLLR and/or MAP as ``method`` says (:func:`rewrite.audio.adapt.adapt_to_alignment`)."""
        if method not in ("mllr", "map", "mllr+map"):
            raise ValueError(f"unknown adaptation method {method!r}")
        adapted = self
        if method.startswith("mllr"):
            sil = np.array(self.states_of("sil"))
            speech = np.setdiff1d(np.arange(self.n_states), sil)
            adapted = mllr_adapt_means(self, feats, state_path, [sil, speech], prior=prior, name=f"{self.name}+mllr")
        if method.endswith("map"):
            adapted = map_adapt_means(adapted, feats, state_path, tau=tau, name=f"{adapted.name}+map")
        return adapted

    def for_speaker(self, speaker: SpeakerModel) -> None:
        """None: GMMs re-estimated on a subject's footage were measured and dropped (they fitted
        phone-band footage better while aligning it worse, docs/decisions/2026-12-17-speaker-models.md)."""
        return None

    def adapt_passes(self) -> int:
        from rewrite.audio.adapt import ADAPT_PASSES

        return ADAPT_PASSES

    def adapts_by_default(self, aligning: bool) -> bool:
        from rewrite.audio.adapt import ADAPT_BY_DEFAULT

        return ADAPT_BY_DEFAULT

    def recognition_settings(self) -> tuple[Path, float, float]:
        from rewrite.audio.adapt import shipped_bigram_path
        from rewrite.audio.recognize import INSERTION_PENALTY, LM_SCALE

        return shipped_bigram_path(), LM_SCALE, INSERTION_PENALTY

    def save(self, path: str | Path) -> None:
        """Write the parameters as a compressed ``.npz`` (float32, a few MB)."""
        import json

        np.savez_compressed(
            path, phones=np.array(self.phones), means=self.means.astype(np.float32),
            variances=self.variances.astype(np.float32), weights=self.weights.astype(np.float32),
            self_loop=self.self_loop.astype(np.float32), name=np.array(self.name),
            info=np.array(json.dumps(self.info)),
        )

    @classmethod
    def load(cls, path: str | Path) -> "AcousticModel":
        import json

        with np.load(path, allow_pickle=False) as data:
            return cls(phones=tuple(str(p) for p in data["phones"]), means=data["means"],
                       variances=data["variances"], weights=data["weights"], self_loop=data["self_loop"],
                       name=str(data["name"]), info=json.loads(str(data["info"])))


_EXPANDED_CACHE: dict[int, tuple[AcousticModel, _Expanded]] = {}


@dataclass(frozen=True)
class _Expanded:
    """The used mixture components of a model as one matrix (:func:`_expanded`) and its slots:
    slot ``k`` (every state's k-th component, where the state has one: states may use fewer than
    ``n_mix``) is columns ``states_ptr[k]:states_ptr[k + 1]`` for the states
    ``states[states_ptr[k]:states_ptr[k + 1]]`` (``full[k]``: all states, in order)."""

    matrix: np.ndarray
    full: np.ndarray
    states: np.ndarray
    states_ptr: np.ndarray


def _expanded(model: AcousticModel) -> _Expanded:
    """The stacked matrix of the expanded Gaussian exponent of the used components, shape
    (2 n_dims + 1, n_used_components), and its slots; cached. Slot-major columns make each slot's
    scores one contiguous block, and zero-weight components cost nothing.
    """
    hit = _EXPANDED_CACHE.get(id(model))
    if hit is not None and hit[0] is model:
        return hit[1]
    var = np.maximum(model.variances.astype(np.float64), 1e-6)
    mu = model.means.astype(np.float64)
    s, k, d = mu.shape
    used = model.weights > 0
    used[:, 0] = True   # every state keeps at least one column (slot 0 covers all states)
    with np.errstate(divide="ignore"):
        log_w = np.log(model.weights.astype(np.float64))
    const = -0.5 * ((mu * mu / var).sum(axis=2) + np.log(var).sum(axis=2) + d * _LOG_2PI) + log_w
    const = np.where(np.isfinite(const), const, -1e10)   # a weightless first component never wins
    columns, slot_states = [], []
    for slot in range(k):
        states = np.flatnonzero(used[:, slot])
        if states.size == 0:
            continue
        columns.append(np.vstack([(-0.5 / var[states, slot]).T, (mu[states, slot] / var[states, slot]).T,
                                  const[states, slot][None]]))
        slot_states.append(states)
    sizes = np.array([states.size for states in slot_states])
    ptr = np.r_[0, np.cumsum(sizes)].astype(np.int64)
    expanded = _Expanded(np.ascontiguousarray(np.hstack(columns), dtype=np.float32), sizes == s,
                         np.concatenate(slot_states).astype(np.int64), ptr)
    if len(_EXPANDED_CACHE) > 16:
        _EXPANDED_CACHE.clear()
    _EXPANDED_CACHE[id(model)] = (model, expanded)
    return expanded


@numba.njit(cache=True, fastmath=True, nogil=True)
def _log_sum_exp(comp: np.ndarray, full: np.ndarray, states: np.ndarray, states_ptr: np.ndarray,
                 top: np.ndarray, total: np.ndarray) -> None:  # pragma: no cover - compiled
    """Per frame and state, the best of its components' scores ``comp`` (``top``) and the sum of
    their exp below it (``total``), slot by slot (:class:`_Expanded`): loops over all states of a
    full slot vectorise, and the exp is :func:`rewrite.audio.fastexp.exp_into` (numpy's had made
    this log-sum-exp 4x the matrix product)."""
    n_states = top.shape[1]
    diff = np.empty(n_states, dtype=np.float32)
    expd = np.empty(n_states, dtype=np.float32)
    shift = np.empty(n_states, dtype=np.int32)
    for t in range(comp.shape[0]):
        row, best, acc = comp[t], top[t], total[t]
        best[:] = row[:n_states]   # slot 0 holds every state
        acc[:] = 0.0
        for k in range(1, full.size):
            lo, hi = states_ptr[k], states_ptr[k + 1]   # the slot's columns and its states' entries
            if full[k]:
                for s in range(n_states):
                    best[s] = max(best[s], row[lo + s])
            else:
                for i in range(hi - lo):
                    best[states[lo + i]] = max(best[states[lo + i]], row[lo + i])
        for k in range(full.size):
            lo, hi = states_ptr[k], states_ptr[k + 1]
            if full[k]:
                for s in range(n_states):
                    diff[s] = row[lo + s] - best[s]
                exp_into(diff, expd, shift)
                for s in range(n_states):
                    acc[s] += expd[s]
            else:
                c = hi - lo
                for i in range(c):
                    diff[i] = row[lo + i] - best[states[lo + i]]
                exp_into(diff[:c], expd, shift)
                for i in range(c):
                    acc[states[lo + i]] += expd[i]


def component_statistics(model: AcousticModel, feats: np.ndarray,
                         state_path: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Zeroth- and first-order statistics of every mixture component from aligned frames.

    Each frame belongs to its aligned state; within the state it is shared among the
    components by their posteriors. These are all that MAP and MLLR mean adaptation need.

    Parameters
    ----------
    feats : ndarray, shape (n_frames, n_dims)
    state_path : ndarray of int, shape (n_frames,)
        The state occupied at each frame (from a Viterbi alignment), or -1 to ignore a frame.

    Returns
    -------
    occupancy : ndarray, shape (n_states, n_mix)
        Frames (soft counts) each component explains.
    sums : ndarray, shape (n_states, n_mix, n_dims)
        Posterior-weighted sums of those frames.
    """
    s, k, d = model.means.shape
    occupancy = np.zeros((s, k))
    sums = np.zeros((s, k, d))
    keep = state_path >= 0
    x_all = feats[keep].astype(np.float64)
    states_all = state_path[keep]
    var = np.maximum(model.variances.astype(np.float64), 1e-6)
    for state in np.unique(states_all):
        x = x_all[states_all == state]
        mu, v = model.means[state].astype(np.float64), var[state]
        with np.errstate(divide="ignore"):
            log_w = np.log(model.weights[state].astype(np.float64))
        comp = -0.5 * ((((x[:, None, :] - mu[None]) ** 2) / v[None]).sum(axis=2) + np.log(v).sum(axis=1)) + log_w
        comp -= comp.max(axis=1, keepdims=True)
        post = np.exp(comp)
        post /= post.sum(axis=1, keepdims=True)
        occupancy[state] = post.sum(axis=0)
        sums[state] = post.T @ x
    return occupancy, sums


def map_adapt_means(model: AcousticModel, feats: np.ndarray, state_path: np.ndarray,
                    tau: float = 10.0, name: str | None = None) -> AcousticModel:
    """MAP re-estimation of the Gaussian means from aligned frames of one speaker.

    Each mixture component moves towards the mean of the frames it explains, in proportion to how
    many it explains: ``mu' = (tau * mu + sum(g x)) / (tau + sum(g))`` (Gauvain & Lee 1994), so
    states with little adaptation data keep the speaker-independent mean.

    Parameters
    ----------
    feats : ndarray, shape (n_frames, n_dims)
    state_path : ndarray of int, shape (n_frames,)
        The state occupied at each frame (from a Viterbi alignment), or -1 to ignore a frame.
    tau : float
        Prior weight in frames: larger keeps the model closer to the original.
    """
    occupancy, sums = component_statistics(model, feats, state_path)
    means = (tau * model.means.astype(np.float64) + sums) / (tau + occupancy)[:, :, None]
    return model.with_means(means, name or f"{model.name}+map")


def mllr_adapt_means(model: AcousticModel, feats: np.ndarray, state_path: np.ndarray,
                     classes: list[np.ndarray], prior: float = 200.0, name: str | None = None) -> AcousticModel:
    """MLLR: one affine transform of the means per class of states, ``mu' = A mu + b``.

    Unlike MAP, which moves only the components a recording visits, a shared transform moves
    every mean of its class, so a few seconds of a new speaker re-place all phones at once
    (Leggetter & Woodland 1995; diagonal covariances, solved row by row). ``prior`` frames of
    pseudo-data pull the transform towards the identity, which keeps it sane on short audio.

    Parameters
    ----------
    classes : list of int arrays
        State indices sharing one transform (e.g. silence, and all speech states).
    """
    occupancy, sums = component_statistics(model, feats, state_path)
    mu = model.means.astype(np.float64)
    ivar = 1.0 / np.maximum(model.variances.astype(np.float64), 1e-6)
    d = mu.shape[2]
    means = mu.copy()
    for states in classes:
        transform = mllr_transform(occupancy[states].reshape(-1), mu[states].reshape(-1, d),
                                   ivar[states].reshape(-1, d), sums[states].reshape(-1, d), prior)
        means[states] = apply_mllr(transform, mu[states])
    return model.with_means(means, name or f"{model.name}+mllr")


def mllr_transform(occupancy: np.ndarray, mu: np.ndarray, ivar: np.ndarray, sums: np.ndarray,
                   prior: float) -> np.ndarray:
    """The MLLR mean transform ``[b, A]`` (shape (d, d + 1)) shared by M Gaussians.

    Parameters
    ----------
    occupancy : (M,) frames each Gaussian explains; mu, ivar, sums : (M, d) its mean, inverse
        variance and posterior-weighted sum of frames. ``prior`` frames of pseudo-data at unit
        precision say "identity". Solved row by row (diagonal covariances).
    """
    d = mu.shape[1]
    g = occupancy
    xi = np.concatenate([np.ones((g.size, 1)), mu], axis=1)    # (M, d + 1)
    upper, lower = np.triu_indices(d + 1)
    gram = np.empty((d, d + 1, d + 1))   # sum_m g_m / var_md xi_m xi_m^T: symmetric, its upper triangle computed
    gram[:, upper, lower] = gram[:, lower, upper] = (g[:, None] * ivar).T @ (xi[:, upper] * xi[:, lower])
    rhs = (sums * ivar).T @ xi                                   # (d, d + 1): sum_m sum_t g_mt x_td / var_md xi_m
    identity = np.concatenate([np.zeros((d, 1)), np.eye(d)], axis=1)
    gram += prior * np.eye(d + 1)[None]
    rhs += prior * identity
    return np.linalg.solve(gram, rhs[:, :, None])[:, :, 0]      # row i = [b_i, A_i]


def apply_mllr(transform: np.ndarray, means: np.ndarray) -> np.ndarray:
    """``A mu + b`` for every mean of ``means`` (any leading shape, last axis d)."""
    ones = np.ones(means.shape[:-1] + (1,))
    return np.einsum("dj,...j->...d", transform, np.concatenate([ones, means], axis=-1))
