"""The coverage report of a subject: what its footage can say, what it cannot, and what to record.

``SUBJECT_DIR/report.json`` (machine-readable) and ``SUBJECT_DIR/report.txt`` (the readable
summary, also printed by ``rewrite subject build`` and ``rewrite subject report``) list the
phonemes, viseme classes and triphones present with counts (usable clips only), the frames that
cannot be used and why, what is missing, and suggested sentences to record.

Missing triphones are judged against ordinary English, estimated by the triphones of the shipped
sentence pool (``rewrite/subject/data/sentences.txt``, read with CMUdict pronunciations through
:mod:`rewrite.audio.lexicon`): a subject missing ``ZH`` or ``OY`` will fall back on other mouths for
"measure" and "boy", and the report says so. The suggestions are a greedy set cover over the
pool: repeatedly the sentence adding the most missing coverage, missing phonemes counting
:data:`PHONEME_WEIGHT` times a missing triphone.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from rewrite.audio.phones import PHONEMES, SIL
from rewrite.subject.storage import Subject
from rewrite.subject.visemes import PHONES, VISEME_CLASSES

SENTENCE_POOL = Path(__file__).resolve().parent / "data" / "sentences.txt"
PHONEME_WEIGHT = 20
"""A missing phoneme is worth this many missing triphones when choosing sentences to suggest."""
MAX_SUGGESTIONS = 10
COMMON_TRIPHONES_SHOWN = 25


@dataclass(frozen=True)
class PoolSentence:
    """A sentence of the pool with the phonemes and triphones it would add."""

    text: str
    phonemes: frozenset[str]
    triphones: frozenset[str]


def sentence_triphones(phones: Sequence[str]) -> list[str]:
    """Triphone names of a phone sequence spoken alone (``sil`` before and after)."""
    padded = [SIL, SIL, *phones, SIL, SIL]
    return [f"{padded[i - 1]}-{padded[i]}-{padded[i + 1]}" for i in range(1, len(padded) - 1)]


def load_pool(path: Path = SENTENCE_POOL, pronounce: Callable[[str], list[str]] | None = None) -> list[PoolSentence]:
    """The sentence pool with each sentence's phonemes and triphones.

    ``pronounce`` maps a sentence to its phones; by default the first dictionary pronunciation of
    each word through :mod:`rewrite.audio.lexicon`.
    """
    pronounce = pronounce or _default_pronounce()
    pool = []
    for line in path.read_text(encoding="utf-8").splitlines():
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        phones = pronounce(text)
        pool.append(PoolSentence(text, frozenset(phones), frozenset(sentence_triphones(phones))))
    return pool


def _default_pronounce() -> Callable[[str], list[str]]:
    from rewrite.audio.lexicon import default_lexicon

    lexicon = default_lexicon()

    def pronounce(text: str) -> list[str]:
        return [phone for entry in lexicon.transcribe(text).entries if entry.pronunciations
                for phone in entry.pronunciations[0]]

    return pronounce


@lru_cache(maxsize=1)
def default_pool() -> tuple[PoolSentence, ...]:
    """:func:`load_pool` of the shipped pool, computed once per process."""
    return tuple(load_pool())


def suggest_sentences(missing_phonemes: set[str], missing_triphones: set[str], pool: Sequence[PoolSentence],
                      limit: int = MAX_SUGGESTIONS) -> list[dict]:
    """Greedy set cover: sentences that together add the most missing phonemes and triphones.

    Each round takes the sentence with the largest gain (``PHONEME_WEIGHT`` per new phoneme plus
    one per new triphone; ties go to the shorter sentence), until nothing more is gained or
    ``limit`` sentences are chosen.
    """
    phonemes, triphones = set(missing_phonemes), set(missing_triphones)
    remaining = list(pool)
    chosen = []
    while remaining and len(chosen) < limit and (phonemes or triphones):
        def gain(s: PoolSentence) -> tuple[int, int]:
            return (PHONEME_WEIGHT * len(s.phonemes & phonemes) + len(s.triphones & triphones), -len(s.text))

        best = max(remaining, key=gain)
        if gain(best)[0] == 0:
            break
        chosen.append({"text": best.text, "new_phonemes": sorted(best.phonemes & phonemes),
                       "new_triphones": sorted(best.triphones & triphones)})
        phonemes -= best.phonemes
        triphones -= best.triphones
        remaining.remove(best)
    return chosen


def unusable_frames(subject: Subject) -> dict:
    """Counts of frames without a usable face, by reason (:class:`rewrite.face.Status` names)."""
    from rewrite.face import Status

    frames = subject.frames
    codes = np.bincount(frames.status[~frames.present], minlength=len(Status))
    by_reason = {Status(code).name.lower(): int(n) for code, n in enumerate(codes) if n}
    per_video = {}
    for v, video in enumerate(subject.videos):
        mask = (frames.video == v) & ~frames.present
        if mask.any():
            per_video[video.id] = int(mask.sum())
    return {"total": int((~frames.present).sum()), "by_reason": by_reason, "by_video": per_video}


def coverage(subject: Subject, pool: Sequence[PoolSentence] | None = None) -> dict:
    """The coverage report of ``subject`` as a JSON-ready dict (see the module docstring)."""
    pool = default_pool() if pool is None else pool
    clips = subject.clips
    usable = clips.usable
    centres = clips.phones[usable, 2]
    phone_counts = Counter(PHONES[p] for p in centres)
    phonemes = {p: phone_counts.get(p, 0) for p in PHONEMES}
    visemes = {c.name: sum(phone_counts.get(p, 0) for p in c.phonemes) for c in VISEME_CLASSES}
    triphones = Counter(clips.name(i) for i in np.flatnonzero(usable))
    pool_triphones = Counter(t for s in pool for t in s.triphones)
    missing_triphones = {t for t in pool_triphones if t not in triphones}
    covered_tokens = sum(n for t, n in pool_triphones.items() if t in triphones)
    missing_phonemes = {p for p, n in phonemes.items() if n == 0}
    frames = subject.frames
    fps = {v.fps for v in subject.videos}
    return {
        "format_version": json.loads((subject.root / "subject.json").read_text())["version"],
        "videos": len(subject.videos),
        "frames": len(frames),
        "duration_s": round(sum(v.frames / v.fps for v in subject.videos), 2),
        "fps": sorted(fps),
        "clips": len(clips),
        "usable_clips": int(usable.sum()),
        "unusable_frames": unusable_frames(subject),
        "phonemes": phonemes,
        "missing_phonemes": sorted(missing_phonemes),
        "visemes": visemes,
        "missing_visemes": [name for name, n in visemes.items() if n == 0],
        "distinct_triphones": len(triphones),
        "triphones": dict(triphones.most_common()),
        "common_triphone_coverage": round(covered_tokens / max(1, sum(pool_triphones.values())), 4),
        "common_triphones_missing": [t for t, _ in pool_triphones.most_common() if t in missing_triphones][:COMMON_TRIPHONES_SHOWN],
        "suggested_sentences": suggest_sentences(missing_phonemes, missing_triphones, pool),
        "warnings": list(subject.warnings),
    }


def counted(n: int, noun: str) -> str:
    """``"1 video"``, ``"2 videos"``: a count with its noun in the right number (regular plurals)."""
    return f"{n} {noun}" if n == 1 else f"{n} {noun}s"


def summary_text(report: dict) -> str:
    """The readable summary of a :func:`coverage` report."""
    lines = [
        f"Subject: {counted(report['videos'], 'video')}, {counted(report['frames'], 'frame')} "
        f"({report['duration_s']:.1f} s), {report['usable_clips']} of {counted(report['clips'], 'triphone clip')} usable, "
        f"{counted(report['distinct_triphones'], 'distinct triphone')}.",
    ]
    unusable = report["unusable_frames"]
    if unusable["total"]:
        reasons = ", ".join(f"{n} {reason.replace('_', ' ')}" for reason, n in unusable["by_reason"].items())
        lines.append(f"Unusable frames: {unusable['total']} ({reasons}).")
    else:
        lines.append("Unusable frames: none.")
    present = sum(1 for n in report["phonemes"].values() if n)
    lines.append(f"Phonemes: {present} of {len(report['phonemes'])} present"
                 + (f"; missing {' '.join(report['missing_phonemes'])}" if report["missing_phonemes"] else "") + ".")
    lines.append(f"Viseme classes: {len(report['visemes']) - len(report['missing_visemes'])} of {len(report['visemes'])} present"
                 + (f"; missing {' '.join(report['missing_visemes'])}" if report["missing_visemes"] else "") + ".")
    rare = sorted((n, p) for p, n in report["phonemes"].items() if 0 < n < 5)
    if rare:
        lines.append("Thin phonemes (fewer than 5 clips): " + ", ".join(f"{p} {n}" for n, p in rare) + ".")
    lines.append(f"Common English triphones covered: {100 * report['common_triphone_coverage']:.0f}% "
                 "(of the triphones in the shipped sentence pool, by frequency).")
    if report["common_triphones_missing"]:
        lines.append("Most common missing triphones: " + " ".join(report["common_triphones_missing"][:12]) + ".")
    if report["suggested_sentences"]:
        lines.append("To fill the gaps, record the subject saying:")
        for s in report["suggested_sentences"]:
            adds = counted(len(s["new_triphones"]), "triphone")
            if s["new_phonemes"]:
                adds += f", {'phoneme' if len(s['new_phonemes']) == 1 else 'phonemes'} {' '.join(s['new_phonemes'])}"
            lines.append(f"  - \"{s['text']}\"  (adds {adds})")
    for warning in report["warnings"]:
        lines.append(f"Warning: {warning}")
    return "\n".join(lines)


def write_report(subject: Subject) -> dict:
    """Write ``report.json`` and ``report.txt`` into the subject directory; returns the report."""
    data = coverage(subject)
    (subject.root / "report.json").write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
    (subject.root / "report.txt").write_text(summary_text(data) + "\n", encoding="utf-8")
    return data


def summary(subject: Subject) -> str:
    """The readable summary of a subject: its ``report.txt``, or computed when that is missing."""
    path = subject.root / "report.txt"
    if path.is_file():
        return path.read_text(encoding="utf-8").rstrip("\n")
    return summary_text(coverage(subject))
