"""The result of audio analysis: timed words and phones, their triphones, and their files.

A :class:`Segmentation` is what stage 1 hands to every later stage (see docs/ARCHITECTURE.md,
"rewrite.audio (stage 1)"). Phones carry labels of :data:`rewrite.audio.phones.PHONE_SET`;
silences are explicit ``sil``/``sp`` phone intervals, because Video Rewrite cuts triphone clips
around silences too (a closed mouth before the first word is a mouth shape like any other).
Words hold only words: silence between them is simply not covered by any word interval.

Files (chosen by suffix, see :meth:`Segmentation.write` and :func:`read`):

* ``.TextGrid``: Praat's long text format, an IntervalTier ``words`` and an IntervalTier
  ``phones`` spanning ``[0, duration]``; time not covered by a word is written as an empty
  interval, as Praat and the Montreal Forced Aligner do. When the words have scores, a third
  IntervalTier ``confidence`` repeats the word intervals with each word's score as its text
  (``"0.83"``); guessed words and warnings have no place in a TextGrid and are not written. Reading accepts the long and the short text
  format, UTF-8 or UTF-16, tiers named ``words``/``word`` and ``phones``/``phone``/``phons``
  (also MFA's ``<speaker> - words``), and phone labels of any alphabet that
  :mod:`rewrite.audio.phones` maps (ARPAbet with stress, TIMIT, Festival, SAMPA, IPA); empty
  phone intervals read as ``sil``.
* ``.json``: ``{"duration": s, "words": [{"word", "start", "end", "score"?}],
  "phones": [{"phone", "start", "end", "score"?}], "guessed_words": [...], "warnings": [...]}``.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from rewrite.audio import phones as phoneset
from rewrite.errors import UserError

TIME_TOLERANCE = 1e-6
"""Seconds by which neighbouring intervals may overlap (float round-off in other tools' files)."""

_WORD_TIER_NAMES = ("words", "word")
_PHONE_TIER_NAMES = ("phones", "phone", "phons", "phonemes", "segments")
_NOT_WORDS = frozenset({"", "sil", "sp", "<sil>", "<eps>", "spn", "<unk>"})


class SegmentationError(UserError):
    """A segmentation is inconsistent, or a segmentation file is missing or malformed."""

    code = "bad_segmentation"


@dataclass(frozen=True)
class Interval:
    """A labelled stretch of time in seconds; ``score`` is a confidence in [0, 1] when known."""

    label: str
    start: float
    end: float
    score: float | None = None

    @property
    def duration(self) -> float:
        return self.end - self.start


@dataclass(frozen=True)
class Triphone:
    """A phone in its context: ``start``/``end`` are the times of the ``centre`` phone."""

    left: str
    centre: str
    right: str
    start: float
    end: float

    @property
    def name(self) -> str:
        """``"T-IY-P"`` style, the key by which triphone clips are looked up."""
        return f"{self.left}-{self.centre}-{self.right}"


@dataclass
class Segmentation:
    """Timed words and phones of one recording.

    Parameters
    ----------
    words
        Word intervals in time order, not overlapping, labels as in the transcript (normalised).
    phones
        Phone intervals in time order, not overlapping, labels from
        :data:`rewrite.audio.phones.PHONE_SET`, silences included.
    duration
        Length of the recording in seconds; every interval lies in ``[0, duration]``.
    guessed_words
        Words whose pronunciation came from letter-to-sound rules, not the dictionary.
    warnings
        Human-readable notes about doubtful parts (e.g. a transcript that fits badly).
    acoustic_fits
        First-pass fit of every acoustic model that aligned the recording, by model name, the
        one kept first (:func:`rewrite.audio.choice.fits`); not written to files, not compared.

    Raises
    ------
    SegmentationError
        When the intervals are out of order, overlap, fall outside the recording or carry
        phone labels outside the phone set.
    """

    words: list[Interval]
    phones: list[Interval]
    duration: float
    guessed_words: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    acoustic_fits: dict[str, float] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        self.words = list(self.words)
        self.phones = list(self.phones)
        self.guessed_words = list(self.guessed_words)
        self.warnings = list(self.warnings)
        if not (isinstance(self.duration, (int, float)) and math.isfinite(self.duration) and self.duration >= 0):
            raise SegmentationError(f"duration must be a finite number of seconds >= 0, not {self.duration!r}")
        _check_tier("words", self.words, self.duration)
        _check_tier("phones", self.phones, self.duration)
        bad = sorted({p.label for p in self.phones if not phoneset.is_phone(p.label)})
        if bad:
            raise SegmentationError(
                f"phone labels {', '.join(map(repr, bad))} are not in the phone set "
                "(39 ARPAbet phonemes without stress, sil, sp); map them with rewrite.audio.phones.to_phone"
            )

    def triphones(self) -> list[Triphone]:
        """One :class:`Triphone` per phone interval, in order, silences included.

        ``sp`` is reported as ``sil`` (a short pause looks like silence on the lips), and the
        context beyond either end of the recording is ``sil``.
        """
        labels = [phoneset.SIL if p.label == phoneset.SP else p.label for p in self.phones]
        context = [phoneset.SIL] + labels + [phoneset.SIL]
        return [
            Triphone(context[i], context[i + 1], context[i + 2], p.start, p.end)
            for i, p in enumerate(self.phones)
        ]

    def write(self, path: str | Path) -> Path:
        """Write to ``path``: ``.TextGrid`` or ``.json`` (by suffix, case-insensitive)."""
        path = Path(path)
        suffix = path.suffix.lower()
        if suffix == ".textgrid":
            text = _to_textgrid(self)
        elif suffix == ".json":
            text = json.dumps(_to_json(self), indent=1, ensure_ascii=False) + "\n"
        else:
            raise SegmentationError(f"{path}: cannot write a segmentation as {path.suffix or 'a file without suffix'}; use .TextGrid or .json")
        path.write_text(text, encoding="utf-8")
        return path


def read(path: str | Path, *, alphabet: str | None = None) -> Segmentation:
    """Read a segmentation from a ``.TextGrid`` or ``.json`` file.

    Parameters
    ----------
    path
        The file; its suffix (case-insensitive) selects the format.
    alphabet
        The phone alphabet of a TextGrid's phone tier (see :data:`rewrite.audio.phones.ALPHABETS`);
        None guesses it from the labels. JSON files must already use the phone set.

    Raises
    ------
    SegmentationError
        When the file is missing, of another format, malformed, or its labels cannot be mapped.
    """
    path = Path(path)
    if not path.is_file():
        raise SegmentationError(f"{path}: no such file; check the path")
    suffix = path.suffix.lower()
    if suffix == ".textgrid":
        return _from_textgrid(path, _decode(path), alphabet)
    if suffix == ".json":
        try:
            data = json.loads(_decode(path))
        except json.JSONDecodeError as exc:
            raise SegmentationError(f"{path}: not valid JSON ({exc}); write it with Segmentation.write") from None
        return _from_json(path, data)
    raise SegmentationError(f"{path}: unknown segmentation format {path.suffix!r}; use .TextGrid or .json")


# ---------------------------------------------------------------------------------- validation

def _check_tier(name: str, intervals: list[Interval], duration: float) -> None:
    previous_end = 0.0
    for i, iv in enumerate(intervals):
        if not isinstance(iv, Interval):
            raise SegmentationError(f"{name}[{i}] is a {type(iv).__name__}, not an Interval")
        where = f"{name}[{i}] {iv.label!r} ({iv.start}-{iv.end} s)"
        if not (math.isfinite(iv.start) and math.isfinite(iv.end)):
            raise SegmentationError(f"{where}: times must be finite numbers")
        if iv.end <= iv.start:
            raise SegmentationError(f"{where}: ends before it starts (or has no length)")
        if iv.start < previous_end - TIME_TOLERANCE:
            raise SegmentationError(f"{where}: overlaps the previous interval (ending at {previous_end} s); intervals must be in time order")
        if iv.start < -TIME_TOLERANCE or iv.end > duration + TIME_TOLERANCE:
            raise SegmentationError(f"{where}: lies outside the recording [0, {duration}] s")
        if iv.score is not None and not (isinstance(iv.score, (int, float)) and math.isfinite(iv.score)):
            raise SegmentationError(f"{where}: score must be a finite number or absent, not {iv.score!r}")
        previous_end = iv.end


# ---------------------------------------------------------------------------------- TextGrid

def _textgrid_string(text: str) -> str:
    return '"' + text.replace('"', '""') + '"'


def _tier_lines(name: str, intervals: list[Interval], duration: float) -> list[str]:
    """The long-format lines of one IntervalTier, gaps filled with empty intervals."""
    filled: list[tuple[float, float, str]] = []
    t = 0.0
    for iv in intervals:
        if iv.start > t + TIME_TOLERANCE:
            filled.append((t, iv.start, ""))
        filled.append((max(t, iv.start), iv.end, iv.label))
        t = iv.end
    if duration > t + TIME_TOLERANCE or not filled:
        filled.append((t, duration, ""))
    lines = [
        '        class = "IntervalTier" ',
        f"        name = {_textgrid_string(name)} ",
        "        xmin = 0 ",
        f"        xmax = {duration!r} ",
        f"        intervals: size = {len(filled)} ",
    ]
    for k, (start, end, label) in enumerate(filled, 1):
        lines += [
            f"        intervals [{k}]:",
            f"            xmin = {start!r} ",
            f"            xmax = {end!r} ",
            f"            text = {_textgrid_string(label)} ",
        ]
    return lines


def _to_textgrid(seg: Segmentation) -> str:
    lines = [
        'File type = "ooTextFile"',
        'Object class = "TextGrid"',
        "",
        "xmin = 0 ",
        f"xmax = {seg.duration!r} ",
        "tiers? <exists> ",
    ]
    tiers = [("words", seg.words), ("phones", seg.phones)]
    if any(w.score is not None for w in seg.words):
        tiers.append(("confidence", [Interval("" if w.score is None else f"{w.score:.2f}", w.start, w.end) for w in seg.words]))
    lines += [f"size = {len(tiers)} ", "item []: "]
    for k, (name, tier) in enumerate(tiers, 1):
        lines.append(f"    item [{k}]:")
        lines += _tier_lines(name, tier, seg.duration)
    return "\n".join(lines) + "\n"


def _decode(path: Path) -> str:
    raw = path.read_bytes()
    if raw.startswith((b"\xff\xfe", b"\xfe\xff")):
        return raw.decode("utf-16")
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise SegmentationError(f"{path}: not a text file in UTF-8 or UTF-16; save it as text (UTF-8)") from None


# Praat's text formats are a stream of numbers, "strings" ("" escapes a quote) and <flags>; the
# long format adds labels ("xmin =", "item [1]:") that Praat's own reader skips, and so do we.
_TOKEN = re.compile(r'"((?:[^"]|"")*)"|(<exists>|<absent>)|\[[^\]\n]*\]|([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)(?![\w.])|[^\s"<\[]+|<')


def _tokens(text: str) -> list[str | float]:
    out: list[str | float] = []
    for m in _TOKEN.finditer(text):
        string, flag, number = m.group(1), m.group(2), m.group(3)
        if string is not None:
            out.append(string.replace('""', '"'))
        elif flag is not None:
            out.append(flag)
        elif number is not None:
            out.append(float(number))
    return out


class _Stream:
    def __init__(self, path: Path, tokens: list[str | float]):
        self.path, self.tokens, self.pos = path, tokens, 0

    def _next(self, kind: type, what: str):
        if self.pos >= len(self.tokens):
            raise SegmentationError(f"{self.path}: TextGrid ends early (expected {what}); the file is truncated")
        token = self.tokens[self.pos]
        self.pos += 1
        if not isinstance(token, kind):
            raise SegmentationError(f"{self.path}: malformed TextGrid: expected {what}, found {token!r}")
        return token

    def number(self, what: str) -> float:
        return self._next(float, what)

    def string(self, what: str) -> str:
        return self._next(str, what)

    def count(self, what: str) -> int:
        value = self.number(what)
        if value != int(value) or value < 0:
            raise SegmentationError(f"{self.path}: malformed TextGrid: {what} is {value}, not a count")
        return int(value)


def _parse_textgrid(path: Path, text: str) -> tuple[float, float, dict[str, list[tuple[str, float, float]]]]:
    """``(xmin, xmax, {tier name: [(label, start, end)]})`` of the IntervalTiers of a TextGrid."""
    stream = _Stream(path, _tokens(text))
    if stream.tokens[:2] != ["ooTextFile", "TextGrid"]:
        raise SegmentationError(f"{path}: not a Praat TextGrid in text format (it must start with "
                                'File type = "ooTextFile" and Object class = "TextGrid"); save it from Praat as a text file')
    stream.pos = 2
    xmin, xmax = stream.number("xmin"), stream.number("xmax")
    tiers: dict[str, list[tuple[str, float, float]]] = {}
    if stream.string("<exists> or <absent>") == "<absent>":
        return xmin, xmax, tiers
    for _ in range(stream.count("the number of tiers")):
        kind, name = stream.string("tier class"), stream.string("tier name")
        stream.number("tier xmin"), stream.number("tier xmax")
        n = stream.count(f"the size of tier {name!r}")
        if kind == "IntervalTier":
            tiers.setdefault(name, _read_intervals(stream, n))
        elif kind == "TextTier":
            for _ in range(n):
                stream.number("point time"), stream.string("point mark")
        else:
            raise SegmentationError(f"{path}: malformed TextGrid: unknown tier class {kind!r}")
    return xmin, xmax, tiers


def _read_intervals(stream: _Stream, n: int) -> list[tuple[str, float, float]]:
    out = []
    for _ in range(n):
        start, end = stream.number("interval xmin"), stream.number("interval xmax")
        out.append((stream.string("interval text"), start, end))
    return out


def _find_tier(tiers: dict[str, list], names: tuple[str, ...]) -> list | None:
    for tier_name, intervals in tiers.items():
        key = tier_name.strip().lower()
        if key in names or key.rsplit(" - ", 1)[-1] in names:
            return intervals
    return None


def _score(text: str) -> float | None:
    try:
        value = float(text)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


def _from_textgrid(path: Path, text: str, alphabet: str | None) -> Segmentation:
    _, xmax, tiers = _parse_textgrid(path, text)
    word_tier = _find_tier(tiers, _WORD_TIER_NAMES)
    phone_tier = _find_tier(tiers, _PHONE_TIER_NAMES)
    if word_tier is None and phone_tier is None:
        raise SegmentationError(f"{path}: no tier named 'words' or 'phones' (found: {', '.join(map(repr, tiers)) or 'none'}); rename the tiers")
    scores = {(start, end): _score(label) for label, start, end in _find_tier(tiers, ("confidence",)) or []}
    words = [Interval(label.strip(), start, end, scores.get((start, end))) for label, start, end in word_tier or []
             if label.strip().lower() not in _NOT_WORDS and end > start]
    phones: list[Interval] = []
    if phone_tier:
        items = [(label, start, end) for label, start, end in phone_tier if end > start]
        labels = [label for label, _, _ in items]
        chosen = alphabet or phoneset.guess_alphabet(labels)
        if chosen is None:
            bad = phoneset.unknown_labels(labels, "arpabet")
            raise SegmentationError(f"{path}: phone labels {', '.join(map(repr, bad[:10]))} are not ARPAbet, SAMPA or IPA; relabel them")
        try:
            phones = [Interval(label, start, end) for label, start, end in phoneset.convert_intervals(items, chosen)]
        except ValueError as exc:
            raise SegmentationError(f"{path}: {exc}") from None
    try:
        return Segmentation(words, phones, xmax)
    except SegmentationError as exc:
        raise SegmentationError(f"{path}: {exc}") from None


# ---------------------------------------------------------------------------------- JSON

def _interval_json(key: str, iv: Interval) -> dict:
    item: dict = {key: iv.label, "start": iv.start, "end": iv.end}
    if iv.score is not None:
        item["score"] = iv.score
    return item


def _to_json(seg: Segmentation) -> dict:
    return {
        "duration": seg.duration,
        "words": [_interval_json("word", w) for w in seg.words],
        "phones": [_interval_json("phone", p) for p in seg.phones],
        "guessed_words": seg.guessed_words,
        "warnings": seg.warnings,
    }


def _intervals_from_json(path: Path, data: dict, tier: str, key: str) -> list[Interval]:
    items = data.get(tier, [])
    if not isinstance(items, list):
        raise SegmentationError(f"{path}: {tier!r} must be a list of objects")
    out = []
    for i, item in enumerate(items):
        if not isinstance(item, dict) or not isinstance(item.get(key), str):
            raise SegmentationError(f"{path}: {tier}[{i}] must be an object with a string {key!r}")
        start, end, score = item.get("start"), item.get("end"), item.get("score")
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (start, end)):
            raise SegmentationError(f"{path}: {tier}[{i}] needs numeric 'start' and 'end' (seconds)")
        if score is not None and (isinstance(score, bool) or not isinstance(score, (int, float))):
            raise SegmentationError(f"{path}: {tier}[{i}] 'score' must be a number")
        out.append(Interval(item[key], float(start), float(end), None if score is None else float(score)))
    return out


def _from_json(path: Path, data: object) -> Segmentation:
    if not isinstance(data, dict) or not ("words" in data or "phones" in data):
        raise SegmentationError(f"{path}: not a segmentation (expected an object with 'words' and 'phones')")
    words = _intervals_from_json(path, data, "words", "word")
    phones = _intervals_from_json(path, data, "phones", "phone")
    duration = data.get("duration")
    if duration is None:
        duration = max([iv.end for iv in words + phones], default=0.0)
    if isinstance(duration, bool) or not isinstance(duration, (int, float)):
        raise SegmentationError(f"{path}: 'duration' must be a number of seconds")
    lists = {}
    for key in ("guessed_words", "warnings"):
        value = data.get(key, [])
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise SegmentationError(f"{path}: {key!r} must be a list of strings")
        lists[key] = value
    try:
        return Segmentation(words, phones, float(duration), **lists)
    except SegmentationError as exc:
        raise SegmentationError(f"{path}: {exc}") from None
