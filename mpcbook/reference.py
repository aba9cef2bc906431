"""Kinematic references from a fixed map (Sec. III-A, eq. 9-10) and road generators.

Only the points ``(X_ref_k, Y_ref_k)``, one per sample, are given. From them:

* ``psi_ref_k = atan2(Y_k - Y_{k-1}, X_k - X_{k-1})`` (eq. 9). The paper writes
  ``arctan`` of the ratio, which loses the quadrant; ``atan2`` of the same
  differences is the robust reading (docs/paper-notes.md, atan2). The sequence is unwrapped so
  it is continuous. **First point**: there is no ``k - 1``, so ``psi_ref_0`` continues the
  heading sequence linearly, ``psi_ref_0 = 2 psi_ref_1 - psi_ref_2`` (``psi_ref_1`` with only two
  points). A straight road keeps its heading and a circle its yaw rate from the first row on.
* ``omega_ref_k = (psi_ref_k - psi_ref_{k-1}) / ts`` for ``k >= 1``, ``omega_ref_0 = omega_ref_1``.
* eq. (10) rotates the displacement ``(X_k - X_{k-1}, Y_k - Y_{k-1})`` into the body frame
  of ``psi_ref_k``, giving ``(x_k, y_k)``. That displacement over one sample is the
  body-frame velocity times ``ts``. (The paper's text differences ``x_k - x_{k-1}`` once
  more, which would be an acceleration times ``ts``; a straight road at constant spacing
  must give ``vx_ref = spacing / ts``, so we read it as the displacement.) The backward
  displacement alone is the mean speed over ``[t_{k-1}, t_k]``, i.e. the speed half a sample
  *before* the sample; on a road whose spacing grows or shrinks the closed loop then lags
  its reference by that half sample (on ``paper-rt`` the RMS position error is 0.127 m with
  it and 0.111 m without, NMPC). So ``vx_ref_k`` is the speed **at** the sample: the mean of
  eq. (10)'s displacements before and after point ``k``, ``vx_ref_k = (x_k + x_{k+1}) / (2 ts)``
  (the backward one alone at the last point). With ``psi_ref_k`` the direction of the same
  segment, ``y_k = 0`` and ``vy_ref = 0`` exactly. The first point copies the second.

**End of the road**: a horizon window that reaches past the last point repeats the
last reference state (:func:`horizon_window`); the default number of closed-loop
steps is chosen so that no window needs it.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import cumulative_trapezoid

__all__ = [
    "kinematic_reference",
    "horizon_window",
    "paper_sine_road",
    "PAPER_SINE",
    "GENERATORS",
]


def kinematic_reference(x: np.ndarray, y: np.ndarray, ts: float) -> np.ndarray:
    """Reference states ``z_ref_k = [X, Y, vx, vy, psi, omega]`` from road points (eq. 9-10).

    Parameters
    ----------
    x, y : numpy.ndarray, shape (n,)
        Reference points, one per sample, m; ``n >= 2`` and no two consecutive equal.
    ts : float
        Sample time, s.

    Returns
    -------
    numpy.ndarray, shape (n, 6)
        Reference states in m, m, m/s, m/s, rad, rad/s.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if x.shape != y.shape or x.ndim != 1 or x.size < 2:
        raise ValueError("x and y must be 1-D arrays of the same length >= 2")
    dX = np.diff(x)
    dY = np.diff(y)
    if np.any(np.hypot(dX, dY) == 0.0):
        raise ValueError("two consecutive reference points coincide: the heading is undefined")
    psi = np.empty_like(x)
    psi[1:] = np.unwrap(np.arctan2(dY, dX))  # eq. (9), atan2 reading
    psi[0] = 2.0 * psi[1] - psi[2] if x.size > 2 else psi[1]  # first-point convention
    omega = np.empty_like(x)
    omega[1:] = np.diff(psi) / ts
    omega[0] = omega[1]
    # eq. (10): rotate the displacement into the body frame of psi_ref_k
    c, s = np.cos(psi[1:]), np.sin(psi[1:])
    x_body = c * dX + s * dY
    y_body = -s * dX + c * dY
    vx = np.empty_like(x)
    vy = np.empty_like(x)
    vx[1:] = x_body / ts  # backward: the mean speed over [t_{k-1}, t_k]
    vx[1:-1] = 0.5 * (x_body[:-1] + x_body[1:]) / ts  # centred: the speed at t_k
    vy[1:] = y_body / ts
    vx[0], vy[0] = vx[1], vy[1]
    return np.column_stack([x, y, vx, vy, psi, omega])


def horizon_window(reference: np.ndarray, k: int, horizon: int) -> np.ndarray:
    """Rows ``k, ..., k + horizon`` of a reference, the last row repeated past the end.

    Parameters
    ----------
    reference : numpy.ndarray, shape (n, 6)
        Reference states (:func:`kinematic_reference`).
    k : int
        Current sample.
    horizon : int
        Prediction horizon N.

    Returns
    -------
    numpy.ndarray, shape (horizon + 1, 6)
        ``z_ref_{i|k}`` for ``i = 0..N`` (end-of-road convention: hold the last row).
    """
    if 0 <= k and k + horizon < len(reference):  # inside the road: a copy of the slice
        return reference[k:k + horizon + 1].copy()
    idx = np.minimum(np.arange(k, k + horizon + 1), len(reference) - 1)
    return reference[idx]


# ---------------------------------------------------------------------------
# The paper's road, reconstructed (docs/paper-notes.md, road-reconstruction)
# ---------------------------------------------------------------------------

#: Parameters of the reconstructed ``paper-sine`` road. The centre line is
#: ``Y(X) = A (1 - cos(2 pi X / L))``: it starts at the origin with zero slope, and
#: its first inflection point ``(L / 4, A)`` is the paper's obstacle centre
#: ``(29.4819, 17.4753)``, so ``L = 4 * 29.4819`` and ``A = 17.4753``. Points are
#: spaced along the arc so that the reference speed is
#: ``v(X) = v_bend + (v_straight - v_bend) sin^2(2 pi X / L)``: ``v_bend = 10 m/s`` at
#: the crests and troughs (the start speed of z0) and ``v_straight = 50 km/h`` at the
#: inflection points, where the obstacle stands.
PAPER_SINE = {
    "amplitude": 17.4753,  # m, A: the obstacle's Y
    "wavelength": 4.0 * 29.4819,  # m, L: the obstacle's X is a quarter wavelength
    "v_bend": 10.0,  # m/s, reference speed at crests and troughs
    "v_straight": 50.0 / 3.6,  # m/s, reference speed at the inflection points
    "n_points": 294,  # samples: 285 closed-loop steps with N = 8
    "ts": 0.05,  # s
}


def paper_sine_road(amplitude: float = PAPER_SINE["amplitude"],
                    wavelength: float = PAPER_SINE["wavelength"],
                    v_bend: float = PAPER_SINE["v_bend"],
                    v_straight: float = PAPER_SINE["v_straight"],
                    n_points: int = PAPER_SINE["n_points"],
                    ts: float = PAPER_SINE["ts"]) -> tuple[np.ndarray, np.ndarray]:
    """Reference points of the reconstructed paper road (``generator = "paper-sine"``).

    Parameters
    ----------
    amplitude, wavelength : float
        ``A`` and ``L`` of ``Y(X) = A (1 - cos(2 pi X / L))``, m.
    v_bend, v_straight : float
        Reference speed at crests/troughs and at inflection points, m/s.
    n_points : int
        Number of points (one per sample).
    ts : float
        Sample time, s; the spacing between points is ``v(X) ts``.

    Returns
    -------
    x, y : numpy.ndarray, shape (n_points,)
        Non-equidistant points along the sine, m.
    """
    k = 2.0 * math.pi / wavelength
    # arc length s(X) on a fine grid, then X(s) by interpolation
    X_fine = np.linspace(0.0, 2.0 * wavelength, 200_001)
    slope = amplitude * k * np.sin(k * X_fine)
    s_fine = cumulative_trapezoid(np.sqrt(1.0 + slope**2), X_fine, initial=0.0)

    def speed(X: float) -> float:
        return v_bend + (v_straight - v_bend) * math.sin(k * X) ** 2

    xs = [0.0]
    s = 0.0
    for _ in range(n_points - 1):
        # midpoint rule on the speed profile for the arc advanced in one sample
        X_mid = float(np.interp(s + 0.5 * speed(xs[-1]) * ts, s_fine, X_fine))
        s += speed(X_mid) * ts
        xs.append(float(np.interp(s, s_fine, X_fine)))
    x = np.array(xs)
    y = amplitude * (1.0 - np.cos(k * x))
    return x, y


#: Road generators usable as ``[road] generator = "..."`` in a scenario file.
GENERATORS = {"paper-sine": paper_sine_road}
