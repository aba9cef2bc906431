"""What a check returns or raises: a passed :class:`CheckResult`, or an :class:`ExerciseFailure`.

A failure's message is one short paragraph in plain words (which case, which term or
entry, by how much, then a hint). In a notebook it is shown as that paragraph, not as a
traceback through the check's source: IPython renders an exception with
``_render_traceback_`` by calling it.
"""

from __future__ import annotations

import textwrap
from dataclasses import dataclass

__all__ = ["ExerciseFailure", "ExerciseNotAttempted", "CheckResult", "paragraph"]

#: Width of the printed paragraphs, characters.
WIDTH = 100


def paragraph(text: str, prefix: str = "") -> str:
    """``prefix + text`` wrapped to :data:`WIDTH` characters (one paragraph, no traceback)."""
    return textwrap.fill(f"{prefix}{text}", width=WIDTH, break_long_words=False, break_on_hyphens=False)


class ExerciseFailure(AssertionError):
    """The student's answer is wrong; the message says where and by how much."""

    label = "NOT YET"

    def _render_traceback_(self) -> list[str]:  # IPython: show the paragraph instead of a traceback
        return [paragraph(str(self), f"{self.label}: ")]


class ExerciseNotAttempted(ExerciseFailure):
    """The student's function still raises ``NotImplementedError``."""

    label = "NOT ATTEMPTED"


@dataclass(frozen=True)
class CheckResult:
    """A passed check.

    Attributes
    ----------
    name : str
        Name of the check function.
    cases : int
        Number of seeded cases the answer was compared on.
    seed : int
        Seed of the case generator (re-run with the same seed to reproduce).
    note : str
        Anything worth telling the student beyond "passed".
    """

    name: str
    cases: int
    seed: int
    note: str = ""

    @property
    def passed(self) -> bool:
        """Always ``True``: a failed check raises instead of returning."""
        return True

    def __str__(self) -> str:
        text = f"PASSED {self.name}: {self.cases} seeded cases agree (seed {self.seed})."
        return f"{text} {self.note}" if self.note else text
