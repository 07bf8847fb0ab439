"""Synthetic speech with exact phone timings, for training acoustic models (never shipped).

    python -m tools.synth --out /work/cache/synth

Makes phonetically rich English sentences (a small grammar over a hand-picked vocabulary that
covers all 39 phonemes, then a greedy choice of the sentences adding the most unseen
triphones) and has several synthetic voices speak each. For every utterance it writes
``<voice>/<name>.wav`` (16 kHz mono), ``<name>.TextGrid`` (words and phones in our phone set,
at the times the synthesiser produced them), ``<name>.txt`` (the sentence), and per voice a
``manifest.tsv`` (``name speaker gender voice text``) that
:func:`tools.corpus.textgrid_speech` reads.

Voices (:data:`VOICES`): Debian's Festival (``slt`` female HTS, ``kal`` and ``ked`` male
diphone; phones in its US "radio" set) and eSpeak NG (formant synthesis, variants
``en-us+f2``, ``en-us+f4`` female, ``en-us+m3`` male), driven through its C library because only
the library reports phoneme times (its phoneme events). Both phone sets are mapped by
:func:`rewrite.audio.phones.convert_intervals`.

Needs ``apt-get install festival festvox-us-slt-hts festvox-kallpc16k festvox-kdlpc16k espeak-ng``.
Deterministic: the same arguments give the same sentences and the same audio.
"""

from __future__ import annotations

import argparse
import csv
import functools
import random
import re
import shutil
import subprocess
import tempfile
import wave
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from rewrite.audio.lexicon import Lexicon, default_lexicon
from rewrite.audio.phones import SIL, convert_intervals
from rewrite.audio.segmentation import Interval, Segmentation
from rewrite.errors import UserError

SAMPLE_RATE = 16000


@dataclass(frozen=True)
class Voice:
    name: str
    engine: str  # "festival" or "espeak"
    select: str  # Festival's command selecting the voice, or eSpeak's voice name
    gender: str


VOICES: dict[str, Voice] = {
    "slt": Voice("slt", "festival", "(voice_cmu_us_slt_arctic_hts)", "female"),  # festvox-us-slt-hts
    "kal": Voice("kal", "festival", "(voice_kal_diphone)", "male"),              # festvox-kallpc16k
    "ked": Voice("ked", "festival", "(voice_ked_diphone)", "male"),              # festvox-kdlpc16k
    "esf2": Voice("esf2", "espeak", "en-us+f2", "female"),                         # espeak-ng
    "esf4": Voice("esf4", "espeak", "en-us+f4", "female"),
    "esm3": Voice("esm3", "espeak", "en-us+m3", "male"),
}

# --------------------------------------------------------------------------- sentences
# A vocabulary chosen so that every phoneme, the rare ones too (ZH, OY, UH, NG, TH, DH, AW,
# CH, JH, ER, HH, SH), occurs in several contexts. Verbs are (base, past).
_NOUNS = """boy girl woman child teacher farmer doctor nurse singer judge king queen soldier sailor
cook baker pilot driver neighbor mother father brother sister uncle family
house garage kitchen church village bridge river ocean island mountain valley forest garden
market school office harbor castle tower station desk chair table window door roof wall floor
book letter paper picture treasure measure vision television machine engine wheel ship boat
horse mouse dog cat bird fish wolf goat sheep cow lion tiger monkey rabbit turtle snake
apple orange cheese bread sugar butter coffee juice soup cake cookie pepper onion potato
coin toy voice noise oil joy point thumb finger foot tooth mouth voice leisure pleasure
cloud thunder weather morning evening autumn summer winter spring month hour moment
jacket shoe hat ring glove pocket bottle basket bag box cup plate spoon knife fork
road path street corner fence gate hill cliff stone rock sand wood leaf branch flower
song story answer question problem secret message reason idea theory picture puzzle""".split()
_ADJECTIVES = """old young small large heavy light quick slow quiet loud happy hungry angry
gentle strong weak thick thin smooth rough warm cold hot cool wet dry clean dirty bright dark
red blue green yellow purple orange brown black white golden silver wooden yellow
usual casual royal loyal noisy lazy busy early curious careful nervous famous strange
beautiful ugly pretty tiny huge round sharp soft hard fresh rich poor empty full long
tall short deep shallow broken shiny sticky sweet sour bitter foolish clever proud""".split()
_VERBS = [
    ("carry", "carried"), ("push", "pushed"), ("pull", "pulled"), ("watch", "watched"), ("catch", "caught"),
    ("throw", "threw"), ("bring", "brought"), ("find", "found"), ("hide", "hid"), ("take", "took"),
    ("give", "gave"), ("build", "built"), ("break", "broke"), ("fix", "fixed"), ("wash", "washed"),
    ("paint", "painted"), ("cook", "cooked"), ("eat", "ate"), ("drink", "drank"), ("sing", "sang"),
    ("bring", "brought"), ("enjoy", "enjoyed"), ("avoid", "avoided"), ("choose", "chose"), ("judge", "judged"),
    ("measure", "measured"), ("treasure", "treasured"), ("touch", "touched"), ("reach", "reached"),
    ("open", "opened"), ("close", "closed"), ("follow", "followed"), ("borrow", "borrowed"),
    ("show", "showed"), ("hold", "held"), ("shake", "shook"), ("cut", "cut"), ("move", "moved"),
    ("thank", "thanked"), ("join", "joined"), ("visit", "visited"), ("answer", "answered"),
    ("heat", "heated"), ("hug", "hugged"), ("kick", "kicked"), ("lift", "lifted"), ("drop", "dropped"),
    ("sell", "sold"), ("buy", "bought"), ("send", "sent"), ("read", "read"), ("write", "wrote"),
    ("draw", "drew"), ("pour", "poured"), ("stir", "stirred"), ("chase", "chased"), ("greet", "greeted"),
    ("mention", "mentioned"), ("notice", "noticed"), ("learn", "learned"), ("teach", "taught"),
]
_ADVERBS = """quickly slowly quietly loudly happily gently carefully early usually always never
again today yesterday tomorrow outside inside together almost nearly suddenly""".split()
_PREPOSITIONS = "in on under over behind beside near through across into toward with without after before".split()
_NAMES = "John Mary Peter Susan George Julia Thomas Sarah Joseph Ruth Charles Nancy Roger Joyce".split()
_DETERMINERS = "the a the this that every my your his her our their some".split()


def _noun_phrase(rng: random.Random, det: str | None = None) -> str:
    if det is None and rng.random() < 0.12:
        return rng.choice(_NAMES)
    det = det or rng.choice(_DETERMINERS)
    words = [rng.choice(_ADJECTIVES)] if rng.random() < 0.55 else []
    words.append(rng.choice(_NOUNS))
    if det == "a" and words[0][0] in "aeiou":
        det = "an"
    return " ".join([det] + words)


def _sentence(rng: random.Random) -> str:
    """One sentence of the grammar; a few shapes so that prosody varies."""
    base, past = rng.choice(_VERBS)
    shape = rng.random()
    if shape < 0.5:
        words = [_noun_phrase(rng), past, _noun_phrase(rng)]
        if rng.random() < 0.5:
            words += [rng.choice(_PREPOSITIONS), _noun_phrase(rng)]
        if rng.random() < 0.3:
            words.append(rng.choice(_ADVERBS))
        end = "."
    elif shape < 0.65:
        words, end = ["why did", _noun_phrase(rng), base, _noun_phrase(rng)], "?"
    elif shape < 0.8:
        words, end = ["please", base, _noun_phrase(rng), rng.choice(_PREPOSITIONS), _noun_phrase(rng)], "."
    else:
        words = ["there was", _noun_phrase(rng, "a"), rng.choice(_PREPOSITIONS), _noun_phrase(rng)]
        if rng.random() < 0.5:
            words += ["and", _noun_phrase(rng), past, rng.choice(_ADVERBS)]
        end = "."
    text = " ".join(words)
    return text[0].upper() + text[1:] + end


def _triphones(text: str, first_pronunciation) -> set[str]:
    """Triphones of the first dictionary pronunciation of every word, across word boundaries."""
    phones = [SIL]
    for word in re.findall(r"[a-z']+", text.lower()):
        phones += first_pronunciation(word)
    phones.append(SIL)
    return {"-".join(phones[i - 1:i + 2]) for i in range(1, len(phones) - 1)}


def rich_sentences(count: int, *, seed: int = 1997, candidates: int = 20, lexicon: Lexicon | None = None) -> list[str]:
    """``count`` distinct sentences chosen greedily for triphone coverage.

    For each sentence, ``candidates`` random sentences of the grammar are drawn and the one
    adding the most triphones not yet covered is kept (a cheap, deterministic version of the
    usual greedy corpus design).
    """
    lexicon = lexicon or default_lexicon()

    @functools.lru_cache(maxsize=None)
    def first_pronunciation(word: str) -> tuple[str, ...]:
        return lexicon.entry(word).pronunciations[0]

    rng = random.Random(seed)
    covered: set[str] = set()
    chosen: list[str] = []
    seen: set[str] = set()
    while len(chosen) < count:
        pool = [s for s in (_sentence(rng) for _ in range(candidates)) if s not in seen]
        if not pool:
            continue
        best = max(pool, key=lambda s: len(_triphones(s, first_pronunciation) - covered))
        seen.add(best)
        chosen.append(best)
        covered |= _triphones(best, first_pronunciation)
    return chosen


# --------------------------------------------------------------------------- Festival

def _scheme_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _festival_script(voice: Voice, jobs: Sequence[tuple[str, str]], directory: Path) -> str:
    """A Festival script speaking every (name, text) and printing its words and segments."""
    lines = [voice.select, "(define (show kind item start end) (format t \"%s\\t%s\\t%s\\t%s\\n\" kind (item.name item) start end))"]
    for name, text in jobs:
        wav = directory / f"{name}.wav"
        lines += [
            f"(set! utt (SynthText {_scheme_string(text)}))",
            f"(utt.wave.resample utt {SAMPLE_RATE})",
            f"(utt.save.wave utt {_scheme_string(str(wav))} 'riff)",
            f"(format t \"UTT\\t{name}\\n\")",
            "(mapcar (lambda (w) (show \"W\" w (item.feat w \"R:SylStructure.daughter1.daughter1.segment_start\")"
            " (item.feat w \"R:SylStructure.daughtern.daughtern.end\"))) (utt.relation.items utt 'Word))",
            "(mapcar (lambda (s) (show \"S\" s (item.feat s \"segment_start\") (item.feat s \"end\"))) (utt.relation.items utt 'Segment))",
        ]
    return "\n".join(lines) + "\n"


def _parse_festival_output(stdout: str) -> dict[str, tuple[list[tuple[str, float, float]], list[tuple[str, float, float]]]]:
    """``{name: (words, segments)}`` from the lines printed by :func:`_festival_script`."""
    out: dict[str, tuple[list, list]] = {}
    current = None
    for line in stdout.splitlines():
        fields = line.split("\t")
        if fields[0] == "UTT" and len(fields) == 2:
            current = out.setdefault(fields[1], ([], []))
        elif fields[0] in ("W", "S") and len(fields) == 4 and current is not None:
            item = (fields[1], float(fields[2]), float(fields[3]))
            current[0 if fields[0] == "W" else 1].append(item)
    return out


def _wav_duration(path: Path) -> float:
    with wave.open(str(path), "rb") as handle:
        if handle.getframerate() != SAMPLE_RATE or handle.getnchannels() != 1:
            raise RuntimeError(f"{path}: Festival wrote {handle.getframerate()} Hz x {handle.getnchannels()}, expected {SAMPLE_RATE} Hz mono")
        return handle.getnframes() / SAMPLE_RATE


def to_segmentation(words: list[tuple[str, float, float]], phones: list[tuple[str, float, float]],
                    duration: float) -> Segmentation:
    """A :class:`Segmentation` of a synthesised wave from the synthesiser's word and phone times
    (phones already in the phone set), clipped to the wave and closed by silence at its end."""
    phones = [[label, start, min(end, duration)] for label, start, end in phones if start < duration]
    if phones and phones[-1][2] < duration:  # the wave runs on a little after the last segment
        if phones[-1][0] == SIL:
            phones[-1][2] = duration
        else:
            phones.append([SIL, phones[-1][2], duration])
    return Segmentation(
        [Interval(w.lower(), start, min(end, duration)) for w, start, end in words if end > start and start < duration],
        [Interval(label, start, end) for label, start, end in phones if end > start],
        duration,
    )


def _festival(voice: Voice, sentences: Sequence[tuple[str, str]], out_dir: Path) -> dict[str, Segmentation]:
    """Festival speaks every sentence into ``out_dir/<name>.wav``; returns their segmentations."""
    if shutil.which("festival") is None:
        raise UserError("festival is not installed: apt-get install festival festvox-us-slt-hts festvox-kallpc16k festvox-kdlpc16k")
    with tempfile.NamedTemporaryFile("w", suffix=".scm", delete=False) as script:
        script.write(_festival_script(voice, sentences, out_dir))
    try:
        result = subprocess.run(["festival", "-b", script.name], capture_output=True, text=True, check=False)
    finally:
        Path(script.name).unlink()
    timings = _parse_festival_output(result.stdout)
    if result.returncode != 0 or not timings:
        raise UserError(f"festival failed for voice {voice.name} (is its package installed?): {result.stderr.strip()[-500:]}")
    out = {}
    for name, _ in sentences:
        words, segments = timings[name]
        out[name] = to_segmentation(words, convert_intervals(segments, "arpabet"), _wav_duration(out_dir / f"{name}.wav"))
    return out


class _Espeak:
    """eSpeak NG through its C library (``libespeak-ng.so.1``): audio plus phoneme events.

    Its command line prints phonemes but no times; the library reports an event with the
    sample position of every phoneme it synthesises, which is what we need.
    """

    def __init__(self) -> None:
        import ctypes

        try:
            self._lib = ctypes.CDLL("libespeak-ng.so.1")
        except OSError:
            raise UserError("espeak-ng is not installed: apt-get install espeak-ng") from None

        class Id(ctypes.Union):
            _fields_ = [("number", ctypes.c_int), ("name", ctypes.c_char_p), ("string", ctypes.c_char * 8)]

        class Event(ctypes.Structure):
            _fields_ = [("type", ctypes.c_int), ("unique_identifier", ctypes.c_uint), ("text_position", ctypes.c_int),
                        ("length", ctypes.c_int), ("audio_position", ctypes.c_int), ("sample", ctypes.c_int),
                        ("user_data", ctypes.c_void_p), ("id", Id)]

        callback_type = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_short), ctypes.c_int, ctypes.POINTER(Event))
        synchronous, phoneme_events, dont_exit = 2, 0x0001, 0x8000
        self.rate = self._lib.espeak_Initialize(synchronous, 0, None, phoneme_events | dont_exit)
        if self.rate <= 0:
            raise UserError("espeak-ng could not start (espeak_Initialize failed); reinstall espeak-ng-data")
        self._chunks: list = []
        self._events: list[tuple[str, int, int]] = []

        def collect(wav, count, events) -> int:
            import numpy as np

            if count > 0:
                self._chunks.append(np.ctypeslib.as_array(wav, (count,)).copy())
            i = 0
            while events[i].type != 0:  # espeakEVENT_LIST_TERMINATED
                if events[i].type == 7:  # espeakEVENT_PHONEME
                    self._events.append((events[i].id.string.decode("ascii", "replace"), events[i].sample, events[i].text_position))
                i += 1
            return 0

        self._callback = callback_type(collect)  # keep a reference: C holds only the pointer
        self._lib.espeak_SetSynthCallback(self._callback)

    def speak(self, text: str, voice: str):
        """``(audio int16 at self.rate, [(phoneme, start sample, 1-based text position)])``."""
        import numpy as np

        if self._lib.espeak_SetVoiceByName(voice.encode()) != 0:
            raise UserError(f"espeak-ng has no voice {voice!r}; see espeak-ng --voices")
        self._chunks, self._events = [], []
        data = text.encode("utf-8")
        utf8 = 1
        self._lib.espeak_Synth(data, len(data) + 1, 0, 0, 0, utf8, None, None)
        self._lib.espeak_Synchronize()
        audio = np.concatenate(self._chunks) if self._chunks else np.zeros(0, np.int16)
        return audio, self._events


def _espeak(voice: Voice, sentences: Sequence[tuple[str, str]], out_dir: Path) -> dict[str, Segmentation]:
    """eSpeak NG speaks every sentence into ``out_dir/<name>.wav`` (resampled to 16 kHz)."""
    import librosa
    import numpy as np

    engine = _Espeak()
    out = {}
    for name, text in sentences:
        audio, events = engine.speak(text, voice.select)
        # modifier events (";" palatalisation and the like) are part of the phoneme before them
        events = [e for e in events if any(ch.isalnum() or ch in "@_" for ch in e[0])]
        scale = SAMPLE_RATE / engine.rate
        resampled = librosa.resample(audio.astype(np.float32) / 32768.0, orig_sr=engine.rate, target_sr=SAMPLE_RATE)
        _write_wav(out_dir / f"{name}.wav", resampled)
        duration = len(resampled) / SAMPLE_RATE
        starts = [sample * scale / SAMPLE_RATE for _, sample, _ in events] + [duration]
        segments = [(label, starts[k], starts[k + 1]) for k, (label, _, _) in enumerate(events) if starts[k + 1] > starts[k]]
        if segments and segments[0][1] > 0:
            segments.insert(0, ("_", 0.0, segments[0][1]))
        by_word: dict[int, list[float]] = {}
        for k, (label, _, position) in enumerate(events):
            if not label.startswith("_") and starts[k + 1] > starts[k]:
                span = by_word.setdefault(position, [starts[k], starts[k + 1]])
                span[1] = starts[k + 1]
        words = [(_word_at(text, position), start, end) for position, (start, end) in sorted(by_word.items())]
        out[name] = to_segmentation(words, convert_intervals(segments, "espeak"), duration)
    return out


def _word_at(text: str, position: int) -> str:
    """The word of ``text`` starting at 1-based character ``position`` (as eSpeak counts)."""
    rest = text[position - 1:]
    return rest.split()[0].strip(".,;:!?\"").lower() if rest.split() else ""


def _write_wav(path: Path, audio) -> None:
    import numpy as np

    samples = np.clip(np.round(audio * 32767.0), -32768, 32767).astype("<i2")
    with wave.open(str(path), "wb") as handle:
        handle.setnchannels(1)
        handle.setsampwidth(2)
        handle.setframerate(SAMPLE_RATE)
        handle.writeframes(samples.tobytes())


def synthesize(voice: Voice, sentences: Sequence[tuple[str, str]], out_dir: Path) -> int:
    """Speak ``(name, text)`` pairs with ``voice`` into ``out_dir``; returns how many were written.

    Writes ``<name>.wav``, ``<name>.TextGrid``, ``<name>.txt`` and ``manifest.tsv``.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    speak = _festival if voice.engine == "festival" else _espeak
    segmentations = speak(voice, sentences, out_dir)
    rows = []
    for name, text in sentences:
        segmentations[name].write(out_dir / f"{name}.TextGrid")
        (out_dir / f"{name}.txt").write_text(text + "\n", encoding="utf-8")
        rows.append({"name": name, "speaker": voice.name, "gender": voice.gender, "voice": f"{voice.engine} {voice.select}", "text": text})
    with (out_dir / "manifest.tsv").open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]), delimiter="\t")
        writer.writeheader()
        writer.writerows(rows)
    return len(rows)


def plot_check(wav: Path, textgrid: Path, png: Path) -> Path:
    """Spectrogram of one utterance with its phone boundaries and labels drawn on it.

    For checking by eye that the synthesiser's reported timings fall on the acoustic
    boundaries (needs matplotlib, the ``bench`` extra).
    """
    import librosa
    import librosa.display
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from rewrite.audio.segmentation import read

    audio, rate = librosa.load(str(wav), sr=SAMPLE_RATE)
    seg = read(textgrid)
    power = np.abs(librosa.stft(audio, n_fft=512, hop_length=80)) ** 2
    fig, ax = plt.subplots(figsize=(max(8.0, seg.duration * 6), 4.5))
    librosa.display.specshow(librosa.power_to_db(power, ref=np.max), sr=rate, hop_length=80, x_axis="time",
                             y_axis="hz", ax=ax, cmap="magma")
    ax.set_ylim(0, 6000)
    for phone in seg.phones:
        ax.axvline(phone.start, color="cyan", linewidth=0.8)
        ax.text((phone.start + phone.end) / 2, 5600, phone.label, color="white", ha="center", fontsize=9)
    for word in seg.words:
        ax.text((word.start + word.end) / 2, 250, word.label, color="yellow", ha="center", fontsize=9)
    ax.set_title(f"{wav.name}: phone boundaries reported by the synthesiser (cyan)")
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return png


def main(argv: Iterable[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Generate the synthetic training corpus (wav + TextGrid per utterance).")
    parser.add_argument("--out", type=Path, required=True, help="output directory (outside the repository), e.g. /work/cache/synth")
    parser.add_argument("--sentences", type=int, default=600, help="sentences per voice (default 600)")
    parser.add_argument("--voices", default=",".join(VOICES), help=f"comma-separated voices (default {','.join(VOICES)})")
    parser.add_argument("--seed", type=int, default=1997)
    parser.add_argument("--plot", type=Path, help="also draw the first utterance of each voice as PNG files with this prefix")
    args = parser.parse_args(list(argv) if argv is not None else None)
    unknown = [v for v in args.voices.split(",") if v not in VOICES]
    if unknown:
        parser.error(f"unknown voices {unknown}; choose from {', '.join(VOICES)}")
    sentences = rich_sentences(args.sentences, seed=args.seed)
    jobs = [(f"{i:04d}", text) for i, text in enumerate(sentences)]
    for name in args.voices.split(","):
        voice = VOICES[name]
        count = synthesize(voice, [(f"{voice.name}_{n}", text) for n, text in jobs], args.out / voice.name)
        print(f"{voice.name} ({voice.gender}): {count} utterances in {args.out / voice.name}")
        if args.plot:
            first = args.out / voice.name / f"{voice.name}_{jobs[0][0]}"
            print(plot_check(first.with_suffix(".wav"), first.with_suffix(".TextGrid"), Path(f"{args.plot}_{voice.name}.png")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
