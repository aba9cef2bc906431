"""Reference solutions of chapter 8's exercises (tested in tests/test_exercises_ch08.py)."""

from __future__ import annotations

import numpy as np

from mpcbook.lpv import continuous_matrices
from mpcbook.params import VehicleParams


def secant_embedding(z_bar: np.ndarray, u_bar: np.ndarray, psi_anchor: float, params: VehicleParams):
    """The secant embedding: ``sin(e) = (sin(e_s) / e_s) e`` with ``e = psi - psi_anchor``, in the frame
    of the anchor heading; rows 3c-3f of eq. (12)."""
    vx, vy, psi = z_bar[2], z_bar[3], z_bar[4]
    A, B = continuous_matrices(np.array([vx, vy, u_bar[0], psi]), params)
    e = psi - psi_anchor
    R = np.array([[np.cos(psi_anchor), -np.sin(psi_anchor)], [np.sin(psi_anchor), np.cos(psi_anchor)]])
    A[0:2, 2:4] = np.cos(e) * R
    heading = np.sinc(e / np.pi) * (R @ np.array([-vy, vx]))  # np.sinc(x / pi) = sin(x) / x
    A[0:2, 4] = heading
    c = np.zeros(6)
    c[0:2] = -heading * psi_anchor
    return A, B, c


def ltv_model(z_bar: np.ndarray, u_bar: np.ndarray, params: VehicleParams):
    """Jacobians of eq. (3) and the affine term, written out."""
    P = params
    vx, vy, psi, om = z_bar[2], z_bar[3], z_bar[4], z_bar[5]
    delta = u_bar[0]
    bf, br, gf, gr = P.beta_f, P.beta_r, P.gamma_f, P.gamma_r
    front, rear = vy + P.l_f * om, P.l_r * om - vy
    A = np.zeros((6, 6))
    A[0, 2:5] = np.cos(psi), -np.sin(psi), -vx * np.sin(psi) - vy * np.cos(psi)
    A[1, 2:5] = np.sin(psi), np.cos(psi), vx * np.cos(psi) - vy * np.sin(psi)
    A[2, 3], A[2, 5] = om, vy
    A[3, 2] = -om + (bf * np.cos(delta) * front - br * rear) / vx**2
    A[3, 3] = -(bf * np.cos(delta) + br) / vx
    A[3, 5] = -vx - (bf * np.cos(delta) * P.l_f - br * P.l_r) / vx
    A[4, 5] = 1.0
    A[5, 2] = (gf * front + gr * rear) / vx**2
    A[5, 3] = (gr - gf) / vx
    A[5, 5] = -(gf * P.l_f + gr * P.l_r) / vx
    B = np.zeros((6, 2))
    B[2, 1] = 1.0
    B[3, 0] = bf * (np.cos(delta) - (delta - front / vx) * np.sin(delta))
    B[5, 0] = gf
    alpha_f, alpha_r = delta - front / vx, rear / vx
    f = np.array([vx * np.cos(psi) - vy * np.sin(psi), vx * np.sin(psi) + vy * np.cos(psi),
                  om * vy + u_bar[1],
                  -om * vx + bf * alpha_f * np.cos(delta) + br * alpha_r, om, gf * alpha_f - gr * alpha_r])
    return A, B, f - A @ z_bar - B @ u_bar


def closed_loop_cost(states, inputs, reference, Q, R, P_terminal):
    """Eq. (11a) along the closed loop: stage costs for k < K, terminal weight on the last sample."""
    e = states - reference
    return float(np.sum(e[:-1] ** 2 @ Q) + np.sum(inputs ** 2 @ R) + e[-1] ** 2 @ P_terminal)
