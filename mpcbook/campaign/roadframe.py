"""Road coordinates along a polyline: arc length and lateral offset (left positive), m.

A campaign moves obstacles and the start "along the road" and "across it". Both directions
are those of the reference polyline's segment nearest to the point: for a point ``p`` whose
nearest segment is ``a_j -> a_{j+1}`` (unit direction ``d_j``, left normal ``n_j``),

* ``s = S_j + d_j . (p - a_j)`` with ``S_j`` the arc length at ``a_j`` (not clipped to the
  segment, so points before the start or past the end extend the first or last segment), and
* ``e = n_j . (p - a_j)``, the signed distance to that segment's line.

:func:`road_point` is the inverse: the point at arc length ``s`` on the polyline (extended
along its first and last segment), moved ``e`` along that segment's left normal.
"""

from __future__ import annotations

import numpy as np

__all__ = ["RoadFrame", "road_coordinates", "road_point"]


class RoadFrame:
    """The segments of a polyline and their arc lengths.

    Parameters
    ----------
    xy : numpy.ndarray, shape (n, 2)
        Road points, m (``n >= 2``, no two consecutive equal).
    """

    def __init__(self, xy: np.ndarray) -> None:
        xy = np.asarray(xy, dtype=float)
        self.a = xy[:-1]
        d = np.diff(xy, axis=0)
        length = np.hypot(d[:, 0], d[:, 1])
        self.d = d / length[:, None]
        self.n = np.column_stack([-self.d[:, 1], self.d[:, 0]])
        self.S = np.concatenate([[0.0], np.cumsum(length)])

    @property
    def length(self) -> float:
        """Total arc length, m."""
        return float(self.S[-1])

    def nearest_segment(self, p: np.ndarray) -> int:
        """Index of the segment nearest to the point ``p`` (m)."""
        rel = np.asarray(p, dtype=float) - self.a
        seg = np.diff(self.S)
        t = np.clip(np.einsum("ij,ij->i", rel, self.d), 0.0, seg)
        gap = rel - t[:, None] * self.d
        return int(np.argmin(np.hypot(gap[:, 0], gap[:, 1])))


def road_coordinates(frame: RoadFrame, p: np.ndarray) -> tuple[float, float, np.ndarray, np.ndarray]:
    """``(s, e, d, n)`` of the point ``p``: arc length and lateral offset (m), road direction and left normal.

    ``d`` and ``n`` (unit vectors) are those of the nearest segment (module notes).
    """
    j = frame.nearest_segment(p)
    rel = np.asarray(p, dtype=float) - frame.a[j]
    return float(frame.S[j] + frame.d[j] @ rel), float(frame.n[j] @ rel), frame.d[j], frame.n[j]


def road_point(frame: RoadFrame, s: float, e: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The point at arc length ``s`` and lateral offset ``e`` (m), with the segment's direction and left normal."""
    j = int(np.clip(np.searchsorted(frame.S, s, side="right") - 1, 0, len(frame.a) - 1))
    p = frame.a[j] + (s - frame.S[j]) * frame.d[j] + e * frame.n[j]
    return p, frame.d[j], frame.n[j]
