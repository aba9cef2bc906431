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

__all__ = [
    "kinematic_reference",
    "horizon_window",
    "paper_sine_road",
    "PAPER_SINE",
    "circuit_road",
    "CIRCUIT",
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
    from scipy.integrate import cumulative_trapezoid  # here: the command line's parser imports this module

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


# ---------------------------------------------------------------------------
# A generated circuit: straights, bends of several radii, a chicane and a hairpin
# ---------------------------------------------------------------------------

#: The circuit's layout at ``scale = 1``, driven anticlockwise from the middle of the start straight:
#: ``("straight", length_m)`` or ``("bend", angle_deg, radius_m)`` (positive angles turn left). The
#: bends turn 360 degrees in all; the two straights marked ``None`` are solved so that the lap closes.
CIRCUIT_LAYOUT: tuple[tuple, ...] = (
    ("straight", 200.0), ("bend", 90.0, 30.0), ("straight", 120.0), ("bend", -40.0, 25.0), ("straight", 30.0),
    ("bend", 40.0, 25.0), ("straight", 60.0), ("bend", 90.0, 60.0), ("straight", None), ("bend", 135.0, 15.0),
    ("straight", 80.0), ("bend", -45.0, 40.0), ("straight", None), ("bend", 90.0, 35.0), ("straight", 60.0),
)
#: Parameters of the ``circuit`` road (:func:`circuit_road`): one lap of 2.0 km in about 3,250 samples of
#: 0.05 s, at 6 m/s in the hairpin and 15 m/s on the straights.
CIRCUIT = {
    "scale": 1.455,  # multiplies every length and radius of CIRCUIT_LAYOUT
    "v_max": 15.0,  # m/s, on the straights
    "lateral_accel": 1.655,  # m/s^2, v = sqrt(a / kappa) in the bends: 6 m/s in the hairpin
    "accel": 1.0,  # m/s^2, the speed profile's acceleration out of a bend
    "decel": 2.5,  # m/s^2, its braking into one
    "transition": 10.0,  # m, each change of curvature is a linear ramp this long (a clothoid)
    "n_points": 3260,  # one lap and a horizon
    "ts": 0.05,  # s
}
_CIRCUIT_DS = 0.05  # m, arc-length grid of the construction


def _circuit_curvature(layout: tuple, scale: float, free: tuple[float, float], transition: float) -> np.ndarray:
    """Curvature (1/m) on the arc-length grid of one lap, each step smoothed into a linear ramp."""
    parts, unknown = [], iter(free)
    for seg in layout:
        if seg[0] == "straight":
            length = next(unknown) if seg[1] is None else scale * seg[1]
            parts.append(np.zeros(max(0, int(round(length / _CIRCUIT_DS)))))
        else:
            angle, radius = math.radians(seg[1]), scale * seg[2]
            n = int(round(abs(angle) * radius / _CIRCUIT_DS))
            parts.append(np.full(n, angle / (n * _CIRCUIT_DS)))
    kappa = np.concatenate(parts)
    m = max(1, int(round(transition / _CIRCUIT_DS)))
    periodic = np.concatenate([kappa[-m:], kappa, kappa[:m]])
    return np.convolve(periodic, np.ones(m) / m, mode="same")[m:-m]  # a box filter keeps each bend's angle


def _circuit_xy(kappa: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions of the grid points of a curvature profile from the origin, heading 0 (midpoint rule)."""
    psi = np.concatenate([[0.0], np.cumsum(kappa) * _CIRCUIT_DS])
    mid = psi[:-1] + 0.5 * kappa * _CIRCUIT_DS
    x = np.concatenate([[0.0], np.cumsum(np.cos(mid)) * _CIRCUIT_DS])
    y = np.concatenate([[0.0], np.cumsum(np.sin(mid)) * _CIRCUIT_DS])
    return x, y


def circuit_road(scale: float = CIRCUIT["scale"], v_max: float = CIRCUIT["v_max"],
                 lateral_accel: float = CIRCUIT["lateral_accel"], accel: float = CIRCUIT["accel"],
                 decel: float = CIRCUIT["decel"], transition: float = CIRCUIT["transition"],
                 n_points: int = CIRCUIT["n_points"], ts: float = CIRCUIT["ts"]) -> tuple[np.ndarray, np.ndarray]:
    """Reference points of a closed circuit (``generator = "circuit"``), laps repeated as ``n_points`` needs.

    The layout :data:`CIRCUIT_LAYOUT` (scaled) gives the curvature as a function of arc length, each
    change of curvature a linear ramp of ``transition`` m; heading and position are its integrals,
    and the two free straights are solved (Newton) so that the lap ends where it starts; the rounding
    of the segments to the grid leaves a gap of millimetres, spread linearly over the lap. The speed
    profile is ``v = min(v_max, sqrt(lateral_accel / |kappa|))``, limited by ``accel`` out of and
    ``decel`` into every bend (forward and backward passes, twice round the lap, so the profile is
    periodic). Points are placed ``ts`` apart in time along it.

    Parameters
    ----------
    scale : float
        Multiplies every length and radius of the layout.
    v_max : float
        Speed on the straights, m/s.
    lateral_accel : float
        Lateral acceleration the speed profile allows in the bends, m/s^2.
    accel, decel : float
        Acceleration out of and braking into the bends, m/s^2.
    transition : float
        Length of each curvature ramp, m.
    n_points : int
        Number of points (one per sample); more than a lap's worth start the next lap.
    ts : float
        Sample time, s.

    Returns
    -------
    x, y : numpy.ndarray, shape (n_points,)
        Points along the circuit, m; the lap starts at the origin heading along X.
    """
    free = np.array([200.0 * scale, 200.0 * scale])

    def gap(lengths: np.ndarray) -> np.ndarray:
        x, y = _circuit_xy(_circuit_curvature(CIRCUIT_LAYOUT, scale, tuple(lengths), transition))
        return np.array([x[-1], y[-1]])

    for _ in range(4):  # the gap is linear in the free lengths up to the grid's rounding
        r = gap(free)
        J = np.column_stack([gap(free + e) - r for e in np.eye(2)])
        free = free - np.linalg.solve(J, r)
    kappa = _circuit_curvature(CIRCUIT_LAYOUT, scale, tuple(free), transition)
    x, y = _circuit_xy(kappa)
    s = np.arange(len(x)) * _CIRCUIT_DS
    length = s[-1]
    x, y = x - x[-1] * s / length, y - y[-1] * s / length  # close the lap exactly
    v = np.minimum(v_max, np.sqrt(lateral_accel / np.maximum(np.abs(np.append(kappa, kappa[0])), 1e-12)))
    for _ in range(2):  # periodic profile: forward (accelerating), then backward (braking) passes
        for i in range(1, len(v)):
            v[i] = min(v[i], math.sqrt(v[i - 1] ** 2 + 2.0 * accel * _CIRCUIT_DS))
        v[0] = v[-1] = min(v[0], v[-1])
        for i in range(len(v) - 2, -1, -1):
            v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2.0 * decel * _CIRCUIT_DS))
        v[0] = v[-1] = min(v[0], v[-1])
    t = np.concatenate([[0.0], np.cumsum(_CIRCUIT_DS / (0.5 * (v[1:] + v[:-1])))])
    lap_time = t[-1]
    samples = np.arange(n_points) * ts
    laps, within = np.divmod(samples, lap_time)
    s_k = np.interp(within, t, s)
    return np.interp(s_k, s, x), np.interp(s_k, s, y)


#: Road generators usable as ``[road] generator = "..."`` in a scenario file.
GENERATORS = {"paper-sine": paper_sine_road, "circuit": circuit_road}
