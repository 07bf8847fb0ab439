"""Viterbi decoding over composite HMM graphs, in bounded memory and linear time.

A decoding graph is a set of nodes, each one emitting HMM state, with weighted predecessor edges
(self-loops included). Forced alignment chains the phone HMMs of a transcript (optional pauses,
alternative pronunciations as parallel branches); free recognition loops over all phones.

The kernel is compiled with numba. Two things keep long audio cheap:

* **A moving band.** In a left-to-right graph (every edge goes forward) the live hypotheses at
  one frame form a band of consecutive nodes; only the band (at most ``max_width`` nodes, or
  narrower with a beam) and the nodes its edges reach are updated and only their back-pointers
  are stored, so work and memory per frame do not grow with the transcript.
* **Blocks with partial traceback.** Audio is decoded in blocks (30 s); at the end of a block the
  best path is traced back, everything but the last 10 s (the lag) is committed, and the next
  block restarts from the committed node. Memory is bounded by the block size, whatever the
  length of the audio; within a block the search is exact.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from functools import cached_property

import numba
import numpy as np

from rewrite.audio.acoustic import PhoneModel

NEG_INF = -np.inf


@dataclass(frozen=True)
class Graph:
    """A decoding graph in compressed form.

    Attributes
    ----------
    node_state : int32 (n_nodes,)
        Acoustic-model state emitted by each node.
    pred_ptr : int32 (n_nodes + 1,)
        Predecessors of node ``n`` are ``pred_node[pred_ptr[n]:pred_ptr[n + 1]]``.
    pred_node : int32 (n_edges,)
    pred_logp : float32 (n_edges,)
        Log transition probability of each edge (language-model weights already folded in).
    init_logp : float32 (n_nodes,)
        Log probability of starting in each node (-inf where a path cannot start).
    final_logp : float32 (n_nodes,)
        Log probability of ending after each node (-inf where a path cannot end).
    is_entry : bool (n_nodes,)
        True on the first state of a phone: entering it starts a new phone segment.
    node_phone : int32 (n_nodes,)
        Index into :attr:`phone_labels` of the phone the node belongs to.
    node_word : int32 (n_nodes,)
        Index of the transcript word the node belongs to, -1 for pauses and phone loops.
    phone_labels : tuple of str
    forward_only : bool
        Every non-self edge goes from a lower to a higher node index (alignment graphs), which
        enables the moving band.
    """

    node_state: np.ndarray
    pred_ptr: np.ndarray
    pred_node: np.ndarray
    pred_logp: np.ndarray
    init_logp: np.ndarray
    final_logp: np.ndarray
    is_entry: np.ndarray
    node_phone: np.ndarray
    node_word: np.ndarray
    phone_labels: tuple[str, ...]
    forward_only: bool

    @property
    def n_nodes(self) -> int:
        return int(self.node_state.shape[0])

    @cached_property
    def max_jump(self) -> int:
        """Longest forward edge, in node indices (how far the band can advance per frame); computed
        once per graph (a cached transcript graph is decoded by several passes)."""
        dst = np.repeat(np.arange(self.n_nodes), np.diff(self.pred_ptr))
        return int((dst - self.pred_node).max(initial=0))

    @cached_property
    def reach(self) -> np.ndarray:
        """For every node, the highest node one edge from it leads to (itself at least): the
        band's candidates end after the farthest reach of its live nodes, not ``max_jump``
        after its last one (a few words' skip edges are long; most nodes' edges are short)."""
        dst = np.repeat(np.arange(self.n_nodes, dtype=np.int32), np.diff(self.pred_ptr))
        out = np.arange(self.n_nodes, dtype=np.int32)
        np.maximum.at(out, self.pred_node, dst)
        return out


class GraphBuilder:
    """Accumulates nodes and edges, then freezes them into a :class:`Graph`."""

    def __init__(self) -> None:
        self.state: list[int] = []
        self.phone: list[int] = []
        self.word: list[int] = []
        self.entry: list[bool] = []
        self.preds: list[list[tuple[int, float]]] = []
        self.init: dict[int, float] = {}
        self.final: dict[int, float] = {}
        self.labels: list[str] = []
        self._label_index: dict[str, int] = {}

    def add_node(self, state: int, phone_label: str, word: int, entry: bool) -> int:
        if phone_label not in self._label_index:
            self._label_index[phone_label] = len(self.labels)
            self.labels.append(phone_label)
        self.state.append(state)
        self.phone.append(self._label_index[phone_label])
        self.word.append(word)
        self.entry.append(entry)
        self.preds.append([])
        return len(self.state) - 1

    def add_edge(self, src: int, dst: int, logp: float) -> None:
        self.preds[dst].append((src, logp))

    def add_fragment(self, fragment: Fragment, entries: list[tuple[int, float]]) -> list[tuple[int, float]]:
        """Append a copy of ``fragment`` entered from ``entries`` (node -1: the start); returns its
        exits. The nodes, edges and weights are those its ``build`` would add here, in the same order."""
        base = len(self.state) - 1   # the fragment's node k (k >= 1) is node base + k here
        for label in fragment.labels:
            if label not in self._label_index:
                self._label_index[label] = len(self.labels)
                self.labels.append(label)
        self.state += fragment.state
        self.phone += [self._label_index[label] for label in fragment.node_label]
        self.word += fragment.word
        self.entry += fragment.entry
        for node, preds in enumerate(fragment.preds, start=base + 1):
            row = []
            for src, logp in preds:
                if src:
                    row.append((src + base, logp))
                    continue
                for n, w in entries:   # the entries' edge: one per entry, its weight added
                    if n < 0:
                        self.init[node] = max(self.init.get(node, NEG_INF), w + logp)
                    else:
                        row.append((n, w + logp))
            self.preds.append(row)
        return [(node + base, logp) for node, logp in fragment.exits]

    def build(self, forward_only: bool) -> Graph:
        n = len(self.state)
        ptr = np.zeros(n + 1, dtype=np.int32)
        ptr[1:] = np.cumsum([len(p) for p in self.preds])
        pred_node = np.array([s for p in self.preds for s, _ in p], dtype=np.int32)
        pred_logp = np.array([w for p in self.preds for _, w in p], dtype=np.float32)
        init = np.full(n, NEG_INF, dtype=np.float32)
        final = np.full(n, NEG_INF, dtype=np.float32)
        for node, w in self.init.items():
            init[node] = w
        for node, w in self.final.items():
            final[node] = w
        return Graph(np.array(self.state, dtype=np.int32), ptr, pred_node, pred_logp, init, final,
                     np.array(self.entry, dtype=bool), np.array(self.phone, dtype=np.int32),
                     np.array(self.word, dtype=np.int32), tuple(self.labels), forward_only)


@dataclass(frozen=True)
class Fragment:
    """A piece of graph built once and copied wherever it recurs (:meth:`GraphBuilder.add_fragment`):
    a transcript graph holds the same pause between every two words, and building its nodes
    anew each time was ~40 % of the graph's cost (docs/decisions/2026-12-17-alignment-speed-round6-rest.md).
    Node 0 stands for the entries; the other nodes are numbered as built."""

    state: list[int]
    node_label: list[str]
    word: list[int]
    entry: list[bool]
    preds: list[list[tuple[int, float]]]   # per node k >= 1; an edge from node 0: from every entry
    exits: list[tuple[int, float]]
    labels: list[str]                      # the distinct labels in order of first use

    @classmethod
    def record(cls, build: Callable[[GraphBuilder, list[tuple[int, float]]], list[tuple[int, float]]]) -> Fragment:
        """The fragment ``build(builder, entries)`` adds, returning its exits. ``build`` may only add
        a constant to an entry's weight (once), which the copy adds to each real entry's: the
        weights are then exactly those of building it in place."""
        builder = GraphBuilder()
        builder.add_node(-1, "", -1, entry=False)   # node 0: the entries
        exits = build(builder, [(0, 0.0)])
        if builder.init or builder.final:
            raise ValueError("a fragment cannot start or end the graph")
        return cls(builder.state[1:], [builder.labels[p] for p in builder.phone[1:]], builder.word[1:],
                   builder.entry[1:], builder.preds[1:], exits, builder.labels[1:])


@numba.njit(cache=True, nogil=True)
def _viterbi_block(loglik, node_state, pred_ptr, pred_node, pred_logp, start, final,
                   use_final, forward_only, max_jump, reach, beam, max_width):
    """Beam-pruned Viterbi over one block of frames; returns (path, total score).

    Back-pointers are stored for the frame's candidate nodes (the band before pruning up to the
    farthest ``reach`` of its live nodes, at most ``max_width + max_jump`` of them), written as
    they are computed; pruning to the beam and the width cap is one more pass over the candidates,
    which also finds the next frame's reach."""
    n_frames = loglik.shape[0]
    n_nodes = node_state.shape[0]
    width_cap = min(n_nodes, max_width)
    stride = min(n_nodes, width_cap + max_jump) if forward_only else n_nodes
    prev = np.full(n_nodes, -np.inf, dtype=np.float64)
    cur = np.full(n_nodes, -np.inf, dtype=np.float64)
    bp_flat = np.empty(n_frames * stride, dtype=np.int32)   # read only where written (the path's nodes)
    band_lo = np.zeros(n_frames, dtype=np.int64)

    lo, hi, far = n_nodes, 0, 0
    best = -np.inf
    for n in range(n_nodes):
        if start[n] > -np.inf:
            prev[n] = start[n] + loglik[0, node_state[n]]
            if prev[n] > best:
                best = prev[n]
    for n in range(n_nodes):
        if prev[n] > -np.inf and prev[n] >= best - beam:
            lo = min(lo, n)
            hi = max(hi, n + 1)
        else:
            prev[n] = -np.inf
    if hi - lo > width_cap:
        for n in range(lo + width_cap, hi):
            prev[n] = -np.inf
        hi = lo + width_cap
    for n in range(lo, hi):
        if prev[n] > -np.inf:
            far = max(far, reach[n])

    for t in range(1, n_frames):
        if forward_only:
            c_lo, c_hi = lo, far + 1   # nodes past every live node's reach have no live predecessor
        else:
            c_lo, c_hi = 0, n_nodes
        band_lo[t] = c_lo
        row = t * stride - c_lo
        best = -np.inf
        best_node = c_lo
        for n in range(c_lo, c_hi):
            top = -np.inf
            arg = -1
            for e in range(pred_ptr[n], pred_ptr[n + 1]):
                s = prev[pred_node[e]] + pred_logp[e]
                if s > top:
                    top = s
                    arg = pred_node[e]
            if arg >= 0:
                top += loglik[t, node_state[n]]
                if top > best:
                    best = top
                    best_node = n
            cur[n] = top
            bp_flat[row + n] = arg
        threshold = best - beam
        new_lo, new_hi, far = c_hi, c_lo, 0
        for n in range(c_lo, c_hi):   # prune below the beam, and find the band of what survives
            if cur[n] >= threshold and cur[n] > -np.inf:
                if n < new_lo:
                    new_lo = n
                new_hi = n + 1
                far = max(far, reach[n])
            else:
                cur[n] = -np.inf
        if new_hi <= new_lo:  # nothing survives (cannot happen with finite scores): keep the best
            new_lo, new_hi = best_node, best_node + 1
            far = reach[min(best_node, n_nodes - 1)]
        if new_hi - new_lo > width_cap:  # histogram-style cap: keep a window around the best
            new_lo = max(new_lo, min(best_node - width_cap // 2, new_hi - width_cap))
            new_hi = new_lo + width_cap
            for n in range(c_lo, new_lo):
                cur[n] = -np.inf
            for n in range(new_hi, c_hi):
                cur[n] = -np.inf
            far = 0
            for n in range(new_lo, new_hi):
                if cur[n] > -np.inf:
                    far = max(far, reach[n])
        if forward_only:
            prev[lo:hi] = -np.inf
        else:
            prev[:] = -np.inf
        prev, cur = cur, prev
        lo, hi = new_lo, new_hi

    end = -1
    total = -np.inf
    for n in range(lo, hi):
        s = prev[n] + (final[n] if use_final else 0.0)
        if s > total:
            total = s
            end = n
    path = np.full(n_frames, -1, dtype=np.int32)
    if end < 0:
        return path, total
    node = end
    for t in range(n_frames - 1, 0, -1):
        path[t] = node
        node = bp_flat[t * stride + node - band_lo[t]]
    path[0] = node
    return path, total


def viterbi(loglik: np.ndarray, graph: Graph, *, beam: float = np.inf, max_width: int = 3000,
            block: int = 3000, lag: int = 1000, progress: Callable[[float], None] | None = None) -> np.ndarray:
    """Best node sequence through ``graph`` for the frames of ``loglik``.

    Parameters
    ----------
    loglik : ndarray, shape (n_frames, n_states)
        Per-frame state log-likelihoods (:meth:`rewrite.audio.acoustic.AcousticModel.log_likelihoods`).
    beam : float
        Hypotheses scoring more than ``beam`` below the frame's best are dropped. Forced
        alignment uses each model's ``alignment_beam``: 1000 nats for our GMMs (with a speaker
        they fit poorly the locally best hypotheses can lag behind the true one for seconds, and
        a narrower beam prunes the only path that reaches the end of the transcript), 300 nats
        for the Sphinx model; neither changed an alignment measured, and a pass the beam leaves
        without a path runs again without it.
    max_width : int
        At most this many consecutive nodes are kept per frame (bounds memory and work per
        frame; 3000 nodes are ~80 s of speech, more than one block can advance).
    block, lag : int
        Frames per block and frames left uncommitted at a block end (see module docstring).
    progress : callable, optional
        Called with the fraction of frames decoded after each block.

    Returns
    -------
    int32 ndarray, shape (n_frames,)
        Node of each frame; all -1 when no path through the graph fits the frames (for example
        fewer frames than the transcript has states).
    """
    n_frames = loglik.shape[0]
    path = np.full(n_frames, -1, dtype=np.int32)
    start = graph.init_logp.astype(np.float64)
    final = graph.final_logp.astype(np.float64)
    t0, max_jump, reach = 0, graph.max_jump, graph.reach
    while t0 < n_frames:
        t1 = min(n_frames, t0 + block)
        if n_frames - t1 < lag:  # avoid a tiny final block
            t1 = n_frames
        last = t1 == n_frames
        ll = np.ascontiguousarray(loglik[t0:t1], dtype=np.float32)
        sub, _ = _viterbi_block(ll, graph.node_state, graph.pred_ptr, graph.pred_node, graph.pred_logp,
                                start, final, last, graph.forward_only, max_jump, reach, beam, max_width)
        if sub[0] < 0:
            return np.full(n_frames, -1, dtype=np.int32)
        keep = t1 - t0 if last else (t1 - t0) - lag
        path[t0:t0 + keep] = sub[:keep]
        if not last:
            start = np.full(graph.n_nodes, NEG_INF)
            start[sub[keep]] = 0.0
        t0 += keep
        if progress is not None:
            progress(t0 / n_frames)
    return path


def segments(path: np.ndarray, graph: Graph) -> list[tuple[int, int, int]]:
    """Cut a node path into phone segments ``(first_frame, end_frame, first_node)``.

    A new segment starts wherever the path enters a phone's entry state from another node, so
    two successive instances of the same phone stay separate.
    """
    starts = segment_starts(path, graph)
    ends = np.r_[starts[1:], path.size]
    return list(zip(starts.tolist(), ends.tolist(), path[starts].tolist()))


def segment_starts(path: np.ndarray, graph: Graph) -> np.ndarray:
    """First frame of every phone segment of :func:`segments` (int64, empty for an empty path)."""
    if path.size == 0:
        return np.zeros(0, dtype=np.int64)
    return np.flatnonzero(np.r_[True, (path[1:] != path[:-1]) & graph.is_entry[path[1:]]])


def add_phone(builder: GraphBuilder, model: PhoneModel, phone: str, word: int,
              entries: list[tuple[int, float]], *, label: str | None = None,
              states: list[int] | None = None, loop_of: int | None = None,
              entry: bool = True) -> tuple[int, float]:
    """Append a left-to-right phone HMM whose entry state is reached from ``entries``.

    Parameters
    ----------
    entries : list of (node, log p)
        Where the phone can be entered from: a node and the log probability of the edge, or
        node ``-1`` for "the start of the utterance".
    label : str, optional
        The phone label to report (default ``phone``; ``sp`` reuses ``sil``'s states).
    states : list of int, optional
        The model states to chain (default: all three of ``phone``); a state beyond the model's
        (a garbage column appended to the log-likelihoods) needs ``loop_of``.
    loop_of : int, optional
        The model state whose self-loop probability every node uses (default: its own).
    entry : bool, optional
        False: the first node is no phone entry either (a held phone running on through these
        nodes stays one phone interval: :func:`segments`).

    Returns
    -------
    (node, log p)
        The exit: the last node and the log probability of leaving it.
    """
    states = model.states_of(phone) if states is None else states
    timing = states if loop_of is None else [loop_of] * len(states)
    log_loop, log_leave = loop_logs(model)
    node = -1
    for k, state in enumerate(states):
        new = builder.add_node(state, label or phone, word, entry=entry and k == 0)
        builder.add_edge(new, new, log_loop[timing[k]])
        if k == 0:
            for src, logp in entries:
                if src < 0:
                    builder.init[new] = max(builder.init.get(new, NEG_INF), logp)
                else:
                    builder.add_edge(src, new, logp)
        else:
            builder.add_edge(node, new, log_leave[timing[k - 1]])
        node = new
    return node, log_leave[timing[-1]]


_LOOP_LOGS: dict[int, tuple[np.ndarray, list[float], list[float]]] = {}


def loop_logs(model: PhoneModel) -> tuple[list[float], list[float]]:
    """Log probabilities of staying in and of leaving each state of ``model``, as lists of floats
    (computed once per self-loop array: a graph adds thousands of phones, and numpy on three
    elements at a time was most of :func:`add_phone`'s cost)."""
    loops = model.self_loop
    hit = _LOOP_LOGS.get(id(loops))
    if hit is None or hit[0] is not loops:
        wide = loops.astype(np.float64)
        if len(_LOOP_LOGS) >= 16:
            _LOOP_LOGS.clear()
        hit = _LOOP_LOGS[id(loops)] = (loops, np.log(wide).tolist(), np.log1p(-wide).tolist())
    return hit[1], hit[2]


def phone_posteriors(phone_ll: np.ndarray) -> np.ndarray:
    """Posterior probability of each phone at each frame, shape (n_frames, n_phones).

    A flat-prior softmax over the phones' best state scores (``phone_ll``, from
    :func:`scored_graph`): the confidence measure of alignment and recognition (a well-fitting
    phone owns most of the probability mass).
    """
    post = phone_ll - phone_ll.max(axis=1, keepdims=True)
    np.exp(post, out=post)
    post /= post.sum(axis=1, keepdims=True)
    return post


def scored_graph(model: PhoneModel, graph: Graph, feats: np.ndarray,
                 loglik: np.ndarray | None = None) -> tuple[Graph, np.ndarray, np.ndarray, np.ndarray]:
    """Score only the states a graph uses, and renumber its nodes onto those columns.

    A triphone model has thousands of states of which one transcript uses a few hundred, so
    the per-frame scores are computed for those only. Nodes beyond the model's states (the
    garbage columns of :func:`rewrite.audio.align.with_garbage`) map to the columns after them.

    Returns
    -------
    (graph, state_ll, phone_ll, columns)
        The renumbered graph; the log-likelihoods of its states, shape (n_frames, n_columns);
        the per-phone scores of the confidence measure, shape (n_frames, n_phones); and the
        model state of each column.
    """
    real = graph.node_state < model.n_states
    columns = np.unique(graph.node_state[real])
    if loglik is None:
        state_ll, phone_ll = model.frame_scores(feats, columns)
    else:
        state_ll, phone_ll = loglik[:, columns], model.phone_log_likelihoods(loglik)
    return onto_columns(model, graph, columns), np.ascontiguousarray(state_ll), phone_ll, columns


def onto_columns(model: PhoneModel, graph: Graph, columns: np.ndarray) -> Graph:
    """``graph`` renumbered onto ``columns`` (sorted model states holding all of its states), so
    that another graph over the same states reuses the scores of :func:`scored_graph`; nodes
    beyond the model's states (garbage columns) map, in order, to the columns after them."""
    real = graph.node_state < model.n_states
    node_state = np.empty(graph.n_nodes, dtype=np.int32)
    node_state[real] = np.searchsorted(columns, graph.node_state[real])
    node_state[~real] = columns.size + graph.node_state[~real] - model.n_states
    return replace(graph, node_state=node_state)


def word_position(k: int, n: int) -> str:
    """Where phone ``k`` of an ``n``-phone word sits, as triphone models key it: ``s`` (a word of
    one phone), ``b`` (begin), ``e`` (end) or ``i`` (internal)."""
    return "s" if n == 1 else "b" if k == 0 else "e" if k == n - 1 else "i"


def add_phone_chain(builder: GraphBuilder, model: PhoneModel, phones: Sequence[str], word: int,
                    entries: list[tuple[int, float]], left: str | None = None,
                    right: str | None = None) -> tuple[int, float]:
    """Append the phones of one pronunciation in sequence; returns the exit of the last one.

    ``left``/``right``: the phones before and after the word (``sil`` at the ends), for a model
    with context-dependent states (word-internal and cross-word triphones); None for none.
    """
    exit_ = entries
    n = len(phones)
    for k, phone in enumerate(phones):
        before = phones[k - 1] if k > 0 else left
        after = phones[k + 1] if k < n - 1 else right
        states = model.states_of(phone, before, after, word_position(k, n))
        exit_ = [add_phone(builder, model, phone, word, exit_, states=states)]
    return exit_[0]
