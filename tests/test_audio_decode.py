"""The Viterbi decoder against a plain dense Viterbi, and its bounded-memory block mode."""

from __future__ import annotations

import numpy as np
import pytest

from rewrite.audio import decode


def _chain_graph(n_nodes: int, rng: np.random.Generator, skips: bool) -> decode.Graph:
    """A left-to-right chain with self-loops and (optionally) skip edges, like an alignment graph."""
    b = decode.GraphBuilder()
    for n in range(n_nodes):
        b.add_node(state=n % 5, phone_label=f"p{n // 3}", word=n // 6, entry=n % 3 == 0)
        b.add_edge(n, n, float(np.log(rng.uniform(0.3, 0.9))))
        if n:
            b.add_edge(n - 1, n, float(np.log(rng.uniform(0.1, 0.7))))
        if skips and n >= 3 and n % 3 == 0:
            b.add_edge(n - 3, n, -2.0)
    b.init[0] = 0.0
    if skips:
        b.init[3] = -1.0
    b.final[n_nodes - 1] = 0.0
    return b.build(forward_only=True)


def _dense_viterbi(loglik: np.ndarray, g: decode.Graph) -> tuple[np.ndarray, float]:
    T, N = loglik.shape[0], g.n_nodes
    score = g.init_logp.astype(np.float64) + loglik[0, g.node_state]
    bp = np.zeros((T, N), dtype=np.int64)
    for t in range(1, T):
        new = np.full(N, -np.inf)
        for n in range(N):
            for e in range(g.pred_ptr[n], g.pred_ptr[n + 1]):
                s = score[g.pred_node[e]] + g.pred_logp[e]
                if s > new[n]:
                    new[n], bp[t, n] = s, g.pred_node[e]
        score = new + loglik[t, g.node_state]
    end = int(np.argmax(score + g.final_logp))
    total = float(score[end] + g.final_logp[end])
    path = [end]
    for t in range(T - 1, 0, -1):
        path.append(int(bp[t, path[-1]]))
    return np.array(path[::-1]), total


def _path_score(loglik: np.ndarray, g: decode.Graph, path: np.ndarray) -> float:
    total = g.init_logp[path[0]] + loglik[0, g.node_state[path[0]]]
    for t in range(1, path.size):
        edges = range(g.pred_ptr[path[t]], g.pred_ptr[path[t] + 1])
        total += max(g.pred_logp[e] for e in edges if g.pred_node[e] == path[t - 1])
        total += loglik[t, g.node_state[path[t]]]
    return float(total + g.final_logp[path[-1]])


@pytest.mark.parametrize("skips", [False, True])
def test_viterbi_finds_the_dense_optimum(skips):
    rng = np.random.default_rng(1)
    g = _chain_graph(24, rng, skips)
    loglik = rng.normal(0, 3, size=(80, 5)).astype(np.float32)
    path = decode.viterbi(loglik, g, beam=1e9)
    ref_path, ref_score = _dense_viterbi(loglik, g)
    assert path[0] in (0, 3) and path[-1] == g.n_nodes - 1
    assert np.all(np.diff(path) >= 0)  # left to right
    assert _path_score(loglik, g, path) == pytest.approx(ref_score, abs=1e-3)


def test_a_long_edge_is_followed_from_the_band():
    """The band's candidates end at the farthest reach of its live nodes (``Graph.reach``), not
    at a fixed jump after its last one: a long edge from early in the band is still taken."""
    rng = np.random.default_rng(2)
    b = decode.GraphBuilder()
    for n in range(30):
        b.add_node(state=n % 5, phone_label=f"p{n // 3}", word=n // 6, entry=n % 3 == 0)
        b.add_edge(n, n, float(np.log(rng.uniform(0.3, 0.9))))
        if n:
            b.add_edge(n - 1, n, float(np.log(rng.uniform(0.1, 0.7))))
    b.add_edge(1, 27, 0.0)   # the one long edge
    b.init[0] = 0.0
    b.final[29] = 0.0
    g = b.build(forward_only=True)
    assert g.reach[1] == 27 and g.reach[5] == 6 and g.reach[29] == 29
    loglik = rng.normal(0, 3, size=(12, 5)).astype(np.float32)   # too few frames for the chain alone
    path = decode.viterbi(loglik, g, beam=1e9)
    ref_path, ref_score = _dense_viterbi(loglik, g)
    assert 27 in path.tolist()
    assert _path_score(loglik, g, path) == pytest.approx(ref_score, abs=1e-3)


def test_blocks_with_partial_traceback_match_one_pass():
    """Decoding in short blocks (bounded memory) gives the one-pass path on well-separated data."""
    rng = np.random.default_rng(2)
    n_nodes = 300
    g = _chain_graph(n_nodes, rng, skips=False)
    # each node's state dominates for a random run of frames: a clear best path exists
    states = np.repeat(np.arange(n_nodes) % 5, rng.integers(2, 9, size=n_nodes))
    loglik = rng.normal(-10, 1, size=(states.size, 5)).astype(np.float32)
    loglik[np.arange(states.size), states] += 8.0
    whole = decode.viterbi(loglik, g, block=10**7)
    pieces = decode.viterbi(loglik, g, block=200, lag=60)
    assert whole[-1] == n_nodes - 1
    assert np.mean(whole == pieces) > 0.99


def test_no_path_when_too_few_frames():
    g = _chain_graph(12, np.random.default_rng(3), skips=False)
    path = decode.viterbi(np.zeros((5, 5), dtype=np.float32), g)
    assert np.all(path == -1)


def test_segments_split_repeated_phones_at_entry_states():
    b = decode.GraphBuilder()
    for k in range(3):
        b.add_node(k, "AA", -1, entry=k == 0)
    g = b.build(forward_only=False)
    path = np.array([0, 0, 1, 2, 0, 1, 1, 2])  # AA then AA again (re-entering state 0)
    assert decode.segments(path, g) == [(0, 4, 0), (4, 8, 0)]


@pytest.mark.parametrize("beam", [np.inf, 4.0])
def test_a_narrow_band_keeps_a_path_of_graph_edges(beam):
    """With the band capped at a few nodes (and a beam), the back-pointers kept for each frame's
    candidates still trace a path along edges of the graph, scored as the decoder found it."""
    rng = np.random.default_rng(4)
    g = _chain_graph(40, rng, skips=True)
    loglik = rng.normal(0, 3, size=(200, 5)).astype(np.float32)
    path = decode.viterbi(loglik, g, beam=beam, max_width=4)
    assert path[0] in (0, 3) and path[-1] == g.n_nodes - 1
    for t in range(1, path.size):
        edges = range(g.pred_ptr[path[t]], g.pred_ptr[path[t] + 1])
        assert path[t - 1] in g.pred_node[list(edges)]
    assert np.isfinite(_path_score(loglik, g, path))
    ref_path, ref_score = _dense_viterbi(loglik, g)
    assert _path_score(loglik, g, path) <= ref_score + 1e-3


def test_a_copied_fragment_is_the_graph_built_in_place():
    """:meth:`GraphBuilder.add_fragment` adds the nodes, edges and weights that building the
    fragment at that point adds (entries from the start too), so a transcript graph's pauses can
    be copied from one recording of them."""
    def enter(b: decode.GraphBuilder, node: int, entries: list[tuple[int, float]], logp: float) -> None:
        for n, w in entries:
            if n < 0:
                b.init[node] = max(b.init.get(node, decode.NEG_INF), w + logp)
            else:
                b.add_edge(n, node, w + logp)

    def pause(b: decode.GraphBuilder, entries: list[tuple[int, float]]) -> list[tuple[int, float]]:
        first = b.add_node(7, "sp", -1, entry=True)
        b.add_edge(first, first, -0.1)
        enter(b, first, entries, -3.0)
        second = b.add_node(8, "um", -3, entry=True)
        enter(b, second, [*entries, (first, -0.5)], -30.0)
        return [(first, -0.5), (second, -0.25)]

    fragment = decode.Fragment.record(pause)
    graphs = []
    for copy in (False, True):
        b = decode.GraphBuilder()
        word = b.add_node(1, "a", 0, entry=True)
        b.init[word] = 0.0
        entries = [(-1, -1.5), (word, -0.7)]
        exits = b.add_fragment(fragment, entries) if copy else pause(b, entries)
        last = b.add_node(2, "b", 1, entry=True)
        for n, w in exits:
            b.add_edge(n, last, w)
        b.final[last] = 0.0
        graphs.append(b.build(forward_only=True))
    built, copied = graphs
    for name in ("node_state", "pred_ptr", "pred_node", "pred_logp", "init_logp", "final_logp", "is_entry",
                 "node_phone", "node_word"):
        assert np.array_equal(getattr(built, name), getattr(copied, name)), name
    assert built.phone_labels == copied.phone_labels == ("a", "sp", "um", "b")
