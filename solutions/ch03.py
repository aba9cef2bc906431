"""Reference solutions of chapter 3's exercises (tested in tests/test_exercises_ch03.py)."""

from __future__ import annotations

import math

import numpy as np


def heading_reference(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``psi_ref`` of eq. (9): atan2 of the backward differences, unwrapped; the first point
    continues the sequence linearly, ``psi_0 = 2 psi_1 - psi_2``."""
    psi = np.unwrap(np.arctan2(np.diff(y), np.diff(x)))  # psi_1 .. psi_{n-1}
    first = 2.0 * psi[0] - psi[1] if psi.size > 1 else psi[0]
    return np.concatenate([[first], psi])


def road_halfspaces(X_ref: float, Y_ref: float, psi_ref: float, R1: float,
                    R2: float) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (6): ``e_lat <= R2`` and ``-e_lat <= R1`` with ``e_lat = n . ([X, Y] - r)`` (eq. 4)."""
    n = np.array([-math.sin(psi_ref), math.cos(psi_ref)])  # left normal
    r = np.array([X_ref, Y_ref])
    return np.array([n, -n]), np.array([n @ r + R2, R1 - n @ r])


def tangent_halfspace(obstacle, X_ref: float, Y_ref: float, psi_ref: float,
                      side: int) -> tuple[float, float, float]:
    """Eq. (8) for a reference point inside the disc: the tangent where the lateral line
    through the reference point meets the circle on the free side."""
    center = np.array([obstacle.x, obstacle.y])
    t = np.array([math.cos(psi_ref), math.sin(psi_ref)])
    n = side * np.array([-math.sin(psi_ref), math.cos(psi_ref)])
    s = float(t @ (np.array([X_ref, Y_ref]) - center))  # along the road from the centre
    touch = center + s * t + math.sqrt(obstacle.radius**2 - s**2) * n
    nu = (touch - center) / obstacle.radius
    return float(nu[0]), float(nu[1]), float(nu @ touch)
