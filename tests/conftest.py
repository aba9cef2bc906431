"""Shared fixtures: each chapter is executed at most once per test session.

``tests/test_chapters.py`` checks the runs and ``tests/test_book_browser.py`` builds the book
from the same runs, in whichever order pytest reaches them.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from mpcbook.book import ChapterError, ChapterRun

#: Seconds a chapter cell may run in the tests.
CELL_TIMEOUT_S = 600


class ChapterRuns:
    """Quick executions of the chapters, run on first request and kept for the session."""

    def __init__(self, factory: pytest.TempPathFactory) -> None:
        self._factory = factory
        self._runs: dict[Path, ChapterRun | ChapterError] = {}

    def get(self, chapter: Path) -> ChapterRun:
        """The executed chapter (``MPCBOOK_QUICK=1``); a failure is raised again, never re-run."""
        from mpcbook.book import ChapterError, execute_chapter  # nbformat and nbclient: only where a chapter runs

        if chapter not in self._runs:
            workdir = self._factory.mktemp(chapter.stem)
            try:
                self._runs[chapter] = execute_chapter(chapter, quick=True, timeout=CELL_TIMEOUT_S, workdir=workdir)
            except ChapterError as err:
                self._runs[chapter] = err
        run = self._runs[chapter]
        if isinstance(run, ChapterError):
            raise run
        return run


@pytest.fixture(scope="session")
def chapter_runs(tmp_path_factory: pytest.TempPathFactory) -> ChapterRuns:
    return ChapterRuns(tmp_path_factory)
