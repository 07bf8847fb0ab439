"""Loaders of labelled speech for training and benchmarks: GRID clips, TextGrid speech, synthetic.

Every loader returns :class:`Utterance` records: an audio (or video) file, its transcript and a
reference :class:`~rewrite.audio.segmentation.Segmentation` (words only for GRID, words and
phones for TextGrid corpora). They read wherever they are pointed; the product never calls them
(its data is in the repository), training scripts and ``bench/`` point them at the developers'
corpus checkout or at the synthetic corpus made by :mod:`tools.synth`.

Layouts read
------------
GRID (``grid_clips``)
    ``video/<id>.mp4``, ``align/<id>.align`` (``start end word`` in 1/25000 s, ``sil``/``sp``
    for silence), optional ``manifest.tsv`` (``id ... transcript``), optional
    ``transcripts/<id>.txt``.
TextGrid speech (``textgrid_speech``)
    ``<name>.wav`` with ``<name>.TextGrid`` or ``<name>_phones.TextGrid`` +
    ``<name>_words.TextGrid``; transcript from ``<name>.lab`` / ``<name>.txt``, else the words
    tier. Optional ``manifest.tsv`` (``name speaker gender ...``), as the synthetic corpus has.
"""

from __future__ import annotations

import csv
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from rewrite.audio.segmentation import Interval, Segmentation, SegmentationError, read

GRID_UNITS_PER_SECOND = 25000.0
_GRID_SILENCE = frozenset({"sil", "sp"})
_GRID_GENDERS = {"s1": "male"}  # GRID speakers whose gender the data here documents


@dataclass(frozen=True)
class Utterance:
    """One labelled recording.

    ``audio`` may be a video file (GRID): load it with :func:`rewrite.media.load_audio`.
    ``speaker`` and ``gender`` (``"female"``/``"male"``) are None when the corpus does not say.
    """

    id: str
    audio: Path
    transcript: str
    reference: Segmentation
    source: str
    speaker: str | None = None
    gender: str | None = None


def read_grid_align(path: str | Path, duration: float | None = None) -> Segmentation:
    """A GRID ``.align`` file as a words-only :class:`Segmentation` (silences are gaps).

    ``duration`` defaults to the end of the last line (the clip's length in GRID).

    Raises
    ------
    SegmentationError
        When the file is missing or a line is not ``start end word`` with integer times.
    """
    path = Path(path)
    if not path.is_file():
        raise SegmentationError(f"{path}: no such alignment file; check the path")
    words: list[Interval] = []
    end_of_file = 0.0
    for number, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
        fields = line.split()
        if not fields:
            continue
        if len(fields) != 3 or not (fields[0].isdigit() and fields[1].isdigit()):
            raise SegmentationError(f"{path}:{number}: expected 'start end word' with times in 1/25000 s, found {line!r}")
        start, end = int(fields[0]) / GRID_UNITS_PER_SECOND, int(fields[1]) / GRID_UNITS_PER_SECOND
        end_of_file = max(end_of_file, end)
        if fields[2].lower() not in _GRID_SILENCE and end > start:
            words.append(Interval(fields[2].lower(), start, end))
    try:
        return Segmentation(words, [], end_of_file if duration is None else duration)
    except SegmentationError as exc:
        raise SegmentationError(f"{path}: {exc}") from None


def _manifest(path: Path, key: str) -> dict[str, dict[str, str]]:
    if not path.is_file():
        return {}
    with path.open(newline="", encoding="utf-8") as handle:
        return {row[key]: row for row in csv.DictReader(handle, delimiter="\t") if row.get(key)}


def grid_clips(grid_dir: str | Path, ids: Iterable[str] | None = None) -> list[Utterance]:
    """The GRID clips of ``grid_dir`` (all, or ``ids`` in that order) with their word alignments.

    The transcript is ``transcripts/<id>.txt`` if present, else the manifest's, else the
    alignment's words. Speaker and gender come from the manifest when it has them; otherwise
    the speaker is the folder name's last ``_`` part (``grid_s1`` -> ``s1``), and s1 is male.
    """
    grid_dir = Path(grid_dir)
    rows = _manifest(grid_dir / "manifest.tsv", "id")
    if ids is None:
        ids = sorted(p.stem for p in (grid_dir / "align").glob("*.align"))
    out = []
    for clip_id in ids:
        reference = read_grid_align(grid_dir / "align" / f"{clip_id}.align")
        text_file = grid_dir / "transcripts" / f"{clip_id}.txt"
        row = rows.get(clip_id, {})
        if text_file.is_file():
            transcript = text_file.read_text(encoding="utf-8").strip()
        else:
            transcript = row.get("transcript") or " ".join(w.label for w in reference.words)
        speaker = row.get("speaker") or grid_dir.name.split("_")[-1]
        out.append(Utterance(clip_id, grid_dir / "video" / f"{clip_id}.mp4", transcript, reference, "grid",
                             speaker, row.get("gender") or _GRID_GENDERS.get(speaker)))
    return out


def textgrid_speech(directory: str | Path, *, source: str | None = None) -> list[Utterance]:
    """Every ``<name>.wav`` of ``directory`` (recursively) that has a TextGrid, with its reference.

    Used for the benchmark's real speech recordings (MFA and praatIO examples) and for the
    synthetic corpus. A wav whose
    TextGrid cannot be read raises (a broken reference must not go unnoticed).
    """
    directory = Path(directory)
    out = []
    for wav in sorted(directory.rglob("*.wav")):
        reference = _reference_of(wav)
        if reference is None:
            continue
        rows = _manifest(wav.parent / "manifest.tsv", "name")
        row = rows.get(wav.stem, {})
        transcript = next((f.read_text(encoding="utf-8").strip() for f in (wav.with_suffix(".lab"), wav.with_suffix(".txt"))
                           if f.is_file()), " ".join(w.label for w in reference.words))
        out.append(Utterance(wav.stem, wav, transcript, reference, source or wav.parent.name,
                             row.get("speaker") or None, row.get("gender") or None))
    return out


def _reference_of(wav: Path) -> Segmentation | None:
    single = wav.with_suffix(".TextGrid")
    if single.is_file():
        return read(single)
    phones_file, words_file = wav.with_name(wav.stem + "_phones.TextGrid"), wav.with_name(wav.stem + "_words.TextGrid")
    if not phones_file.is_file():
        return None
    phones = read(phones_file)
    words = read(words_file).words if words_file.is_file() else []
    return Segmentation(words, phones.phones, phones.duration)
