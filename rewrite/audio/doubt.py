"""Doubtful parts of a forced alignment, named in plain words for the ``warnings`` of a result.

A forced aligner always returns *some* timing, also for a transcript that is not what the audio
says; these checks are what keeps a wrong alignment from passing silently. They read only the
Viterbi path through the transcript graph and the per-frame phone posteriors, never the acoustic
model's internals, so they hold for any model the decoder scores:

* words the aligner skipped (the audio does not seem to say them);
* speech the garbage path took (the transcript seems to lack a word there);
* filled pauses ("um", "uh") the transcript lacks, which the aligner timed as such (their phones
  are in the phone tier, so a dub's mouth moves there);
* words squeezed to the minimum duration (every state of every phone held for one frame: the
  path went through the word without the audio saying it);
* a non-silence phone held for longer than :data:`LONG_PHONE_SECONDS` (speech stretched over
  audio that does not fit it, typically after a misplaced word);
* words whose confidence (mean frame posterior of their phones) is below :data:`LOW_WORD_SCORE`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rewrite.audio import decode
from rewrite.audio.features import frame_time
from rewrite.audio.phones import SIL, SP
from rewrite.audio.segmentation import Interval

LONG_PHONE_SECONDS = 0.8
"""A non-silence phone longer than this is doubtful (the longest reference phone of the
``speech/`` recordings, spontaneous speech with hesitations, lasts 0.67 s)."""

LOW_WORD_SCORE = 0.05
"""Word confidence below which a word is reported as doubtful."""

UNTRANSCRIBED_SECONDS = 0.25
"""Garbage-path stretches shorter than this are not reported (a breath, a click)."""

_MAX_NAMED = 8   # words named per warning; the rest are counted


def doubts(words: Sequence[str], word_spans: Sequence[tuple[int, int, int]], word_items: Sequence[Interval],
           phones: Sequence[Interval], path: np.ndarray, graph: decode.Graph, untranscribed_word: int,
           noise: frozenset[int] = frozenset(), offset: float = 0.0, filled_pause_word: int | None = None) -> list[str]:
    """Warnings on the doubtful parts of one alignment (empty when nothing is doubtful).

    Parameters
    ----------
    words
        The transcript's words.
    word_spans, word_items
        The aligned words: ``(index in words, first frame, end frame)`` and their intervals
        (skipped words are absent).
    phones
        The aligned phone intervals.
    path, graph
        The Viterbi node path and the graph it runs through.
    untranscribed_word
        The ``node_word`` of the garbage nodes that take speech the transcript lacks.
    noise
        Indices of noise markers (``<cough>``): never squeezed or low-scored by speech.
    offset
        Seconds into the recording of the first frame: the times named are the recording's.
    filled_pause_word
        The ``node_word`` of the nodes of filled pauses the transcript lacks, if the graph has any.
    """
    out: list[str] = []
    word_index = [i for i, _, _ in word_spans]
    aligned = set(word_index)
    skipped = [i for i in range(len(words)) if i not in aligned]
    if skipped:
        out.append(f"not heard in the audio, left out of the alignment: {_name(words, skipped)}; "
                   "check the transcript there")
    segments = decode.segments(path, graph)
    stretches = _stretches(words, word_spans, segments, graph, untranscribed_word, UNTRANSCRIBED_SECONDS, offset)
    if stretches:
        out.append(f"speech not in the transcript at {stretches}: "
                   "words missing from the transcript? that speech is timed as silence")
    filled = (_stretches(words, word_spans, segments, graph, filled_pause_word, 0.0, offset)
              if filled_pause_word is not None else "")
    if filled:
        out.append(f"filled pauses (um, uh) not in the transcript at {filled}: aligned as such (their phones "
                   "are in the phone tier), the words around them kept their places")
    squeezed = squeezed_words(word_spans, path, noise)
    if squeezed:
        out.append(f"squeezed to the minimum duration (probably not said where aligned): {_name(words, squeezed, word_items, word_index, offset)}")
    long = [p for p in phones if p.label not in (SIL, SP) and p.duration > LONG_PHONE_SECONDS]
    if long:
        listed = ", ".join(f"{p.label} at {p.start + offset:.2f}-{p.end + offset:.2f} s" for p in long[:_MAX_NAMED])
        out.append(f"phones held implausibly long (over {LONG_PHONE_SECONDS} s): {listed}; the words around them are probably misplaced")
    low = [i for i in low_score_words(word_spans, word_items, noise) if i not in squeezed]
    if low:
        out.append(f"low confidence (score below {LOW_WORD_SCORE}): {_name(words, low, word_items, word_index, offset)}")
    return out


def _stretches(words: Sequence[str], word_spans: Sequence[tuple[int, int, int]],
               segments: Sequence[tuple[int, int, int]], graph: decode.Graph, node_word: int, min_seconds: float,
               offset: float) -> str:
    """``'1.20-1.80 s after 'seven' (word 4), ...'``: where the path's phone ``segments``
    (:func:`decode.segments`) run through the nodes of ``node_word`` for ``min_seconds`` or more
    (successive phones of them joined), at most :data:`_MAX_NAMED` named; empty when nowhere."""
    runs: list[list[int]] = []
    for a, b, node in segments:
        if graph.node_word[node] == node_word:
            if runs and runs[-1][1] == a:
                runs[-1][1] = b
            else:
                runs.append([a, b])
    named = []
    for a, b in runs:
        if frame_time(b) - frame_time(a) >= min_seconds:
            before = max((i for i, _, end in word_spans if end <= a), default=None)
            where = f"after {words[before]!r} (word {before + 1})" if before is not None else "before the first word"
            named.append(f"{frame_time(a) + offset:.2f}-{frame_time(b) + offset:.2f} s {where}")
    more = f" and {len(named) - _MAX_NAMED} more" if len(named) > _MAX_NAMED else ""
    return ", ".join(named[:_MAX_NAMED]) + more if named else ""


def squeezed_words(word_spans: Sequence[tuple[int, int, int]], path: np.ndarray,
                   noise: frozenset[int] = frozenset()) -> list[int]:
    """Words whose path holds every node for one frame only (no state repeated)."""
    return [i for i, a, b in word_spans if i not in noise and np.unique(path[a:b]).size == b - a]


def low_score_words(word_spans: Sequence[tuple[int, int, int]], word_items: Sequence[Interval],
                    noise: frozenset[int] = frozenset()) -> list[int]:
    """Words whose confidence is below :data:`LOW_WORD_SCORE`."""
    return [i for (i, _, _), item in zip(word_spans, word_items)
            if i not in noise and item.score is not None and item.score < LOW_WORD_SCORE]


def _name(words: Sequence[str], indices: Sequence[int], items: Sequence[Interval] = (),
          item_index: Sequence[int] = (), offset: float = 0.0) -> str:
    """``'seven' (word 4, at 1.20 s), ...``: which words, where (``offset`` s later), at most :data:`_MAX_NAMED`."""
    at = {i: item.start + offset for i, item in zip(item_index, items)}
    names = [f"{words[i]!r} (word {i + 1}" + (f", at {at[i]:.2f} s)" if i in at else ")") for i in indices[:_MAX_NAMED]]
    more = len(indices) - _MAX_NAMED
    return ", ".join(names) + (f" and {more} more" if more > 0 else "")
