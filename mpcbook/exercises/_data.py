"""Expected values stored as data, for the few checks whose answer no identity pins down.

Eq. (12) is one of many exact embeddings; which entries are *the paper's* is a choice, and
computing it in the check would print the answer. Those entries are stored instead, in
``mpcbook/exercises/data/NAME.json``, written by the instructors' script
``solutions/make_check_data.py`` from the reference solutions; a test proves the stored
numbers equal both the reference solutions and the package's own implementation.
"""

from __future__ import annotations

import json
from functools import cache
from importlib import resources
from typing import Any

__all__ = ["stored_cases"]


@cache
def _load(name: str) -> dict[str, Any]:
    return json.loads(resources.files(__package__).joinpath("data", f"{name}.json").read_text(encoding="utf-8"))


def stored_cases(name: str) -> list[dict[str, Any]]:
    """The stored cases of ``data/NAME.json`` (a list of dicts of numbers and lists)."""
    return _load(name)["cases"]
