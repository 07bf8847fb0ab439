"""Whose face to follow where several are visible: the ``person`` rule, from text and back, and
the choice among the faces found at the start of a shot.

The rule is read once (command line, API, a subject's settings) and applied by
:func:`rewrite.face.track.track_video` wherever tracking (re)starts; it knows nothing of tracking.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rewrite.errors import UserError
from rewrite.face.detect import Detection


@dataclass(frozen=True)
class PersonAt:
    """The person whose face is nearest the pixel ``(x, y)``; ``t`` (seconds) is the frame the
    point was read on, where the followed face must cover it (checked after tracking)."""

    x: float
    y: float
    t: float = 0.0


Person = str | int | PersonAt
"""Which face to follow: ``"auto"`` (largest and most central), ``"largest"``, ``"center"``, the
index of the face counted from the left of the frame at the start of a shot, or the face nearest
a point (:class:`PersonAt`)."""


def choose_person(faces: list[Detection], person: Person, width: int, height: int) -> Detection | None:
    """The face to follow at the start of a shot, by the ``person`` rule (see :data:`Person`)."""
    if not faces:
        return None
    centre = np.array([width / 2, height / 2])
    half_diagonal = math.hypot(width, height) / 2

    def centrality(face: Detection) -> float:
        return 1.0 - float(np.linalg.norm(face.centre - centre)) / half_diagonal

    if person == "largest":
        return max(faces, key=lambda f: f.area)
    if person == "center":
        return max(faces, key=centrality)
    if person == "auto":
        return max(faces, key=lambda f: math.sqrt(f.area) * centrality(f))
    if isinstance(person, PersonAt):
        return min(faces, key=lambda f: float(np.linalg.norm(f.centre - np.array([person.x, person.y]))))
    if isinstance(person, int) and not isinstance(person, bool):
        ordered = sorted(faces, key=lambda f: f.centre[0])
        return ordered[person] if 0 <= person < len(ordered) else None
    raise UserError(f"person must be 'auto', 'largest', 'center' or a face index from the left, got {person!r}")


PERSON_CHOICES = "auto, largest, center, a face index counted from the left (0, 1, ...) or a point X,Y[@T]"


def parse_person(value: str) -> Person:
    """A ``person`` option from text (command line, API): a rule name, an integer index, or
    ``X,Y`` / ``X,Y@T`` (pixels of the frame at T seconds, default 0)."""
    value = value.strip().lower()
    if value.lstrip("-").isdigit():
        return int(value)
    if value in ("auto", "largest", "center", "centre"):
        return "center" if value == "centre" else value
    point, _, time = value.partition("@")
    try:
        x, y = (float(part) for part in point.split(","))
        at = PersonAt(x, y, float(time) if time else 0.0)
    except ValueError:
        at = None
    if at is not None and min(at.x, at.y, at.t) >= 0:
        return at
    raise UserError(f"--person {value!r}: use {PERSON_CHOICES}")


def person_text(person: Person) -> str:
    """``person`` as :func:`parse_person` reads it (for reports)."""
    if isinstance(person, PersonAt):
        return f"{person.x:g},{person.y:g}@{person.t:g}"
    return str(person)
