"""Transcript normalisation: written text -> the words a speaker says, with where each came from.

Forced alignment needs the words as spoken ("$5" is "five dollars", "1990s" is "nineteen
nineties"), each a key of the pronouncing dictionary: lower case, apostrophes inside words kept
("don't", "o'clock"), punctuation gone. Every word keeps the character span of the written token
it came from, so an editor's transcript can be mapped back onto the alignment.

What is done, in order:

* Unicode: NFKC; typographic quotes and dashes become ASCII; accents are dropped ("café" ->
  "cafe"); scripts without Latin letters and emoji have no spoken form here and are reported in
  :attr:`Normalized.skipped`.
* Numbers: cardinals ("1,024", "-3"), decimals ("3.14" -> "three point one four"), ordinals
  ("2nd", "21st"), years ("1066", "1990", "2005"), decades ("1990s", "80s"), clock times
  ("3:05"), money ("$5.50", "£3", "€1m"), percentages, leading-zero and very long digit strings
  read digit by digit ("007").
* Symbols: ``& @ + = % # °`` as words; anything else is punctuation.
* Hyphens and slashes split words ("state-of-the-art"), unless the dictionary knows the whole
  ("x-ray"), see ``is_known``.
* Letters: an all-capitals word the dictionary does not know ("FBI") is spelled letter by letter;
  letters and digits mixed ("mp3") are split.
* Leading/trailing apostrophes are quotation marks unless the dictionary knows the word with them
  ("'cause", "students'").
* Noise markers: a bracketed group (``<VOCNOISE>``, ``[laughter]``, ``{breath}``, as transcription
  conventions write non-speech and cut-off words) is one token, lower case with its brackets
  (``<vocnoise>``): not words to pronounce, but a sound to leave room for
  (:func:`is_noise_marker`; the lexicon gives it a garbage model).
"""

from __future__ import annotations

import re
import unicodedata
from collections.abc import Callable
from dataclasses import dataclass, field

__all__ = ["Token", "Normalized", "normalize", "is_noise_marker", "number_words", "ordinal_words", "year_words"]


@dataclass(frozen=True)
class Token:
    """One spoken word and the span ``text[start:end]`` of the written token it came from."""

    word: str
    start: int
    end: int


@dataclass
class Normalized:
    """The words of a transcript (:attr:`tokens`) and the written pieces that have none."""

    tokens: list[Token]
    skipped: list[str] = field(default_factory=list)

    @property
    def words(self) -> list[str]:
        return [t.word for t in self.tokens]


# ---------------------------------------------------------------------------------- numbers

_ONES = ["zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten",
         "eleven", "twelve", "thirteen", "fourteen", "fifteen", "sixteen", "seventeen", "eighteen",
         "nineteen"]
_TENS = ["", "", "twenty", "thirty", "forty", "fifty", "sixty", "seventy", "eighty", "ninety"]
_SCALES = [(10**12, "trillion"), (10**9, "billion"), (10**6, "million"), (1000, "thousand")]
_ORDINAL_IRREGULAR = {"one": "first", "two": "second", "three": "third", "five": "fifth", "eight": "eighth",
                      "nine": "ninth", "twelve": "twelfth"}
_MAX_CARDINAL = 10**15


def number_words(n: int) -> list[str]:
    """Cardinal ``n`` as words: ``1024`` -> ``["one", "thousand", "twenty", "four"]``.

    Negative numbers get "minus"; from 10**15 on the digits are read one by one, as people do
    with serial numbers.
    """
    if n < 0:
        return ["minus"] + number_words(-n)
    if n >= _MAX_CARDINAL:
        return [_ONES[int(d)] for d in str(n)]
    if n < 20:
        return [_ONES[n]]
    if n < 100:
        tens, ones = divmod(n, 10)
        return [_TENS[tens]] + ([_ONES[ones]] if ones else [])
    if n < 1000:
        hundreds, rest = divmod(n, 100)
        return [_ONES[hundreds], "hundred"] + (number_words(rest) if rest else [])
    for scale, name in _SCALES:
        if n >= scale:
            high, rest = divmod(n, scale)
            return number_words(high) + [name] + (number_words(rest) if rest else [])
    raise AssertionError(n)


def ordinal_words(n: int) -> list[str]:
    """Ordinal ``n``: ``21`` -> ``["twenty", "first"]``, ``100`` -> ``["one", "hundredth"]``."""
    words = number_words(n)
    last = words[-1]
    if last in _ORDINAL_IRREGULAR:
        words[-1] = _ORDINAL_IRREGULAR[last]
    elif last.endswith("y"):
        words[-1] = last[:-1] + "ieth"
    else:
        words[-1] = last + "th"
    return words


def year_words(n: int) -> list[str]:
    """A year as said: 1066 "ten sixty six", 1905 "nineteen oh five", 1900 "nineteen hundred",
    2000 "two thousand", 2005 "two thousand five", 2019 "twenty nineteen"."""
    high, low = divmod(n, 100)
    if n % 1000 < 10 and (n // 1000) % 10 != 0 and high % 10 == 0:  # 2000-2009, 1000-1009
        return number_words(n)
    if low == 0:
        return number_words(high) + ["hundred"]
    return number_words(high) + (["oh"] if low < 10 else []) + number_words(low)


def _plural(words: list[str]) -> list[str]:
    """"nineteen ninety" -> "nineteen nineties"; "eighty" -> "eighties"; "six" -> "sixes"."""
    last = words[-1]
    if last.endswith("y"):
        last = last[:-1] + "ies"
    elif last.endswith(("x", "s")):
        last += "es"
    else:
        last += "s"
    return words[:-1] + [last]


def _digits(text: str) -> list[str]:
    return [_ONES[int(d)] for d in text]


_CURRENCY = {"$": ("dollar", "dollars", "cent", "cents"), "£": ("pound", "pounds", "penny", "pence"),
             "€": ("euro", "euros", "cent", "cents"), "¥": ("yen", "yen", "sen", "sen")}
_MAGNITUDE = {"k": "thousand", "m": "million", "bn": "billion", "b": "billion", "t": "trillion"}
_SYMBOLS = {"&": "and", "@": "at", "+": "plus", "=": "equals", "%": "percent", "#": "number",
            "°": "degrees"}


def _integer_words(text: str) -> list[str]:
    """Digits (commas allowed) as a cardinal; leading zeros mean digits read one by one."""
    digits = text.replace(",", "")
    if len(digits) > 1 and digits.startswith("0"):
        return _digits(digits)
    return number_words(int(digits))


def _decimal_words(text: str) -> list[str]:
    whole, _, fraction = text.partition(".")
    head = _integer_words(whole) if whole else ["zero"]
    return head + (["point"] + _digits(fraction) if fraction else [])


def _money_words(symbol: str, amount: str, magnitude: str) -> list[str]:
    one, many, sub_one, sub_many = _CURRENCY[symbol]
    whole, _, fraction = amount.replace(",", "").partition(".")
    if magnitude:  # "$1.5m": one point five million dollars
        return _decimal_words(amount.replace(",", "")) + [_MAGNITUDE[magnitude.lower()], many]
    words = _integer_words(whole or "0") + [one if whole.lstrip("0") == "1" else many]
    cents = int(fraction[:2].ljust(2, "0")) if fraction else 0  # "$5.5" is five dollars fifty
    if cents:
        words += ["and"] + number_words(cents) + [sub_one if cents == 1 else sub_many]
    return words


# One written token. Alternatives are tried in order; the named group that matched says the kind.
_TOKEN = re.compile(
    r"""
    (?P<money>[$£€¥])(?P<amount>\d[\d,]*(?:\.\d+)?)(?P<magnitude>bn|[kmbt])?(?!\w)
  | (?P<hours>\d{1,2}):(?P<minutes>\d{2})(?!\d)
  | (?P<ordinal>\d[\d,]*)(?:st|nd|rd|th)(?![a-z])
  | (?P<decade>\d{2}|\d{4})'?s(?![a-z])
  | (?P<number>(?<![\w.])-?(?:\d{1,3}(?:,\d{3})+|\d+)(?:\.\d+)?|(?<!\w)-?\.\d+|\d+)(?P<percent>\s?%)?
  | (?P<word>[a-z]+(?:['.][a-z]+)*'?)
  | (?P<symbol>[&@+=%#°])
    """,
    re.IGNORECASE | re.VERBOSE,
)
_TYPOGRAPHIC = str.maketrans({"\u2018": "'", "\u2019": "'", "\u02bc": "'", "`": "'", "\u00b4": "'",
                              "\u2013": "-", "\u2014": "-", "\u2212": "-", "\u201c": '"', "\u201d": '"'})
_OUTER_PUNCTUATION = "\"()[]{}<>,;:!?.-_/*~"
_NOISE_MARKER = re.compile(r"<[^<>]*[^<>\s][^<>]*>|\[[^\[\]]*[^\[\]\s][^\[\]]*\]|\{[^{}]*[^{}\s][^{}]*\}")
_BRACKETS = {"<": ">", "[": "]", "{": "}"}


def is_noise_marker(word: str) -> bool:
    """True for a noise-marker token of :func:`normalize` (``<vocnoise>``, ``[noise]``, ``{breath}``)."""
    return len(word) > 2 and _BRACKETS.get(word[0]) == word[-1]


def _fold(text: str) -> str:
    """``text`` with the same length, typographic quotes/dashes in ASCII and accents dropped
    (one character for one, so that spans stay valid): "café" -> "cafe", "１" -> "1"."""
    out = []
    for ch in text.translate(_TYPOGRAPHIC):
        if not ch.isascii():
            base = [c for c in unicodedata.normalize("NFKD", ch) if not unicodedata.combining(c)]
            if len(base) == 1 and base[0].isascii():
                ch = base[0]
        out.append(ch)
    return "".join(out)


def _number_token_words(m: re.Match) -> list[str]:
    text = m.group("number")
    negative = text.startswith("-")
    body = text.lstrip("-")
    plain = body.replace(",", "")
    if "." in body:
        words = _decimal_words(plain)
    elif "," not in body and len(plain) == 4 and 1000 <= int(plain) <= 2099 and not negative:
        words = year_words(int(plain))
    else:
        words = _integer_words(body)
    return (["minus"] if negative else []) + words + (["percent"] if m.group("percent") else [])


def _spoken(m: re.Match, is_known: Callable[[str], bool], spell_capitals: bool) -> list[str]:
    """The spoken words of one matched written token."""
    if m.group("money"):
        return _money_words(m.group("money"), m.group("amount"), m.group("magnitude") or "")
    if m.group("hours") is not None:
        hours, minutes = int(m.group("hours")), int(m.group("minutes"))
        if minutes == 0:
            return number_words(hours) + ["o'clock"]
        return number_words(hours) + (["oh"] if minutes < 10 else []) + number_words(minutes)
    if m.group("ordinal") is not None:
        return ordinal_words(int(m.group("ordinal").replace(",", "")))
    if m.group("decade") is not None:
        digits = m.group("decade")
        return _plural(year_words(int(digits)) if len(digits) == 4 else number_words(int(digits)))
    if m.group("number") is not None:
        return _number_token_words(m)
    if m.group("symbol"):
        return [_SYMBOLS[m.group("symbol")]]
    return _word(m.group("word"), is_known, spell_capitals)


def _word(written: str, is_known: Callable[[str], bool], spell_capitals: bool) -> list[str]:
    word = written.lower()
    if is_known(word):
        return [word]
    word = word.strip("'")  # a closing quotation mark
    if "." in word:  # "e.g", "u.s": letters separated by dots
        return [word + "."] if is_known(word + ".") else [part for part in word.split(".") if part]
    if spell_capitals and written.strip("'").isupper() and len(word) > 1 and "'" not in word and not is_known(word):
        return list(word)  # an unknown acronym is spelled
    return [word]


def _never_known(_: str) -> bool:
    return False


def _is_spoken_char(ch: str) -> bool:
    """Letters and digits of any script, and pictographs: what a reader would expect to hear."""
    category = unicodedata.category(ch)
    return category[0] in "LN" or category == "So"


def normalize(text: str, *, is_known: Callable[[str], bool] | None = None) -> Normalized:
    """The spoken words of a transcript, each with the span of the written token it came from.

    Parameters
    ----------
    text
        Any transcript: sentences, numbers, symbols, emoji; empty is fine (no tokens).
    is_known
        Whether the pronouncing dictionary has a word (e.g. ``Lexicon.__contains__``). It keeps
        dictionary words whole that would otherwise be split, stripped or spelled ("x-ray",
        "'cause", "students'", "fbi"). Without it, hyphenated words are split and unknown
        all-capital words spelled.

    Returns
    -------
    Normalized
        ``tokens`` (lower-case words; a number gives several words sharing one span) and
        ``skipped``: written pieces with no spoken form here (emoji, other scripts).

    Examples
    --------
    >>> normalize("Don't pay $5.50 on the 2nd!").words
    ["don't", 'pay', 'five', 'dollars', 'and', 'fifty', 'cents', 'on', 'the', 'second']
    """
    known = is_known or _never_known
    folded = _fold(text)
    letters = [ch for ch in folded if ch.isalpha()]
    # in a transcript typed in capitals, capitals say nothing about acronyms
    spell_capitals = sum(ch.isupper() for ch in letters) <= len(letters) / 2
    folded = _unquote(folded, known)
    tokens: list[Token] = []
    skipped: list[str] = []
    for m in _NOISE_MARKER.finditer(folded):
        tokens.append(Token(m.group()[0] + " ".join(m.group()[1:-1].lower().split()) + m.group()[-1], m.start(), m.end()))
    folded = _NOISE_MARKER.sub(lambda m: " " * len(m.group()), folded)
    for chunk in re.finditer(r"\S+", folded):
        core = chunk.group().strip(_OUTER_PUNCTUATION)
        if core and known(core.lower()):  # dictionary words with hyphens or apostrophes
            begin = chunk.start() + chunk.group().index(core)
            tokens.append(Token(core.lower(), begin, begin + len(core)))
            continue
        pos = chunk.start()
        for m in _TOKEN.finditer(folded, chunk.start(), chunk.end()):
            _note_unspoken(text, folded, pos, m.start(), skipped)
            tokens += [Token(w, m.start(), m.end()) for w in _spoken(m, known, spell_capitals)]
            pos = m.end()
        _note_unspoken(text, folded, pos, chunk.end(), skipped)
    return Normalized(sorted(tokens, key=lambda t: t.start), skipped)


def _unquote(folded: str, known: Callable[[str], bool]) -> str:
    """Blank apostrophes used as single quotation marks around a word ('words' -> words)."""
    chars = list(folded)
    for chunk in re.finditer(r"\S+", folded):
        core = chunk.group().strip(_OUTER_PUNCTUATION)
        if len(core) > 2 and core[0] == core[-1] == "'" and not known(core.lower()):
            begin = chunk.start() + chunk.group().index(core)
            chars[begin] = chars[begin + len(core) - 1] = " "
    return "".join(chars)


def _note_unspoken(text: str, folded: str, start: int, end: int, skipped: list[str]) -> None:
    """Record ``text[start:end]`` when it holds letters/pictographs that were not read as words."""
    if any(_is_spoken_char(ch) for ch in folded[start:end]):
        skipped.append(text[start:end])
