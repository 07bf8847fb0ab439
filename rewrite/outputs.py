"""Writing output files safely: checked before the work starts, replaced only when complete.

Every command that writes a file follows the same rules, so a user never loses data to it:

- :func:`check_output` runs *before* any long work: a wrong suffix, a path that is a directory,
  a directory that cannot be created or written, or an output that is one of the command's own
  input files is a :class:`rewrite.errors.UserError` at once (not after minutes of tracking).
- :func:`atomic_output` writes to a hidden temporary name beside the target and renames it into
  place only when writing succeeded, so a failure or Ctrl-C leaves no half-written file, and an
  existing file of that name is replaced only by a complete new one. Replacing an existing output
  is the documented behaviour of every ``-o`` option (as with ``cp`` or ``ffmpeg -y``).
"""

from __future__ import annotations

import errno
import os
import secrets
import tempfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from rewrite.errors import UserError


class OutputError(UserError):
    """An output path that cannot be written (or must not be: it is an input)."""

    code = "bad_output"


def writable_dir(directory: str | os.PathLike[str], what: str = "output directory") -> Path:
    """``directory`` if it exists or can be created, and files can be written in it.

    Nothing is created: the check walks up to the nearest existing ancestor and probes it with a
    temporary file, because permission bits alone miss read-only file systems (and root).

    Raises
    ------
    OutputError
        A component of the path is a file, or the nearest existing directory is not writable.
    """
    directory = Path(directory)
    existing = directory
    while not existing.exists():
        if existing.parent == existing:
            break
        existing = existing.parent
    if not existing.is_dir():
        where = "is a file" if existing == directory else f"is inside {existing}, which is a file"
        raise OutputError(f"{directory}: {where}, not a directory; choose another {what}")
    try:
        with tempfile.TemporaryFile(dir=existing):
            pass
    except OSError as error:
        raise OutputError(f"{directory}: cannot write in {existing} ({error.strerror or error}); "
                          f"choose a writable {what}") from None
    return directory


def check_output(path: str | os.PathLike[str], *, suffixes: Iterable[str] = (), what: str = "output",
                 inputs: Iterable[str | os.PathLike[str] | None] = ()) -> Path:
    """Check an output path before the work that makes it; returns it as a :class:`~pathlib.Path`.

    Parameters
    ----------
    path
        Where the output will be written (it may exist: it is then replaced, see the module doc).
    suffixes
        Allowed suffixes with the dot, as the message should spell them (``(".TextGrid", ".json")``;
        compared ignoring case); empty allows any.
    what
        How the message names the output, e.g. ``"-o"`` or ``"--report"``.
    inputs
        The command's input files: writing over one of them is refused.

    Raises
    ------
    OutputError
        Wrong suffix, an existing directory, an input file, or an unwritable location.
    """
    path = Path(path)
    allowed = tuple(suffixes)
    if path.is_dir():
        raise OutputError(f"{what} {path}: is a directory; give the name of a file to write")
    if allowed and path.suffix.lower() not in {suffix.lower() for suffix in allowed}:
        raise OutputError(f"{what} {path}: the name must end in {' or '.join(allowed)}")
    if path.exists():
        for source in inputs:
            if source is not None and Path(source).exists() and os.path.samefile(path, source):
                raise OutputError(f"{what} {path}: is also an input of this command and would be overwritten; "
                                  "choose another output name")
    writable_dir(path.parent if str(path.parent) else Path("."), what=f"place for {what}")
    return path


@contextmanager
def atomic_output(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` (same suffix); on success it replaces ``path``.

    Parent directories are created. If the body raises, the temporary file is removed and an
    existing ``path`` is left as it was.

    >>> with atomic_output("out/result.json") as tmp:   # doctest: +SKIP
    ...     tmp.write_text("{}")
    """
    path = Path(path)
    partial = path.with_name(f".{path.stem}.{secrets.token_hex(4)}.partial{path.suffix}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        # created like any new file (mode 0o666 less the umask; mkstemp's would be 0o600)
        os.close(os.open(partial, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
    except OSError as error:
        raise _output_error(path, error) from None
    try:
        yield partial
        os.replace(partial, path)
    except OSError as error:
        partial.unlink(missing_ok=True)
        if error.errno in _USER_ERRNOS:
            raise _output_error(path, error) from None
        raise
    except BaseException:
        partial.unlink(missing_ok=True)
        raise


# OS errors a user fixes by choosing another place or freeing space (not bugs).
_USER_ERRNOS = frozenset({errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOSPC, errno.EDQUOT, errno.ENOTDIR,
                          errno.EISDIR, errno.EEXIST, errno.ENAMETOOLONG})


def _output_error(path: Path, error: OSError) -> OutputError:
    return OutputError(f"{path}: cannot be written ({error.strerror or error}); "
                       "choose another location or free some space")


def os_error_message(error: OSError) -> str | None:
    """A one-line message for an OS error a user can fix (disk full, read-only, permissions), else None.

    The CLI prints it instead of a traceback when such an error escapes from deep inside a stage.
    """
    if error.errno not in _USER_ERRNOS:
        return None
    where = f"{error.filename}: " if error.filename else ""
    return f"{where}{error.strerror}; check the path, its permissions and the free disk space"
