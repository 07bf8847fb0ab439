"""Insert mode and the person followed, on the API: the ``at``, ``until`` and ``person`` fields.

A job with ``at`` puts its line into the ``background`` edit at that time (:func:`rewrite.pipeline.dub`
with ``at``). A batch whose every audio has an ``at`` (repeated fields, in the audios' order) is one
edit with all its lines in place: one job, one output (:func:`rewrite.pipeline.dub_lines`); the
lines' windows are checked against the edit and each other here, so an overlap is a 422 before
anything is queued.
"""

from __future__ import annotations

import math
from typing import Any

from app.errors import ApiError
from app.uploads import Form
from rewrite.errors import UserError


def _seconds(text: str, name: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not 0 <= value < 24 * 3600:
        raise ApiError(422, "bad_option", f"{name}={text!r}: give a time in seconds from the edit's start")
    return value


def person_option(form: Form) -> str | None:
    """The ``person`` field, checked (422 if it is not a rule, an index or a point ``x,y@t``)."""
    from rewrite.face.track import parse_person, person_text

    text = form.value("person")
    if text is None or not text.strip():
        return None
    try:
        return person_text(parse_person(text))
    except UserError as error:
        raise ApiError(422, "bad_option", str(error).replace("--person", "person")) from None


def insert_times(form: Form, lines: int, has_edit: bool) -> list[dict[str, float | None]] | None:
    """``[{"at": s, "until": s or None}, ...]`` per line, or None without ``at`` (a plain dub).

    ``until`` is optional; in a batch give one per audio, empty where the line's own length is meant.
    """
    ats = [v for v in form.values("at") if v.strip()]
    untils = form.values("until")
    if not ats:
        if any(v.strip() for v in untils):
            raise ApiError(422, "bad_option", "until needs at (where the line starts)")
        return None
    if not has_edit:
        raise ApiError(422, "bad_option", "at puts the line into an edit: send the edit as the 'background' video")
    if len(ats) != lines:
        raise ApiError(422, "bad_option", f"{len(ats)} 'at' values for {lines} audio files; "
                                          "give one per audio, in order")
    if untils and len(untils) != lines:
        raise ApiError(422, "bad_option", f"{len(untils)} 'until' values for {lines} audio files; give one per audio "
                                          "(empty for the line's own length) or none")
    times = []
    for n, at in enumerate(ats):
        until = untils[n] if untils and untils[n].strip() else None
        times.append({"at": _seconds(at, "at"), "until": None if until is None else _seconds(until, "until")})
    return times


def check_windows(times: list[dict[str, float | None]], line_seconds: list[float], edit_info: Any) -> None:
    """422 when a line falls outside the edit or two lines overlap (:func:`rewrite.composite.insert.place_lines`)."""
    from rewrite.composite.insert import place_lines

    fps = float(edit_info.video.fps)
    try:
        place_lines([(t["at"], t["until"], s) for t, s in zip(times, line_seconds)], float(edit_info.duration), fps,
                    float(edit_info.video.start_time))
    except UserError as error:
        message = str(error).replace("--at", "at").replace("--until", "until")
        raise ApiError(422, "bad_window", message) from None
