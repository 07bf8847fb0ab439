"""Exception types. Anything a user can cause derives from :class:`UserError`.

The CLI prints ``str(error)`` of a :class:`UserError` as one line and exits 2; the service maps
them to 4xx responses. Messages say what is wrong *and* what to do about it.
"""

from __future__ import annotations


class RewriteError(Exception):
    """Base class of every error this package raises on purpose."""


class UserError(RewriteError):
    """Bad input or options: the user can fix it. ``code`` is a stable machine-readable name."""

    code = "bad_input"


class MediaError(UserError):
    """A media file cannot be used."""

    code = "bad_media"


class MediaNotFoundError(MediaError):
    code = "file_missing"


class NotMediaError(MediaError):
    code = "not_media"


class CorruptMediaError(MediaError):
    code = "corrupt_media"


class EmptyMediaError(MediaError):
    code = "empty_media"


class NoVideoStreamError(MediaError):
    code = "no_video_stream"


class NoAudioStreamError(MediaError):
    code = "no_audio_stream"


class NoFaceError(UserError):
    """The footage has no usable face where one is needed."""

    code = "no_face"


class NoSpeechError(UserError):
    """The audio holds no speech to align or recognise."""

    code = "no_speech"


class SubjectError(UserError):
    """A subject directory is missing, unreadable, of another format version, or too thin."""

    code = "bad_subject"


class Canceled(RewriteError):
    """Raised by a progress callback to stop work at the next stage boundary."""
