r"""Stability of the discretised lateral modes: forward Euler, RK4 with sub-steps, ZOH.

The lateral block ``A_lat(vx)`` (:func:`~.modes.lateral_matrices`) is stable at every speed
for Table I, but its eigenvalues grow like ``1/vx`` as the car slows down. A one-step
method with stability function ``R`` maps it to ``R(h A_lat)^n`` per sample (``n`` sub-steps
of ``h = ts / n``):

* forward Euler (eq. 11b and eq. 13): ``R(z) = 1 + z``, one step;
* classical RK4: ``R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24``;
* zero-order hold (exact): ``exp(ts A_lat)``, python-control's :func:`control.c2d`.

The position and heading integrators sit at 1 in any of them; only the lateral block
decides. The sampled lateral modes are stable iff the spectral radius ``rho < 1``.
:func:`critical_speed` finds, by Brent's method on ``rho(vx) - 1``, the lowest speed at which
it crosses 1 from above: below it the discretisation is unstable (docs/paper-notes.md, euler-low-speed:
about 10 m/s for Euler at ``ts = 0.05 s``, 7.7 m/s for one RK4 step, 4.1 m/s for two).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import control as ct
import numpy as np
from scipy.optimize import brentq

from ..params import VehicleParams
from .modes import lateral_matrices, lateral_system

__all__ = [
    "spectral_radius",
    "euler_lateral_matrix",
    "rk4_lateral_matrix",
    "zoh_lateral_matrix",
    "critical_speed",
    "critical_euler_speed",
    "critical_rk4_speed",
    "stable_rk4_substeps",
    "stable_speed_range",
]


def spectral_radius(M: np.ndarray) -> float:
    """Largest eigenvalue magnitude of a square matrix."""
    return float(np.max(np.abs(np.linalg.eigvals(np.asarray(M, dtype=float)))))


def _check_ts(ts: float) -> float:
    ts = float(ts)
    if not np.isfinite(ts) or ts <= 0.0:
        raise ValueError(f"ts must be a finite positive sample time in s, got {ts}")
    return ts


def euler_lateral_matrix(vx: float, ts: float, params: VehicleParams | None = None) -> np.ndarray:
    """``I + ts A_lat(vx)``: the lateral block of forward Euler, eq. (13)."""
    A, _ = lateral_matrices(vx, params)
    return np.eye(2) + _check_ts(ts) * A


def rk4_lateral_matrix(vx: float, ts: float, substeps: int = 1,
                       params: VehicleParams | None = None) -> np.ndarray:
    """``R(h A_lat)^n`` with RK4's stability polynomial ``R``, ``n = substeps``, ``h = ts / n``."""
    if int(substeps) != substeps or substeps < 1:
        raise ValueError(f"substeps must be a positive integer, got {substeps}")
    A, _ = lateral_matrices(vx, params)
    hA = _check_ts(ts) / substeps * A
    R = np.eye(2) + hA @ (np.eye(2) + hA / 2 @ (np.eye(2) + hA / 3 @ (np.eye(2) + hA / 4)))
    return np.linalg.matrix_power(R, int(substeps))


def zoh_lateral_matrix(vx: float, ts: float, params: VehicleParams | None = None) -> np.ndarray:
    """``exp(ts A_lat(vx))`` by python-control's zero-order-hold :func:`control.c2d`."""
    return ct.c2d(lateral_system(vx, params), _check_ts(ts), method="zoh").A


def critical_speed(amplification: Callable[[float], np.ndarray], vx_range: tuple[float, float] = (0.01, 100.0),
                   n_grid: int = 400, xtol: float = 1e-10) -> float:
    """Lowest speed at which ``rho(amplification(vx))`` falls through 1, m/s.

    Parameters
    ----------
    amplification : callable
        ``vx -> M(vx)``, the per-sample lateral matrix.
    vx_range : (float, float)
        Speeds searched, m/s; a geometric grid of ``n_grid`` points brackets the crossing,
        then :func:`scipy.optimize.brentq` refines it to ``xtol``.

    Returns
    -------
    float
        ``vx_c`` such that ``rho > 1`` just below and ``rho < 1`` just above it; ``vx_range[0]``
        if the method is already stable at the lowest speed searched; ``inf`` if it is
        unstable at every speed searched (no speed is safe, e.g. Euler at ``ts = 0.2 s``).
    """
    lo, hi = (float(v) for v in vx_range)
    if not 0.0 < lo < hi:
        raise ValueError(f"vx_range must satisfy 0 < low < high, got {vx_range}")
    grid = np.geomspace(lo, hi, n_grid)
    excess = [spectral_radius(amplification(v)) - 1.0 for v in grid]
    if excess[0] < 0.0:
        return lo
    for i in range(n_grid - 1):
        if excess[i] >= 0.0 > excess[i + 1]:
            return brentq(lambda v: spectral_radius(amplification(v)) - 1.0, grid[i], grid[i + 1],
                          xtol=xtol)
    return math.inf  # unstable at every speed searched


def critical_euler_speed(ts: float, params: VehicleParams | None = None,
                         vx_range: tuple[float, float] = (0.01, 100.0)) -> float:
    """Speed below which forward Euler at ``ts`` makes the lateral modes unstable, m/s.

    The root of ``rho(I + ts A_lat(vx)) - 1`` (eq. 13's lateral block) found by Brent's
    method; about 10 m/s at ``ts = 0.05 s`` with Table I (docs/paper-notes.md, euler-low-speed), so the paper's
    start at 10 m/s sits on the boundary. See :func:`critical_speed` for ``vx_range``; the
    result is ``inf`` when Euler at ``ts`` is unstable at every speed in it.

    Parameters
    ----------
    ts : float
        Sample time, s.
    params : VehicleParams, optional
        Table I when ``None``.
    """
    ts = _check_ts(ts)
    return critical_speed(lambda v: euler_lateral_matrix(v, ts, params), vx_range)


def critical_rk4_speed(ts: float, substeps: int = 1, params: VehicleParams | None = None,
                       vx_range: tuple[float, float] = (0.01, 100.0)) -> float:
    """Speed below which ``substeps`` RK4 steps per sample ``ts`` make the lateral modes unstable, m/s.

    About 7.7 m/s for one step and 4.1 m/s for two at ``ts = 0.05 s`` (docs/paper-notes.md, euler-low-speed).
    """
    ts = _check_ts(ts)
    return critical_speed(lambda v: rk4_lateral_matrix(v, ts, substeps, params), vx_range)


def stable_rk4_substeps(ts: float, vx_min: float, params: VehicleParams | None = None,
                        max_substeps: int = 4096) -> int:
    """Fewest RK4 sub-steps per sample ``ts`` keeping the lateral modes stable down to ``vx_min``.

    For an RK4 prediction or plant (the scenario key ``discretization = "zoh"`` for the NMPC, docs/file-formats.md):
    the smallest ``n`` with ``critical_rk4_speed(ts, n) <= vx_min``. ``n`` sub-steps of ``ts``
    are stable exactly where one step of ``ts / n`` is, and the critical speed falls
    roughly like ``ts / n``.

    Parameters
    ----------
    ts : float
        Sample time, s.
    vx_min : float
        Lowest speed the prediction must handle, m/s (Table II: 1 m/s).
    """
    ts = _check_ts(ts)
    vx_min = float(vx_min)
    if not np.isfinite(vx_min) or vx_min <= 0.0:
        raise ValueError(f"vx_min must be a finite positive speed in m/s, got {vx_min}")
    lo = min(vx_min, 0.01) / 2.0
    n = 1
    while critical_rk4_speed(ts, n, params, vx_range=(lo, 100.0)) > vx_min:
        n *= 2
        if n > max_substeps:
            raise ValueError(f"more than {max_substeps} RK4 sub-steps needed at vx_min = {vx_min} m/s")
    low = n // 2 if n > 1 else 1  # bisect between the last failing and the first passing power of two
    while low < n:
        mid = (low + n) // 2
        if critical_rk4_speed(ts, mid, params, vx_range=(lo, 100.0)) <= vx_min:
            n = mid
        else:
            low = mid + 1
    return n


def stable_speed_range(amplification: Callable[[float], np.ndarray],
                       vx_range: tuple[float, float] = (0.01, 1000.0), n_grid: int = 600) -> tuple[float, float]:
    """``(low, high)``: the speeds between which the sampled lateral modes are stable, m/s.

    Forward Euler also loses stability at *high* speed, where the lateral modes approach
    the imaginary axis (``|1 + ts lambda|^2 = 1 + 2 ts Re(lambda) + ts^2 |lambda|^2``).
    ``high`` is ``inf`` when the method is still stable at ``vx_range[1]``; the range is
    ``(inf, inf)`` (empty) when it is stable nowhere.
    """
    low = critical_speed(amplification, vx_range, n_grid)
    if math.isinf(low):
        return math.inf, math.inf
    grid = np.geomspace(low * (1 + 1e-6), vx_range[1], n_grid)
    excess = [spectral_radius(amplification(v)) - 1.0 for v in grid]
    for i in range(n_grid - 1):
        if excess[i] < 0.0 <= excess[i + 1]:
            return low, brentq(lambda v: spectral_radius(amplification(v)) - 1.0, grid[i], grid[i + 1],
                               xtol=1e-10)
    return low, math.inf
