"""Helpers of the tests that pass CasADi symbols to functions written for NumPy and CasADi alike."""

from __future__ import annotations

import warnings
from collections.abc import Iterator
from contextlib import contextmanager

import casadi as ca


@contextmanager
def casadi_only() -> Iterator[None]:
    """Warnings become errors: CasADi 3.7 only warns when a NumPy function is called on a CasADi value
    (its legacy behaviour, announced to change), so a function that picks the wrong operations fails here."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


def value_at(expression, symbol: ca.SX, value: float) -> float:
    """A scalar CasADi expression of one symbol, evaluated at ``value``."""
    return float(ca.Function("f", [symbol], [ca.SX(expression)])(value))
