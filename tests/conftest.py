"""Fixtures shared by several test modules. pytest finds them here; nothing imports this file
(plain helpers the tests call themselves are in support.py, see its docstring)."""

from __future__ import annotations

from pathlib import Path

import pytest
from support import (BLANKED_FRAMES, EDIT_CLIPS, SAMPLE_SUBJECT_CLIPS, blanked_copy, joined_edit, sample_text,
                     sample_video)

from rewrite.subject import Subject


@pytest.fixture(scope="session")
def sample_subject_sources(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[Path], list[str]]:
    """The videos and transcripts :func:`sample_subject_dir` is built from: six bundled clips and a
    copy of ``swih6n`` with frames 30-39 blanked (for tests that look the subject up by its inputs)."""
    blanked = blanked_copy(sample_video("swih6n"), tmp_path_factory.mktemp("blanked") / "swih6n_blanked.mp4",
                           BLANKED_FRAMES)
    videos = [sample_video(c) for c in SAMPLE_SUBJECT_CLIPS] + [blanked]
    texts = [sample_text(c) for c in SAMPLE_SUBJECT_CLIPS] + [sample_text("swih6n")]
    return videos, texts


@pytest.fixture(scope="session")
def sample_subject_dir(sample_subject_sources: tuple[list[Path], list[str]],
                       tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A subject built once per session with the real pipeline (segment, track, index) from
    :func:`sample_subject_sources`.

    Treat it as read-only; tests that change a subject build or copy their own.
    """
    from rewrite.pipeline import build_subject

    videos, texts = sample_subject_sources
    out = tmp_path_factory.mktemp("sample-subject") / "subject"
    build_subject(videos, out, transcripts=texts)
    return out


@pytest.fixture(scope="module")
def subject(sample_subject_dir: Path) -> Subject:
    """:func:`sample_subject_dir` loaded. Module-scoped: each module gets its own object, as when
    each module loaded it, so no module sees what another did to it; a load takes well under 0.5 s."""
    return Subject.load(sample_subject_dir)


@pytest.fixture(scope="session")
def sample_edit(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """9 s of edit (three bundled clips not used as line audio) for insert mode."""
    return joined_edit([sample_video(c) for c in EDIT_CLIPS], tmp_path_factory.mktemp("edit") / "edit.mp4")
