"""One vocabulary of element-wise operations for NumPy arrays and CasADi symbols.

The equations of the LPVMPC (eq. 8, eq. 12, Algorithm 1's rules) are written once, as functions
of vectors over the predicted steps, and evaluated two ways: on NumPy arrays (the readable
reference, the chapters and the tests) and on CasADi symbols, from which
:mod:`mpcbook.controllers.kernel` builds one compiled function per controller (the fast backends).
They use only arithmetic, slicing and the operations of the two namespaces below, chosen by
:func:`namespace` from the type of an argument. The model of eq. (3) does the same
(:func:`mpcbook.model.dynamics`).
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

__all__ = ["NUMPY", "CASADI", "namespace", "is_symbolic", "is_casadi"]

#: Below this |e|, sin(e) / e is evaluated by its Taylor series (error below 1e-19).
_SINC_SERIES = 1e-3


def is_symbolic(x: Any) -> bool:
    """Whether ``x`` is a CasADi symbol or expression (``SX``/``MX``)."""
    return isinstance(x, (ca.SX, ca.MX))


def is_casadi(x: Any) -> bool:
    """Whether ``x`` is any CasADi matrix: a symbol or expression, or a number (``DM``)."""
    return isinstance(x, (ca.SX, ca.MX, ca.DM))


class _NumPy:
    """Element-wise operations on NumPy arrays."""

    cos, sin, sqrt, abs = staticmethod(np.cos), staticmethod(np.sin), staticmethod(np.sqrt), staticmethod(np.abs)
    minimum, maximum = staticmethod(np.minimum), staticmethod(np.maximum)
    where = staticmethod(np.where)
    logical_or, logical_and = staticmethod(np.logical_or), staticmethod(np.logical_and)

    @staticmethod
    def clip(x: Any, lo: Any, hi: Any) -> Any:
        return np.minimum(np.maximum(x, lo), hi)

    @staticmethod
    def any(x: Any) -> Any:
        return np.any(x)

    @staticmethod
    def concat(parts: list) -> np.ndarray:
        return np.concatenate([np.atleast_1d(p) for p in parts])

    @staticmethod
    def sinc(e: Any) -> Any:
        """``sin(e) / e``, 1 at 0 (NumPy's ``sinc`` is the normalised one, ``sin(pi x) / (pi x)``)."""
        return np.sinc(np.asarray(e) / np.pi)

    @staticmethod
    def zeros_like(x: Any) -> Any:
        return np.zeros_like(np.asarray(x, dtype=float))


class _CasADi:
    """The same operations on CasADi symbols (element-wise on column vectors)."""

    cos, sin, sqrt, abs = staticmethod(ca.cos), staticmethod(ca.sin), staticmethod(ca.sqrt), staticmethod(ca.fabs)
    minimum, maximum = staticmethod(ca.fmin), staticmethod(ca.fmax)
    where = staticmethod(ca.if_else)
    logical_or, logical_and = staticmethod(ca.logic_or), staticmethod(ca.logic_and)

    @staticmethod
    def clip(x: Any, lo: Any, hi: Any) -> Any:
        return ca.fmin(ca.fmax(x, lo), hi)

    @staticmethod
    def any(x: Any) -> Any:
        return ca.mmax(x)

    @staticmethod
    def concat(parts: list) -> Any:
        return ca.vertcat(*parts)

    @staticmethod
    def sinc(e: Any) -> Any:
        return ca.if_else(ca.fabs(e) < _SINC_SERIES, 1.0 - e**2 / 6.0 + e**4 / 120.0, ca.sin(e) / e)

    @staticmethod
    def zeros_like(x: Any) -> Any:
        return ca.SX.zeros(x.shape)


NUMPY = _NumPy()
CASADI = _CasADi()


def namespace(*values: Any) -> _NumPy | _CasADi:
    """:data:`CASADI` if any value is a CasADi symbol, else :data:`NUMPY`."""
    return CASADI if any(is_symbolic(v) for v in values) else NUMPY
