"""A time-parameterised C2 cubic spline through waypoints (SPEC sections 1, 6 and 9).

Method
------
* Knot times: ``t_0 = 0``, ``t_{i+1} = t_i + |p_{i+1} - p_i| / v_i`` with ``v_i`` the
  commanded speed of leg ``i``. Time is therefore (approximately) arc length over speed, and
  the boat passes each waypoint at the time a constant-speed traveller on the polyline would.
* ``x(t)`` and ``y(t)`` are independent cubic splines through ``(t_i, p_i)``, C2 at interior
  knots (position, velocity and acceleration continuous), so the course angle
  ``gamma_p = atan2(ydot_d, xdot_d)`` of the guidance (SPEC 6) never jumps.
* End conditions: *clamped*. The velocity at the start is the first leg's velocity
  ``(p_1 - p_0) / (t_1 - t_0)`` (along the first leg at that leg's speed), and at the end the
  last leg's velocity. With two waypoints this gives the straight leg at constant speed.
  Chosen over "not-a-knot" because it keeps the path pointing along the first/last leg and
  behaves sensibly for 2 or 3 waypoints.
* Between knots the speed follows the spline, so it is the commanded speed "on average":
  sharp turns or a short leg next to a long one make the spline swing wide and speed up or
  slow down locally (a cubic spline does not bound overshoot). Sample a smooth path densely
  (as ``sample_waypoints`` does) to reproduce it closely.
* Outside ``[0, duration]`` the ``Trajectory`` protocol applies: the start point (before 0)
  or the end point (after ``duration``) with zero velocity and acceleration.

Consecutive duplicate waypoints (legs shorter than ``MIN_LEG_LENGTH_M``) are merged; the
merged waypoints share one time in ``waypoint_times``.
"""

from __future__ import annotations

from bisect import bisect_right

import numpy as np
from numpy.typing import ArrayLike

from usv_companion.trajectory.base import TrajectoryPoint

MIN_LEG_LENGTH_M = 1e-6
"""Legs shorter than this are zero-length: their end waypoint is merged into the previous."""

_XY = 2
_new_point = tuple.__new__  # TrajectoryPoint(...) without the keyword-argument machinery


def _solve_clamped_second_derivatives(
    h: np.ndarray, p: np.ndarray, v_start: np.ndarray, v_end: np.ndarray
) -> np.ndarray:
    """Second derivatives M (n+1, 2) of the clamped cubic spline through p at spacings h.

    Tridiagonal system (Thomas algorithm, strictly diagonally dominant, so no pivoting)::

        2 h_0 M_0 + h_0 M_1                             = 6 (s_0 - v_start)
        h_{i-1} M_{i-1} + 2 (h_{i-1} + h_i) M_i + h_i M_{i+1} = 6 (s_i - s_{i-1})
        h_{n-1} M_{n-1} + 2 h_{n-1} M_n                 = 6 (v_end - s_{n-1})

    with ``s_i = (p_{i+1} - p_i) / h_i`` the secant slopes.
    """
    n = len(h)  # number of segments; n + 1 knots
    s = np.diff(p, axis=0) / h[:, None]
    sub = np.zeros(n + 1)
    diag = np.empty(n + 1)
    sup = np.zeros(n + 1)
    rhs = np.empty((n + 1, _XY))
    diag[0], sup[0], rhs[0] = 2.0 * h[0], h[0], 6.0 * (s[0] - v_start)
    diag[n], sub[n], rhs[n] = 2.0 * h[n - 1], h[n - 1], 6.0 * (v_end - s[n - 1])
    if n > 1:
        sub[1:n] = h[:-1]
        diag[1:n] = 2.0 * (h[:-1] + h[1:])
        sup[1:n] = h[1:]
        rhs[1:n] = 6.0 * (s[1:] - s[:-1])
    # Forward elimination.
    c = np.empty(n + 1)
    d = np.empty((n + 1, _XY))
    c[0] = sup[0] / diag[0]
    d[0] = rhs[0] / diag[0]
    for i in range(1, n + 1):
        denom = diag[i] - sub[i] * c[i - 1]
        c[i] = sup[i] / denom
        d[i] = (rhs[i] - sub[i] * d[i - 1]) / denom
    # Back substitution.
    m = np.empty((n + 1, _XY))
    m[n] = d[n]
    for i in range(n - 1, -1, -1):
        m[i] = d[i] - c[i] * m[i + 1]
    return m


class WaypointTrajectory:
    """C2 cubic spline through waypoints, timed by per-leg speeds (see the module docstring).

    `waypoints`: (N, 2) local NED metres (x north, y east), N >= 2 with at least two
    distinct points. `speeds`: N - 1 leg speeds in m/s (> 0), or one speed for every leg.
    Raises ``ValueError`` naming the problem for bad inputs.
    """

    def __init__(self, waypoints: ArrayLike, speeds: float | ArrayLike) -> None:
        wp = np.asarray(waypoints, dtype=float)
        if wp.ndim != 2 or wp.shape[1] != _XY:
            raise ValueError(f"waypoints must have shape (N, 2), got {wp.shape}")
        if len(wp) < 2:
            raise ValueError(f"need at least 2 waypoints, got {len(wp)}")
        if not np.all(np.isfinite(wp)):
            bad = int(np.flatnonzero(~np.all(np.isfinite(wp), axis=1))[0])
            raise ValueError(f"waypoint {bad} is not finite: {wp[bad].tolist()}")
        sp = np.asarray(speeds, dtype=float)
        if sp.ndim == 0:
            sp = np.full(len(wp) - 1, float(sp))
        if sp.shape != (len(wp) - 1,):
            raise ValueError(
                f"need one speed per leg ({len(wp) - 1}) or a single speed, got shape {sp.shape}"
            )
        if not np.all(np.isfinite(sp)):
            raise ValueError(f"leg speed {int(np.flatnonzero(~np.isfinite(sp))[0])} is not finite")
        if np.any(sp <= 0.0):
            bad = int(np.flatnonzero(sp <= 0.0)[0])
            raise ValueError(f"leg speed {bad} must be > 0 m/s, got {sp[bad]}")

        # Merge zero-length legs: knot_of[k] = index of the knot input waypoint k maps to.
        lengths = np.hypot(*np.diff(wp, axis=0).T)
        keep = np.concatenate(([True], lengths >= MIN_LEG_LENGTH_M))
        knot_of = np.cumsum(keep) - 1
        pts = wp[keep]
        if len(pts) < 2:
            raise ValueError("waypoints must contain at least 2 distinct points")
        # Kept point j (> 0) ends input leg j - 1, which is not zero-length: that leg's speed
        # is the speed of the merged leg (any duplicates before it contribute no distance).
        leg_speeds = sp[np.flatnonzero(keep)[1:] - 1]
        h = np.hypot(*np.diff(pts, axis=0).T) / leg_speeds
        knots = np.concatenate(([0.0], np.cumsum(h)))

        v_start = (pts[1] - pts[0]) / h[0]
        v_end = (pts[-1] - pts[-2]) / h[-1]
        m = _solve_clamped_second_derivatives(h, pts, v_start, v_end)

        # Per segment, in s = t - t_i: p = a + b s + c s^2 + d s^3.
        a = pts[:-1]
        c = m[:-1] / 2.0
        d = (m[1:] - m[:-1]) / (6.0 * h[:, None])
        b = (pts[1:] - pts[:-1]) / h[:, None] - h[:, None] * (2.0 * m[:-1] + m[1:]) / 6.0
        self._a, self._b, self._c, self._d = a, b, c, d
        # Plain-float tuples for the scalar hot path, with derivative factors folded in:
        # (t_i, ax, bx, cx, dx, 2cx, 3dx, 6dx, ay, by, cy, dy, 2cy, 3dy, 6dy)
        self._coef: list[tuple[float, ...]] = [
            (
                float(knots[i]),
                *(float(v) for v in (a[i, 0], b[i, 0], c[i, 0], d[i, 0])),
                float(2.0 * c[i, 0]), float(3.0 * d[i, 0]), float(6.0 * d[i, 0]),
                *(float(v) for v in (a[i, 1], b[i, 1], c[i, 1], d[i, 1])),
                float(2.0 * c[i, 1]), float(3.0 * d[i, 1]), float(6.0 * d[i, 1]),
            )
            for i in range(len(h))
        ]
        self._knots_list = [float(t) for t in knots]
        self._knots = knots
        self._nseg = len(h)
        self._duration = float(knots[-1])
        self._points = pts
        self._leg_speeds = leg_speeds
        self._waypoint_times = tuple(float(knots[k]) for k in knot_of)
        self._start_hold = TrajectoryPoint(float(pts[0, 0]), float(pts[0, 1]), 0.0, 0.0, 0.0, 0.0)
        self._end_hold = TrajectoryPoint(float(pts[-1, 0]), float(pts[-1, 1]), 0.0, 0.0, 0.0, 0.0)

    @property
    def duration(self) -> float:
        """Time at which the last waypoint is reached, seconds."""
        return self._duration

    @property
    def waypoint_times(self) -> tuple[float, ...]:
        """Time each input waypoint is reached (merged duplicates share a time), seconds."""
        return self._waypoint_times

    @property
    def knot_times(self) -> np.ndarray:
        """Knot times of the spline (one per distinct waypoint), seconds."""
        return self._knots.copy()

    @property
    def points(self) -> np.ndarray:
        """The distinct waypoints the spline passes through, (K, 2) metres."""
        return self._points.copy()

    @property
    def leg_speeds(self) -> np.ndarray:
        """Commanded speed of each leg between distinct waypoints, m/s."""
        return self._leg_speeds.copy()

    def sample(self, t: float) -> TrajectoryPoint:
        """p_d(t) and its first two derivatives, as Python floats (t finite, seconds)."""
        t = float(t)
        if t < 0.0:
            return self._start_hold
        if t > self._duration:
            return self._end_hold
        i = bisect_right(self._knots_list, t) - 1
        if i >= self._nseg:
            i = self._nseg - 1
        t0, ax, bx, cx, dx, cx2, dx3, dx6, ay, by, cy, dy, cy2, dy3, dy6 = self._coef[i]
        s = t - t0
        return _new_point(
            TrajectoryPoint,
            (
                ax + s * (bx + s * (cx + s * dx)),
                ay + s * (by + s * (cy + s * dy)),
                bx + s * (cx2 + s * dx3),
                by + s * (cy2 + s * dy3),
                cx2 + s * dx6,
                cy2 + s * dy6,
            ),
        )

    def sample_many(self, t: ArrayLike) -> np.ndarray:
        """Vectorised `sample`: an (len(t), 6) array of (x, y, xdot, ydot, xddot, yddot)."""
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        i = np.clip(np.searchsorted(self._knots, tt, side="right") - 1, 0, self._nseg - 1)
        s = (tt - self._knots[i])[:, None]
        a, b, c, d = self._a[i], self._b[i], self._c[i], self._d[i]
        out = np.concatenate(
            (
                a + s * (b + s * (c + s * d)),
                b + s * (2.0 * c + s * 3.0 * d),
                2.0 * c + s * 6.0 * d,
            ),
            axis=1,
        )
        before, after = tt < 0.0, tt > self._duration
        out[before] = np.asarray(self._start_hold)
        out[after] = np.asarray(self._end_hold)
        return out

