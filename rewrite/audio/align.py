"""Forced alignment: the transcript's composite HMM, Viterbi through it, timed words and phones.

The composite HMM is ``[sil] word1 [sp] word2 [sp] ... wordN [sil]``: optional silence at both
ends, an optional one-state short pause between words (it shares the middle state of ``sil``),
and each word's alternative pronunciations as parallel branches; Viterbi chooses among all of
them. A noise marker of the transcript (``<cough>``, pronounced :data:`~rewrite.audio.phones.NOISE`)
is a one-state garbage model (:func:`with_garbage`) reported as ``sil``. Cross-word triphones
know the pause: a word's edge phones have silence as their outer context next to a pause, the
neighbour's phone otherwise (:func:`_add_pronunciation`). Filled pauses ("um" held 0.6 s) may run
their last phone on through the model's spoken-noise filler, and a pause may hold one the
transcript lacks (:func:`_filled_pause`, named in the warnings). The graph is left-to-right, so :func:`rewrite.audio.decode.viterbi` runs it with a moving
band in bounded memory and linear time, whatever the length of the audio.

A transcript with a word too many or too few: :func:`align_features` first aligns with a skip
around every word and an optional garbage model between words (:func:`transcript_graph`'s
``recover``), keeping that only where the model fits the speaker well enough to tell them apart
(:data:`RECOVER_MIN_SCORE`).

Confidence: each phone and word gets the mean frame posterior of its aligned phone
(:func:`rewrite.audio.decode.phone_posteriors`). Audio that does not say the transcript leaves
the aligned phones with little posterior mass, so the scores drop and :func:`align_features`
warns; :mod:`rewrite.audio.doubt` names the doubtful words. All of it reads only the decoder's
path and the per-frame phone scores, so it holds for either acoustic model (GMMs or Sphinx).
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass
from typing import TypeVar

import numba
import numpy as np

from rewrite.audio import decode, doubt
from rewrite.audio.acoustic import PhoneModel
from rewrite.audio.fastexp import exp_below_max
from rewrite.audio.features import HOP_SECONDS, frame_time
from rewrite.audio.lexicon import FILLED_PAUSES
from rewrite.audio.phones import NOISE, SIL
from rewrite.audio.segmentation import Interval

GARBAGE_FRAMES = 150
"""Longest stretch (10 ms frames) a noise marker's garbage model may take: a cough, a laugh."""

FILLER_LOGP = float(np.log(1e-8))
"""Log probability of a filler (noise, breath) in a pause: PocketSphinx's default ``-fillprob``."""

RECOVER_MIN_SCORE = 0.2
"""Median word score (a skipped word counting 0) an alignment with the recovery paths of
:func:`transcript_graph` must reach to be kept; below it the model fits the speaker too poorly
for a skip or a garbage stretch to be told from a word said, and the transcript is aligned again
without them (measured: docs/decisions/2026-12-17-transcript-recovery.md)."""

SKIP_LOGP = -50.0
"""Log probability of skipping one transcript word (a word the audio does not say); only one
word in a row can be skipped (docs/decisions/2026-12-17-transcript-recovery.md)."""

UNTRANSCRIBED_LOGP = -50.0
UNTRANSCRIBED_FRAME_LOGP = -2.0
"""Log probability of entering the garbage model for speech the transcript lacks, and of each of
its frames (so that a word's own slow end stays with the word)."""

UNTRANSCRIBED_WORD = -2
"""``node_word`` of the garbage nodes taking untranscribed speech (-1: pauses)."""

_T = TypeVar("_T")
_GRAPHS: dict[tuple, tuple[tuple[object, ...], decode.Graph]] = {}
_PAUSES: dict[tuple, tuple[tuple[object, ...], decode.Fragment]] = {}   # per model: :func:`_pause`
_GRAPHS_KEPT = 8   # transcript graphs kept (a few recordings' worth: first and adapted passes, speaker copies)

FILLED_PAUSE_LOGP = -30.0
"""Log probability of a filled pause the transcript lacks, in a pause between two words (tuned on
``acoustic_corpus`` and ``cold_corpus``, with and without their "um"s in the transcripts; -18 to
-50 measured: docs/decisions/2026-12-17-filled-pauses.md)."""

FILLED_PAUSE_PHONES = (("AH", "M"), ("AH",), ("ER",), ("M",))
"""What an untranscribed filled pause may be: "um", "uh", "er", "mm"."""

FILLED_PAUSE_WORD = -3
"""``node_word`` of the nodes of an untranscribed filled pause."""

_PAUSE_LOGP = float(np.log(0.5))   # taking the optional pause between words (skipping it: the same)


@dataclass(frozen=True)
class Alignment:
    """The outcome of one Viterbi pass: what :func:`align_features` and adaptation need."""

    phones: list[Interval]
    words: list[Interval]
    state_path: np.ndarray      # model state of every frame (-1 where nothing fits)
    warnings: list[str]
    recovery: bool = False      # kept through the recovery graph (the adapted pass aligns through the same graph)


def transcript_graph(model: PhoneModel, pronunciations: Sequence[Sequence[Sequence[str]]], *,
                     recover: Collection[int] = (), held: Collection[int] = ()) -> decode.Graph:
    """The composite HMM of a transcript.

    Parameters
    ----------
    pronunciations
        One entry per word: its alternative pronunciations, each a sequence of phones of the
        model (the aligner picks the best-fitting one).
    recover
        Indices of the words given the two paths that let an alignment recover from a
        transcript that differs from the audio: the word may be skipped (:data:`SKIP_LOGP`; the
        audio does not say it), and an optional garbage model (:data:`UNTRANSCRIBED_LOGP`) may
        take speech just before and after it (a word the transcript lacks; its nodes belong to
        word :data:`UNTRANSCRIBED_WORD`).
    held
        Indices of filled pauses ("um", "uh": :data:`rewrite.audio.lexicon.FILLED_PAUSES`):
        before a pause, their last phone may run on through the model's spoken-noise filler
        (``run_on_states``; :data:`FILLER_LOGP`, as a filler in a pause), reported as that
        phone. A held hum or vowel fits the spoken-noise filler better than the phone's own
        triphone, and without this the filler between the words took it and the word was
        squeezed.
    """
    builder = decode.GraphBuilder()
    sil_middle = model.states_of("sil")[1:2]   # the pause between words (:func:`_pause`)
    gap = _cached(_PAUSES, model, (), lambda: decode.Fragment.record(lambda b, entries: _pause(b, model, entries)))
    recover, held = frozenset(recover), frozenset(held)

    def untranscribed(entries: list[tuple[int, float]], index: int,
                      ending: Sequence[tuple[int, float]] = ()) -> list[tuple[int, float]]:
        """``entries`` plus the exit of a garbage model between word ``index - 1`` and ``index``,
        entered from those and from the ends of the word before (``ending``)."""
        if not ({index - 1, index} & recover):
            return entries
        node, leave = decode.add_phone(builder, model, "sil", UNTRANSCRIBED_WORD,
                                       [(n, w + UNTRANSCRIBED_LOGP) for n, w in [*entries, *ending]],
                                       states=[model.n_states + 1], loop_of=sil_middle[0])
        return entries + [(node, leave)]

    exits: list[tuple[int, float]] = [(-1, 0.0)]
    lead = decode.add_phone(builder, model, "sil", -1, exits)   # optional: the start also enters word 1
    into_word = untranscribed(exits + [lead], 0)   # entries of the next word after a pause (or none)
    direct: list[tuple[int, float]] = []           # entries of the next word straight from the one before
    skips: list[tuple[int, float]] = []            # entries of the next word that skip the one before it
    for index, prons in enumerate(pronunciations):
        left = _edge_phone(pronunciations, index - 1, -1)
        right = _edge_phone(pronunciations, index + 1, 0)
        sides = [_add_pronunciation(builder, model, pron, index, direct, into_word + skips, left, right) for pron in prons]
        to_next = [out for joined, _ in sides for out in joined]   # last phone in the next word's context
        to_pause = [out for _, paused in sides for out in paused]   # last phone before silence
        if index in held:   # a held last phone may run on through a filler
            to_pause += [_add_run_on(builder, model, paused, index, pron[-1], states)
                         for pron, (_, paused) in zip(prons, sides) if tuple(pron) != (NOISE,)
                         for states in model.run_on_states()]
        skipped = direct + into_word   # the entries of this word (never a skip): a skip around it starts there
        skips = [(n, w + SKIP_LOGP) for n, w in skipped] if index in recover and len(pronunciations) > 1 else []
        if index < len(pronunciations) - 1:
            into_pause = [(n, w + _PAUSE_LOGP) for n, w in to_pause]
            exits = builder.add_fragment(gap, into_pause)
            direct = [(n, w + _PAUSE_LOGP) for n, w in to_next]
            into_word = untranscribed(exits, index + 1, into_pause)
        else:
            into_word = untranscribed(to_pause, index + 1)
    tail = decode.add_phone(builder, model, "sil", -1, into_word + skips)   # optional: the utterance may also end with the last word
    for node, logp in into_word + skips + [tail]:
        if node >= 0:
            builder.final[node] = max(builder.final.get(node, decode.NEG_INF), logp)
    return builder.build(forward_only=True)


def _edge_phone(pronunciations: Sequence[Sequence[Sequence[str]]], index: int, end: int) -> str:
    """The first (``end`` 0) or last (-1) phone of word ``index``'s first pronunciation: the
    cross-word context of its neighbours; ``sil`` beyond the transcript or for a noise marker."""
    if not 0 <= index < len(pronunciations):
        return SIL
    phone = pronunciations[index][0][end]
    return SIL if phone == NOISE else phone


def _add_pronunciation(builder: decode.GraphBuilder, model: PhoneModel, pron: Sequence[str], word: int,
                       direct: list[tuple[int, float]], paused: list[tuple[int, float]], left: str,
                       right: str) -> tuple[list[tuple[int, float]], list[tuple[int, float]]]:
    """One pronunciation's phones in sequence (or a noise marker's garbage model), entered
    ``direct`` from the word before (its last phone is the first phone's left context) or after
    a pause (``paused``: silence is), and left into the next word (``right`` the last phone's
    context) or into a pause: ``(exits into the next word, exits into a pause)``.

    A triphone model has other senones for a phone next to silence: a word held before a pause
    ("um" with a 0.5 s hum) fits only its pause-side triphone
    (docs/decisions/2026-12-17-filled-pauses.md). The edge phones are doubled only where the
    two contexts give different states (never for the context-free GMMs).
    """
    if tuple(pron) == (NOISE,):
        exits = _add_garbage(builder, model, word, direct + paused)
        return exits, exits
    n = len(pron)

    def states(k: int, before: str, after: str) -> tuple[int, ...]:
        return tuple(model.states_of(pron[k], before, after, decode.word_position(k, n)))

    def chain(k: int, entries: list[tuple[int, float]], senones: tuple[int, ...]) -> tuple[int, float]:
        return decode.add_phone(builder, model, pron[k], word, entries, states=list(senones))

    sides = ((left, direct), (SIL, paused))      # (left context, entries)
    onward = ((right, True), (SIL, False))       # (right context, into the next word?)
    made: list[tuple[tuple[int, float], set[bool]]]
    if n == 1:   # its one phone has a word edge on both sides
        alone: dict[tuple[int, ...], tuple[list[tuple[int, float]], set[bool]]] = {}
        for before, entries in sides:
            keys = {}   # the states of each right context, each entered from ``entries`` once
            for after, into_next in onward:
                keys.setdefault(states(0, before, after), set()).add(into_next)
            for key, ways in keys.items():
                group = alone.setdefault(key, ([], set()))
                group[0].extend(entries)
                group[1].update(ways)
        made = [(chain(0, entries, key), ways) for key, (entries, ways) in alone.items() if entries]
    else:
        heads: dict[tuple[int, ...], list[tuple[int, float]]] = {}
        for before, entries in sides:
            heads.setdefault(states(0, before, pron[1]), []).extend(entries)
        inner = [chain(0, entries, key) for key, entries in heads.items() if entries]
        for k in range(1, n - 1):
            inner = [chain(k, inner, states(k, pron[k - 1], pron[k + 1]))]
        tails: dict[tuple[int, ...], set[bool]] = {}
        for after, into_next in onward:
            tails.setdefault(states(n - 1, pron[n - 2], after), set()).add(into_next)
        made = [(chain(n - 1, inner, key), ways) for key, ways in tails.items()]
    return [out for out, ways in made if True in ways], [out for out, ways in made if False in ways]


def _pause(builder: decode.GraphBuilder, model: PhoneModel, entries: list[tuple[int, float]]) -> list[tuple[int, float]]:
    """The optional pause between two words, entered from ``entries``: ``sil``'s middle state, or one
    of the model's filler HMMs (breath, noise: ``filler_states``; :data:`FILLER_LOGP`), reported as
    ``sp`` too, or a filled pause the transcript lacks (:func:`_filled_pause`); returns its exits.
    The same nodes between every two words: :func:`transcript_graph` copies one recording of it
    (:class:`rewrite.audio.decode.Fragment`)."""
    sil_middle = model.states_of("sil")[1:2]
    pause = decode.add_phone(builder, model, "sil", -1, entries, label="sp", states=sil_middle)
    fillers = [decode.add_phone(builder, model, "sil", -1, [(n, w + FILLER_LOGP) for n, w in entries],
                                label="sp", states=states)
               for states in model.filler_states()]
    return [pause] + fillers + _filled_pause(builder, model, entries + [pause], sil_middle)


def _filled_pause(builder: decode.GraphBuilder, model: PhoneModel, entries: list[tuple[int, float]],
                  sil_middle: list[int]) -> list[tuple[int, float]]:
    """An optional filled pause the transcript lacks ("um", "uh", "er", "mm":
    :data:`FILLED_PAUSE_PHONES`, in silence context), entered from ``entries`` with
    :data:`FILLED_PAUSE_LOGP` and followed by an optional pause; its nodes belong to word
    :data:`FILLED_PAUSE_WORD`. A final M may run on (:func:`_add_run_on`): a held hum fits the
    spoken-noise filler better than M; a vowel is not run on (the filler took the hum of an "um"
    as a held AH, a closed mouth as an open one). Only for a model with a run-on filler (without
    one a held hum fits no phone)."""
    if not model.run_on_states():
        return []
    into = [(n, w + FILLED_PAUSE_LOGP) for n, w in entries]
    exits = []
    for pron in FILLED_PAUSE_PHONES:
        _, paused = _add_pronunciation(builder, model, pron, FILLED_PAUSE_WORD, [], into, SIL, SIL)
        exits += paused
        if pron[-1] == "M":
            exits += [_add_run_on(builder, model, paused, FILLED_PAUSE_WORD, pron[-1], states)
                      for states in model.run_on_states()]
    after = decode.add_phone(builder, model, "sil", -1, [(n, w + _PAUSE_LOGP) for n, w in exits], label="sp",
                             states=sil_middle)
    return exits + [after]


def _add_run_on(builder: decode.GraphBuilder, model: PhoneModel, exits: list[tuple[int, float]], word: int,
                phone: str, states: Sequence[int]) -> tuple[int, float]:
    """A filler HMM continuing a held phone (entered from ``exits`` with :data:`FILLER_LOGP`),
    labelled and timed as that phone of word ``word``: its nodes are no phone entries, so the
    phone's interval runs on through them."""
    return decode.add_phone(builder, model, phone, word, [(n, w + FILLER_LOGP) for n, w in exits],
                            states=list(states), entry=False)


def _add_garbage(builder: decode.GraphBuilder, model: PhoneModel, word: int,
                 entries: list[tuple[int, float]]) -> list[tuple[int, float]]:
    """A chain of 1 to :data:`GARBAGE_FRAMES` garbage frames (the appended column of
    :func:`with_garbage`), reported as ``sil``; the bound keeps a marker from swallowing speech
    that the acoustic model fits poorly."""
    exits = []
    node = -1
    for k in range(GARBAGE_FRAMES):
        new = builder.add_node(model.n_states, SIL, word, entry=k == 0)
        for src, logp in entries if k == 0 else [(node, 0.0)]:
            if src < 0:
                builder.init[new] = max(builder.init.get(new, decode.NEG_INF), logp)
            else:
                builder.add_edge(src, new, logp)
        node = new
        exits.append((node, 0.0))
    return exits


def align_features(model: PhoneModel, feats: np.ndarray, words: Sequence[str],
                   pronunciations: Sequence[Sequence[Sequence[str]]], *, loglik: np.ndarray | None = None,
                   progress: Callable[[float], None] | None = None, offset: float = 0.0,
                   recover: bool = True) -> Alignment:
    """Force-align feature frames to a transcript.

    Parameters
    ----------
    feats : ndarray, shape (n_frames, 39)
    words : sequence of str
        The transcript words (labels of the word intervals).
    pronunciations
        Per word, its alternative pronunciations (see :func:`transcript_graph`).
    loglik : ndarray, optional
        ``model.log_likelihoods(feats)`` when the caller has it already.
    offset : float
        Seconds into the recording of the first frame (the stretch :func:`segment
        <rewrite.audio.segment>` analyses starts later when long non-speech was cut): the
        warnings name the recording's times. The intervals stay on the frames' time line.
    recover : bool
        Align through the recovery graph first (skips and garbage around every word,
        :func:`transcript_graph`), kept when its median word score reaches
        :data:`RECOVER_MIN_SCORE`; False: through the plain graph only (what that rule chose in
        the first pass of the same recording; the recovery graph after all if the plain one has
        no path).

    Returns
    -------
    Alignment
        When the audio is too short for the transcript (fewer 10 ms frames than the shortest
        path has states), the phones are spread evenly instead, with score 0 and a warning.
    """
    held = [i for i, word in enumerate(words) if word.lower() in FILLED_PAUSES]
    first = _graph(model, pronunciations, recover=recover, held=held)
    graph, state_ll, phone_ll, columns = decode.scored_graph(model, first, feats, loglik)
    scores = with_garbage(state_ll)   # scored once: the pass without recovery reuses the columns (the same states)
    posterior = decode.phone_posteriors(phone_ll)
    noise = frozenset(i for i, prons in enumerate(pronunciations) if (NOISE,) in map(tuple, prons))
    result = _viterbi_pass(model, graph, scores, posterior, words, progress)
    if result is None and not recover:   # no path through every word: the recovery graph may skip one
        return align_features(model, feats, words, pronunciations, loglik=loglik, progress=progress, offset=offset)
    if result is None:
        return _even_alignment(words, pronunciations, feats.shape[0])
    median = _median_score(result[3], result[4], len(words))
    if recover and median < RECOVER_MIN_SCORE and _recovers(result[0], result[1], result[3], len(words)):
        # the model fits too poorly to tell a skip from a word: align every word (a path that took
        # no skip and no garbage is also the plain graph's best, so that pass would return it again)
        plain = decode.onto_columns(model, _graph(model, pronunciations, recover=False, held=held), columns)
        again = _viterbi_pass(model, plain, scores, posterior, words, None)
        if again is not None:
            result, median = again, _median_score(again[3], again[4], len(words))
    recovery = recover and median >= RECOVER_MIN_SCORE
    graph, path, phones, word_spans, word_items = result
    warnings = []
    if word_items and median < model.mismatch_score:
        warnings.append(f"the transcript fits the audio badly (median word score {median:.2f}): "
                        "check that it is the transcript of this recording")
    warnings += doubt.doubts(words, word_spans, word_items, phones, path, graph, UNTRANSCRIBED_WORD, noise, offset,
                             FILLED_PAUSE_WORD)
    states = graph.node_state[path]
    return Alignment(phones, word_items, np.r_[columns, -1, -1][states], warnings, recovery)   # garbage frames: -1


def _graph(model: PhoneModel, pronunciations: Sequence[Sequence[Sequence[str]]], *, recover: bool,
           held: Collection[int] = ()) -> decode.Graph:
    """:func:`transcript_graph` (with recovery paths around every word, or none), built once for a
    model and its copies of the same :meth:`~rewrite.audio.acoustic.PhoneModel.graph_structure`:
    the Sphinx model's first and adapted passes align the same transcript through the same graph."""
    key = (recover, tuple(held), tuple(tuple(tuple(p) for p in prons) for prons in pronunciations))
    return _cached(_GRAPHS, model, key, lambda: transcript_graph(
        model, pronunciations, recover=range(len(pronunciations)) if recover else (), held=held))


def _cached(store: dict[tuple, tuple[tuple[object, ...], _T]], model: PhoneModel, key: tuple,
            make: Callable[[], _T]) -> _T:
    """``make()`` kept in ``store`` under ``key`` for ``model`` and every copy of it with the same
    :meth:`~rewrite.audio.acoustic.PhoneModel.graph_structure` (a few at a time)."""
    structure = model.graph_structure()
    full = (type(model), tuple(map(id, structure)), *key)
    hit = store.get(full)
    if hit is not None and all(a is b for a, b in zip(hit[0], structure)):   # ids of live objects only
        return hit[1]
    made = make()
    if len(store) >= _GRAPHS_KEPT:
        store.clear()
    store[full] = (structure, made)
    return made


def _median_score(word_spans: Sequence[tuple[int, int, int]], word_items: Sequence[Interval], n_words: int) -> float:
    """Median word score over the transcript, a skipped word counting as 0."""
    scores = dict(zip((i for i, _, _ in word_spans), (w.score for w in word_items)))
    return float(np.median([scores.get(i, 0.0) for i in range(n_words)])) if n_words else 0.0


def _recovers(graph: decode.Graph, path: np.ndarray, word_spans: Sequence[tuple[int, int, int]], n_words: int) -> bool:
    """Whether a path through a recovery graph took one of its recovery paths: skipped a word or
    went through the garbage model of untranscribed speech (every other path is also one of
    the plain graph's, with the same weights)."""
    return len({w for w, _, _ in word_spans}) < n_words or bool((graph.node_word[path] == UNTRANSCRIBED_WORD).any())


def _viterbi_pass(model: PhoneModel, graph: decode.Graph, scores: np.ndarray,
                  posterior: np.ndarray, words: Sequence[str], progress: Callable[[float], None] | None):
    """``(graph, path, phones, word spans, words)`` of one Viterbi pass through ``graph`` (its nodes
    on the columns of ``scores``), None if no path fits."""
    path = decode.viterbi(scores, graph, beam=model.alignment_beam, progress=progress)
    if path[0] < 0 and np.isfinite(model.alignment_beam):   # the beam pruned every path to the end
        path = decode.viterbi(scores, graph, progress=progress)
    if path[0] < 0:
        return None
    phone_post = posterior[np.arange(path.size), _phone_column(model, graph)[path]]
    sums = np.r_[0.0, np.cumsum(phone_post, dtype=np.float64)]   # a span's mean score from two entries
    phones, word_spans = _intervals(path, graph, sums)
    word_items = [Interval(words[w], frame_time(a), frame_time(b), float(sums[b] - sums[a]) / (b - a))
                  for w, a, b in word_spans]
    return graph, path, phones, word_spans, word_items


def with_garbage(loglik: np.ndarray) -> np.ndarray:
    """State log-likelihoods plus two columns: the garbage model of noise markers, and the same
    less :data:`UNTRANSCRIBED_FRAME_LOGP` for speech the transcript lacks.

    The garbage model is the uniform mixture of the given states (those the transcript graph
    uses, :func:`rewrite.audio.decode.scored_graph`; log of their mean likelihood): any sound,
    speech or not, fits it about as well as the states of a poorly fitting speaker's transcript
    (the best state of a frame less ``log n_states`` at worst), so it can take a
    cough or a cut-off word without being preferred over words the audio says. No constant
    was tuned: the training and tuning data have no noise markers.
    """
    out = np.empty((loglik.shape[0], loglik.shape[1] + 2), dtype=np.float32)
    out[:, :-2] = loglik
    _log_mean_exp(np.ascontiguousarray(loglik, dtype=np.float32), out[:, -2])
    out[:, -1] = out[:, -2] + UNTRANSCRIBED_FRAME_LOGP
    return out


@numba.njit(cache=True, fastmath=True, nogil=True)
def _log_mean_exp(loglik: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover - compiled
    """``out[t]``: the log of the mean of ``exp(loglik[t])`` (:func:`rewrite.audio.fastexp.exp_below_max`):
    one pass over the scores, where numpy's took three and temporaries of their size."""
    n = loglik.shape[1]
    diff = np.empty(n, dtype=np.float32)
    expd = np.empty(n, dtype=np.float32)
    shift = np.empty(n, dtype=np.int32)
    for t in range(loglik.shape[0]):
        top, total = exp_below_max(loglik[t], expd, diff, shift)
        out[t] = np.log(total / np.float32(n)) + top


def _phone_column(model: PhoneModel, graph: decode.Graph) -> np.ndarray:
    """For every graph node, the model phone index its posterior is read from."""
    columns = np.array([model.phone_index(label) for label in graph.phone_labels], dtype=np.int64)
    return columns[graph.node_phone]


def _intervals(path: np.ndarray, graph: decode.Graph,
               sums: np.ndarray) -> tuple[list[Interval], list[tuple[int, int, int]]]:
    """Phone intervals with scores (their frames' mean posterior; ``sums``: the cumulative
    posterior of the path's frames, from 0), and word spans ``(word index, first frame, end frame)``."""
    starts = decode.segment_starts(path, graph)
    ends = np.r_[starts[1:], path.size]
    nodes = path[starts]
    scores = (sums[ends] - sums[starts]) / (ends - starts)
    labels = graph.phone_labels
    phones = [Interval(labels[p], frame_time(a), frame_time(b), score)
              for p, a, b, score in zip(graph.node_phone[nodes].tolist(), starts.tolist(), ends.tolist(), scores.tolist())]
    word_spans: list[tuple[int, int, int]] = []
    for word, a, b in zip(graph.node_word[nodes].tolist(), starts.tolist(), ends.tolist()):
        if word < 0:
            continue
        if word_spans and word_spans[-1][0] == word:
            word_spans[-1] = (word, word_spans[-1][1], b)
        else:
            word_spans.append((word, a, b))
    return phones, word_spans


def _even_alignment(words: Sequence[str], pronunciations: Sequence[Sequence[Sequence[str]]],
                    n_frames: int) -> Alignment:
    """Too little audio for the transcript: spread the first pronunciations evenly, score 0."""
    duration = max(n_frames - 1, 1) * HOP_SECONDS  # the last frame is centred on the audio's end
    flat = [(w, SIL if p == NOISE else p) for w, prons in enumerate(pronunciations) for p in prons[0]]
    step = duration / max(1, len(flat))
    phones = [Interval(p, round(k * step, 6), round((k + 1) * step, 6), 0.0) for k, (_, p) in enumerate(flat)]
    word_items = []
    for w, label in enumerate(words):
        mine = [k for k, (owner, _) in enumerate(flat) if owner == w]
        word_items.append(Interval(label, phones[mine[0]].start, phones[mine[-1]].end, 0.0))
    warning = (f"the audio ({duration:.2f} s) is too short for the transcript ({len(flat)} phones): "
               "phone times are spread evenly and unreliable")
    return Alignment(phones, word_items, np.full(n_frames, -1), [warning])
