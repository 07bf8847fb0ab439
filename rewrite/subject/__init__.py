"""Stage 3, the subject database: footage cut into triphone clips (docs/subject-format.md).

:func:`build` makes (or extends) a subject directory, :meth:`Subject.load` opens one,
:func:`reindex` rebuilds its index from the files it keeps (:func:`load_or_upgrade` does that
for a subject of an older format version before opening it). Modules:
:mod:`~rewrite.subject.tables` the frame and clip tables (pure arrays),
:mod:`~rewrite.subject.storage` the loaded :class:`Subject`, its manifest, generations and lock,
:mod:`~rewrite.subject.build` the parallel build and the re-index,
:mod:`~rewrite.subject.mouths` the mouth store, :mod:`~rewrite.subject.visemes` the viseme
classes and D_p, :mod:`~rewrite.subject.clips` the phone-timeline arithmetic,
:mod:`~rewrite.subject.report` the coverage report.
"""

from rewrite.subject.build import build, load_or_upgrade, reindex
from rewrite.subject.storage import FORMAT, VERSION, Subject
from rewrite.subject.tables import ClipTable, FrameTable, SubjectVideo

__all__ = ["FORMAT", "VERSION", "ClipTable", "FrameTable", "Subject", "SubjectVideo", "build", "load_or_upgrade",
           "reindex"]
