"""The phone set of the whole product and the mappings of other corpora's labels onto it.

Every stage after audio analysis speaks one phone set: the 39 phonemes of CMUdict's ARPAbet in
upper case without stress (``AA`` ... ``ZH``) plus ``sil`` (silence) and ``sp`` (short pause
between words), both lower case so they never collide with a phoneme.

Reference data comes labelled in other alphabets; :func:`expand`/:func:`to_phone` map one label and
:func:`convert_intervals` maps a labelled tier (it also folds TIMIT-style stop closures into
their release). The mapping tables below say, per source, what each foreign label becomes and
why; a label that maps to no phone is an error, never silently dropped.

Sources covered
---------------
``arpabet`` (case-insensitive), a superset of:
    * CMUdict / MFA TextGrids: ARPAbet with stress digits (``AH0`` -> ``AH``); MFA writes
      silence as an empty label or ``sil``/``sp``, unknown words as ``spn``.
    * Festival's US "radio" phone set (lower case): ``pau``/``h#``/``brth`` silence, ``ax``
      schwa, plus the TIMIT-like allophones below.
    * TIMIT's 61 labels and Buckeye's labels: closures, flaps, syllabic consonants, glottal
      stops, nasalised vowels, noise markers.
``sampa``: (US) SAMPA, case-sensitive (``D`` is DH there, not D), e.g. praatIO's examples.
``ipa``: IPA symbols (Unicode), e.g. praatIO's examples.
``espeak``: eSpeak NG's English phoneme mnemonics (its phoneme events), case-sensitive; some
    stand for two phones (``A@`` "start" is AA R), see :func:`expand`.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence

PHONEMES: tuple[str, ...] = (
    "AA", "AE", "AH", "AO", "AW", "AY", "B", "CH", "D", "DH", "EH", "ER", "EY", "F", "G", "HH",
    "IH", "IY", "JH", "K", "L", "M", "N", "NG", "OW", "OY", "P", "R", "S", "SH", "T", "TH", "UH",
    "UW", "V", "W", "Y", "Z", "ZH",
)
"""The 39 ARPAbet phonemes of CMUdict, stress removed."""

SIL = "sil"
SP = "sp"
PHONE_SET: tuple[str, ...] = PHONEMES + (SIL, SP)
"""Every label a :class:`~rewrite.audio.segmentation.Segmentation` phone may carry."""

NOISE = "spn"
"""The pronunciation unit of a transcript's noise marker (``<cough>``, ``[noise]``): any sound at
all, aligned by a garbage model and reported as ``sil`` (it is never a Segmentation label)."""

VOWELS: frozenset[str] = frozenset(
    {"AA", "AE", "AH", "AO", "AW", "AY", "EH", "ER", "EY", "IH", "IY", "OW", "OY", "UH", "UW"}
)

ALPHABETS = ("arpabet", "sampa", "ipa", "espeak")

_STRESS = re.compile(r"^([A-Za-z]+)[012]$")

# Labels (lower case) of the ARPAbet family that are not themselves one of the 39 phonemes.
# A value is a phone of PHONE_SET; the closure/glottal markers are handled by convert_intervals.
_ARPABET_EXTRA: dict[str, str] = {
    # silence and non-speech: MFA, Festival, TIMIT, Buckeye
    "": SIL, "sil": SIL, "sp": SP, "pau": SIL, "h#": SIL, "epi": SIL, "brth": SIL,
    "spn": SIL,  # MFA "spoken noise" (an unknown word): no phone identity to keep
    "<sil>": SIL, "ivr": SIL, "iver": SIL, "vocnoise": SIL, "noise": SIL, "laugh": SIL,
    "unknown": SIL, "cutoff": SIL, "error": SIL, "{b_trans}": SIL, "{e_trans}": SIL,
    "<eps>": SIL,
    # vowel allophones (TIMIT, Festival, Buckeye)
    "ax": "AH",      # schwa: CMUdict writes it AH0
    "ax-h": "AH",    # devoiced schwa (TIMIT)
    "axr": "ER",     # r-coloured schwa: CMUdict ER0
    "ix": "IH",      # reduced high vowel: CMUdict IH0
    "ux": "UW",      # fronted u (TIMIT)
    # syllabic consonants: CMUdict spells "bottle" AH L, "button" AH N; the aligner's
    # reference keeps only the consonant, the closest single phone
    "el": "L", "em": "M", "en": "N", "eng": "NG",
    # other allophones
    "nx": "N",       # nasal flap ("winner")
    "dx": "T",       # flap ("butter", "water", "city"): CMUdict spells most flapped words with T
    "hv": "HH",      # voiced h
    "tq": "T",       # Buckeye glottalised t ("button")
    "h": "HH",       # Buckeye writes some h without the second h
}
# Buckeye marks nasalised vowels with a trailing "n" (e.g. "aen", "iyn"): the oral vowel
for _vowel in VOWELS:
    _ARPABET_EXTRA[_vowel.lower() + "n"] = _vowel

# TIMIT stop closures: the silent part of a stop, before its burst (handled by convert_intervals)
_CLOSURES: dict[str, str] = {"bcl": "B", "dcl": "D", "gcl": "G", "pcl": "P", "tcl": "T", "kcl": "K",
                             "jcl": "JH", "chcl": "CH"}
_STOPS = frozenset({"B", "D", "G", "P", "T", "K", "CH", "JH"})  # what a closure can be released into
_GLOTTAL_STOP = "q"  # TIMIT: a glottal onset or a glottalised t; absorbed into its neighbour

# (US) SAMPA -> phone set. Case-sensitive.
_SAMPA: dict[str, str] = {
    "A": "AA", "A:": "AA", "Q": "AA", "a": "AA", "{": "AE", "V": "AH", "@": "AH", "O": "AO", "O:": "AO",
    "aU": "AW", "aI": "AY", "E": "EH", "e": "EH", "3:": "ER", "3`": "ER", "@`": "ER", "3": "ER",
    "eI": "EY", "I": "IH", "i": "IY", "i:": "IY", "@U": "OW", "oU": "OW", "o": "OW", "o:": "OW",
    "OI": "OY", "U": "UH", "u": "UW", "u:": "UW",
    "b": "B", "tS": "CH", "d": "D", "D": "DH", "f": "F", "g": "G", "h": "HH", "dZ": "JH", "k": "K",
    "l": "L", "m": "M", "n": "N", "N": "NG", "p": "P", "r": "R", "r\\": "R", "s": "S", "S": "SH",
    "t": "T", "T": "TH", "v": "V", "w": "W", "j": "Y", "z": "Z", "Z": "ZH", "4": "T",
    "I@": "IH", "e@": "EH", "U@": "UH",  # British centring diphthongs: their onset vowel
}

# IPA -> phone set. Length marks and tie bars are removed before the lookup.
_IPA: dict[str, str] = {
    "ɑ": "AA", "ɒ": "AA", "a": "AA", "æ": "AE", "ʌ": "AH", "ə": "AH", "ɐ": "AH", "ɔ": "AO",
    "aʊ": "AW", "aɪ": "AY", "ɛ": "EH", "e": "EH", "ɝ": "ER", "ɚ": "ER", "ɜ": "ER", "eɪ": "EY",
    "ɪ": "IH", "ɨ": "IH", "i": "IY", "oʊ": "OW", "əʊ": "OW", "o": "OW", "ɔɪ": "OY", "ʊ": "UH",
    "u": "UW", "ʉ": "UW",
    "œ": "AH",  # not an English phoneme; praatIO's "mary" example uses it for the vowel of "barrel"
    "b": "B", "tʃ": "CH", "d": "D", "ð": "DH", "f": "F", "g": "G", "ɡ": "G", "h": "HH", "dʒ": "JH",
    "k": "K", "l": "L", "ɫ": "L", "m": "M", "n": "N", "ŋ": "NG", "p": "P", "r": "R", "ɹ": "R",
    "s": "S", "ʃ": "SH", "t": "T", "θ": "TH", "v": "V", "w": "W", "j": "Y", "z": "Z", "ʒ": "ZH",
    "ɾ": "T", "ʔ": "T",
}
_IPA_STRIP = str.maketrans("", "", "ːˑ͜͡ˈˌ̩̃")

# eSpeak NG (en, en-us) phoneme mnemonics -> phones; a space separates two phones.
_ESPEAK: dict[str, str] = {
    "_": SIL, "_:": SIL, "_!": SIL, "_;": SIL, "_^_": SIL,
    "a": "AE", "aa": "AE", "a#": "AH", "A:": "AA", "A@": "AA R", "0": "AA", "O2": "AO", "O:": "AO",
    "O@": "AO R", "o@": "AO R", "V": "AH", "@": "AH", "@2": "AH", "@5": "AH", "@L": "AH L", "3": "ER",
    "3:": "ER", "VR": "ER", "E": "EH", "e@": "EH R", "eI": "EY", "I": "IH", "I#": "IH", "I2": "IH",
    "i": "IY", "i:": "IY", "i@": "IY AH", "i@3": "IH R", "U": "UH", "U@": "UH R", "u:": "UW",
    "aI": "AY", "aI@": "AY AH", "aI3": "AY ER", "aU": "AW", "aU@": "AW ER", "oU": "OW", "OI": "OY",
    "b": "B", "d": "D", "D": "DH", "dZ": "JH", "f": "F", "g": "G", "h": "HH", "j": "Y", "k": "K",
    "l": "L", "l-": "L", "m": "M", "n": "N", "n-": "N", "N": "NG", "p": "P", "r": "R", "r-": "R",
    "s": "S", "S": "SH", "t": "T", "t#": "T", "t2": "T", "T": "TH", "tS": "CH", "v": "V", "w": "W",
    "z": "Z", "Z": "ZH", "x": "K",
    "?": "T",  # glottal stop: eSpeak says it for the t of "button"
}

_PHONEME_SET = frozenset(PHONEMES)


def strip_stress(label: str) -> str:
    """``"AH0"`` -> ``"AH"``: CMUdict's stress digits carry nothing a mouth shows."""
    match = _STRESS.match(label)
    return match.group(1) if match else label


def is_phone(label: str) -> bool:
    """True when ``label`` is one of :data:`PHONE_SET` exactly."""
    return label in _PHONEME_SET or label in (SIL, SP)


def expand(label: str, alphabet: str = "arpabet") -> tuple[str, ...] | None:
    """The phones one foreign label stands for: usually one, two for labels such as eSpeak's
    ``A@`` (AA R) or a run of ARPAbet phonemes written together (``PT``, see :func:`split_run`).

    None for labels of no phone of their own (TIMIT closures, ``q``: see :func:`is_foldable`)
    and for labels unknown to the alphabet.
    """
    text = label.strip()
    if alphabet == "arpabet":
        key = strip_stress(text).lower()
        if key.upper() in _PHONEME_SET:
            return (key.upper(),)
        phone = _ARPABET_EXTRA.get(key)
        if phone is not None:
            return (phone,)
        run = split_run(text)
        return tuple(run) if run else None
    if alphabet == "espeak":
        phones = _ESPEAK.get(text)
        return tuple(phones.split()) if phones else None
    if text in ("", "sil", "sp", "<sil>", "#", "_"):
        return (SP,) if text == "sp" else (SIL,)
    if alphabet == "sampa":
        phone = _SAMPA.get(text)
    elif alphabet == "ipa":
        phone = _IPA.get(text.translate(_IPA_STRIP))
    else:
        raise ValueError(f"unknown phone alphabet {alphabet!r}; use one of {', '.join(ALPHABETS)}")
    return (phone,) if phone else None


def to_phone(label: str, alphabet: str = "arpabet") -> str | None:
    """Map one foreign label onto a single phone of :data:`PHONE_SET`.

    Parameters
    ----------
    label
        The label as written in the source (surrounding white space is ignored).
    alphabet
        One of :data:`ALPHABETS`: ``"arpabet"`` (CMUdict, MFA, Festival, TIMIT, Buckeye;
        case-insensitive), ``"sampa"``, ``"ipa"`` or ``"espeak"``.

    Returns
    -------
    str or None
        The phone, or None when the label is not exactly one phone: a TIMIT closure (``bcl``)
        or glottal stop (``q``), which :func:`convert_intervals` merges into a neighbour, a label
        for two phones (:func:`expand`), or a label unknown to the alphabet.
    """
    phones = expand(label, alphabet)
    return phones[0] if phones and len(phones) == 1 else None


def is_foldable(label: str, alphabet: str = "arpabet") -> bool:
    """True for labels that only make sense merged into a neighbour (TIMIT closures, ``q``)."""
    key = label.strip().lower()
    return alphabet == "arpabet" and (key in _CLOSURES or key == _GLOTTAL_STOP)


def guess_alphabet(labels: Iterable[str]) -> str | None:
    """The first of :data:`ALPHABETS` in which every label maps to a phone, or None.

    ARPAbet is tried first, so a tier of plain ``D AH`` reads as ARPAbet; SAMPA only wins when a
    label is SAMPA-only (``@``, ``eI``), and IPA when a label is IPA-only (``ə``).
    """
    distinct = set(labels)
    for alphabet in ALPHABETS:
        if not unknown_labels(distinct, alphabet):
            return alphabet
    return None


def unknown_labels(labels: Iterable[str], alphabet: str) -> list[str]:
    """The distinct labels of ``labels`` that ``alphabet`` cannot map, sorted (for error messages)."""
    return sorted({lab for lab in labels if expand(lab, alphabet) is None and not is_foldable(lab, alphabet)})


def split_run(label: str) -> list[str] | None:
    """The phonemes of an ARPAbet label written as several run together, if the reading is unique.

    Hand-labelled tiers sometimes merge two phones into one interval (praatIO's "bobby" example
    labels the end of "ripped" ``PT``); such a label is read as ``["P", "T"]``. Returns None for
    a label with no reading, more than one, or a phone twice in a row ("ZZ" is no such run).
    """
    text = label.strip().upper()

    def readings(rest: str) -> list[list[str]]:
        if not rest:
            return [[]]
        found = []
        for n in range(1, min(2, len(rest)) + 1):
            head = strip_stress(rest[:n + 1]) if rest[n:n + 1].isdigit() else rest[:n]
            size = n + 1 if rest[n:n + 1].isdigit() else n
            if head in _PHONEME_SET:
                found += [[head] + tail for tail in readings(rest[size:])]
        return found

    if not text.isalnum() or strip_stress(text) in _PHONEME_SET:
        return None
    options = [r for r in readings(text) if len(r) > 1 and all(a != b for a, b in zip(r, r[1:]))]
    return options[0] if len(options) == 1 else None


def convert_intervals(
    items: Sequence[tuple[str, float, float]], alphabet: str = "arpabet"
) -> list[tuple[str, float, float]]:
    """Map a tier of ``(label, start, end)`` onto :data:`PHONE_SET`.

    Besides mapping each label with :func:`expand`, this folds TIMIT-style detail that our
    phone set does not have: a stop closure (``tcl``) joins a following stop or affricate (``tcl t`` -> one ``T`` from the closure's start,
    ``tcl ch`` -> ``CH``); a closure followed by anything else is an unreleased stop of its own;
    a glottal stop (``q``) is absorbed into the following phone (into the previous one at the
    end or before silence). Adjacent silences are merged into one ``sil`` (``sp`` only when
    both are ``sp``). A label for several phones (:func:`expand`) is split into equal parts.

    Raises
    ------
    ValueError
        When a label cannot be mapped (the message lists them).
    """
    bad = unknown_labels((lab for lab, _, _ in items), alphabet)
    if bad:
        raise ValueError(f"labels not in the {alphabet} alphabet: {', '.join(map(repr, bad))}")
    out: list[list] = []
    held: list | None = None  # a closure or glottal stop: [stop phone or None, start, end]

    def release_held() -> None:
        # a closure not followed by a stop is an unreleased stop; a glottal stop joins the left
        if held[0] is not None:
            out.append(held)
        elif out:
            out[-1][2] = held[2]
        else:
            out.append([SIL, held[1], held[2]])

    for label, start, end in items:
        if is_foldable(label, alphabet):
            closure_of = _CLOSURES.get(label.strip().lower())
            if held is not None and held[0] is None:  # "q tcl": the glottal joins the closure
                held = [closure_of, held[1], end]
            else:
                if held is not None:
                    release_held()
                held = [closure_of, start, end]
            continue
        phones = expand(label, alphabet)
        phone = phones[0]
        if len(phones) > 1:  # one interval for several phones: share its time equally
            step = (end - start) / len(phones)
            for k, part in enumerate(phones[:-1]):
                out.append([part, start + k * step, start + (k + 1) * step])
            phone, start = phones[-1], start + (len(phones) - 1) * step
        if held is not None:
            if phone in _STOPS or (held[0] is None and phone not in (SIL, SP)):
                start = held[1]
            else:
                release_held()
            held = None
        if phone in (SIL, SP) and out and out[-1][0] in (SIL, SP):
            out[-1][0] = SIL if SIL in (phone, out[-1][0]) else SP
            out[-1][2] = end
            continue
        out.append([phone, start, end])
    if held is not None:
        release_held()
    return [(label, float(start), float(end)) for label, start, end in out]
