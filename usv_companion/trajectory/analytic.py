"""Closed-form reference paths, and sampling any path into waypoints (SPEC sections 7 and 9).

The paper's section 5.2 path (SPEC 7, scenario ``trajectory``) is a 1:2 Lissajous
figure-eight::

    x_d = A_x sin(w_x t),    y_d = -A_y cos(w_y t) + c_y

with A_x = 10 m, w_x = 0.02 pi rad/s, A_y = 20 m, w_y = 0.01 pi rad/s, c_y = 21.5 m,
over 200 s (``paper_5_2_trajectory()``).
"""

from __future__ import annotations

import math

import numpy as np

from usv_companion.trajectory.base import Trajectory, TrajectoryPoint
from usv_companion.trajectory.waypoints import MIN_LEG_LENGTH_M

PAPER_5_2_AMP_X_M = 10.0
PAPER_5_2_OMEGA_X_RAD_S = 0.02 * math.pi
PAPER_5_2_AMP_Y_M = 20.0
PAPER_5_2_OMEGA_Y_RAD_S = 0.01 * math.pi
PAPER_5_2_OFFSET_Y_M = 21.5
PAPER_5_2_DURATION_S = 200.0

SAMPLE_TIME_TOLERANCE = 1e-9
"""Relative slack when deciding whether `duration` is a whole number of sample periods."""


class LissajousTrajectory:
    """x_d = A_x sin(w_x t), y_d = -A_y cos(w_y t) + c_y, with exact derivatives.

    Implements the ``Trajectory`` protocol: on [0, duration] the closed form; before 0 the
    start point and after `duration` the end point, both with zero velocity/acceleration.
    """

    def __init__(
        self,
        amp_x: float,
        omega_x: float,
        amp_y: float,
        omega_y: float,
        offset_y: float,
        duration: float,
    ) -> None:
        values = (amp_x, omega_x, amp_y, omega_y, offset_y, duration)
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"Lissajous coefficients must be finite, got {values}")
        if duration <= 0.0:
            raise ValueError(f"duration must be > 0 s, got {duration}")
        self.amp_x, self.omega_x = float(amp_x), float(omega_x)
        self.amp_y, self.omega_y = float(amp_y), float(omega_y)
        self.offset_y = float(offset_y)
        self._duration = float(duration)
        start, end = self._eval(0.0), self._eval(self._duration)
        self._start_hold = TrajectoryPoint(start.x, start.y, 0.0, 0.0, 0.0, 0.0)
        self._end_hold = TrajectoryPoint(end.x, end.y, 0.0, 0.0, 0.0, 0.0)

    @property
    def duration(self) -> float:
        return self._duration

    def _eval(self, t: float) -> TrajectoryPoint:
        sx, cx = math.sin(self.omega_x * t), math.cos(self.omega_x * t)
        sy, cy = math.sin(self.omega_y * t), math.cos(self.omega_y * t)
        ax, wx, ay, wy = self.amp_x, self.omega_x, self.amp_y, self.omega_y
        return TrajectoryPoint(
            ax * sx,
            -ay * cy + self.offset_y,
            ax * wx * cx,
            ay * wy * sy,
            -ax * wx * wx * sx,
            ay * wy * wy * cy,
        )

    def sample(self, t: float) -> TrajectoryPoint:
        """p_d(t) and its first two derivatives, as Python floats."""
        t = float(t)
        if t < 0.0:
            return self._start_hold
        if t > self._duration:
            return self._end_hold
        return self._eval(t)


def paper_5_2_trajectory() -> LissajousTrajectory:
    """The paper's section 5.2 figure-eight (SPEC 7, scenario ``trajectory``)."""
    return LissajousTrajectory(
        PAPER_5_2_AMP_X_M,
        PAPER_5_2_OMEGA_X_RAD_S,
        PAPER_5_2_AMP_Y_M,
        PAPER_5_2_OMEGA_Y_RAD_S,
        PAPER_5_2_OFFSET_Y_M,
        PAPER_5_2_DURATION_S,
    )


def sample_times(duration: float, period_s: float) -> np.ndarray:
    """0, period, 2 period, ... and `duration` itself (the last interval may be shorter)."""
    if not (math.isfinite(period_s) and period_s > 0.0):
        raise ValueError(f"period_s must be finite and > 0, got {period_s}")
    if not (math.isfinite(duration) and duration > 0.0):
        raise ValueError(f"trajectory duration must be finite and > 0, got {duration}")
    n_full = math.floor(duration / period_s * (1.0 + SAMPLE_TIME_TOLERANCE))
    times = [k * period_s for k in range(n_full + 1)]
    if duration - times[-1] > SAMPLE_TIME_TOLERANCE * duration:
        times.append(duration)
    else:
        times[-1] = duration
    return np.asarray(times)


def sample_waypoints(traj: Trajectory, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Sample `traj` every `period_s` seconds into (waypoints (N, 2), leg speeds (N - 1,)).

    Waypoints are p_d at t = 0, period, ..., duration; each leg's speed is its chord length
    over its time, so a ``WaypointTrajectory`` built from them has knots exactly at the
    sample times. Samples that do not move (chord < ``MIN_LEG_LENGTH_M``) are dropped, so a
    path that stops part-way loses that dwell time (waypoints cannot express a hold).
    """
    times = sample_times(traj.duration, period_s)
    pts = np.array([traj.sample(float(t))[:2] for t in times])
    keep = [0]
    for k in range(1, len(pts)):
        if math.hypot(*(pts[k] - pts[keep[-1]])) >= MIN_LEG_LENGTH_M:
            keep.append(k)
    if len(keep) < 2:
        raise ValueError("trajectory does not move: fewer than 2 distinct samples")
    wp, tk = pts[keep], times[keep]
    speeds = np.hypot(*np.diff(wp, axis=0).T) / np.diff(tk)
    return wp, speeds
