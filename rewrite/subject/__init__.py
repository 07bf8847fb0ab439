"""Stage 3, the subject database: footage cut into triphone clips (docs/subject-format.md).

:func:`build` makes (or extends) a subject directory, :meth:`Subject.load` opens one,
:func:`reindex` rebuilds its index from the files it keeps (:func:`load_or_upgrade` does that
for a subject of an older format version before opening it);
:mod:`~rewrite.subject.visemes` holds the viseme classes and D_p, :mod:`~rewrite.subject.clips`
the phone-timeline arithmetic, :mod:`~rewrite.subject.report` the coverage report.
"""

from rewrite.subject.database import (FORMAT, VERSION, ClipTable, FrameTable, Subject, SubjectVideo, build,
                                      load_or_upgrade, reindex)

__all__ = ["FORMAT", "VERSION", "ClipTable", "FrameTable", "Subject", "SubjectVideo", "build", "load_or_upgrade",
           "reindex"]
