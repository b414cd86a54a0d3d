"""Tracking metrics of SPEC section 8, accumulated tick by tick (CLI, logs, campaigns).

Works on floats or (N,) arrays. Sums use the rectangle rule with the tick length dt.
"""

from __future__ import annotations

import math
from typing import Any

from usv_companion.core.xp import Namespace

METRIC_KEYS = (
    "iae_u",
    "iae_psi",
    "rms_u",
    "rms_psi",
    "overshoot_u",
    "saturation_fraction",
    "rms_position_error_after_30s",
    "max_position_error_after_30s",
    "thrust_total_variation",
    "wall_time_s",
)
POSITION_WINDOW_START_S = 30.0


class MetricsAccumulator:
    """Running sums for SPEC 8. `overshoot` only where u_d is constant (speed-heading)."""

    def __init__(
        self,
        xp: Namespace,
        track_overshoot: bool,
        track_position: bool,
        position_after_s: float = POSITION_WINDOW_START_S,
    ) -> None:
        self.xp = xp
        self.track_overshoot = track_overshoot
        self.track_position = track_position
        self.position_after_s = position_after_s
        self.ticks = 0
        self.time = 0.0
        self.iae_u: Any = 0.0
        self.iae_psi: Any = 0.0
        self.sq_u: Any = 0.0
        self.sq_psi: Any = 0.0
        self.sat: Any = 0.0
        self.tv: Any = 0.0
        self.max_over: Any = -math.inf
        self.pos_sq: Any = 0.0
        self.pos_max: Any = 0.0
        self.pos_n = 0
        self.last_T_port: Any = 0.0
        self.last_T_stbd: Any = 0.0
        self.has_last = False

    STATE = (
        "iae_u", "iae_psi", "sq_u", "sq_psi", "sat", "tv", "max_over", "pos_sq", "pos_max",
        "last_T_port", "last_T_stbd",
    )
    """The running sums (floats or (N,) arrays); the tick counters are Python ints."""

    def update(
        self,
        t: float,
        dt: float,
        e_u: Any,
        e_psi: Any,
        u: Any,
        u_d: Any,
        saturated: Any,
        T_port: Any,
        T_stbd: Any,
        position_error: Any = None,
    ) -> None:
        in_window = self.advance_clock(t, dt, position_error is not None)
        self.accumulate(dt, in_window, e_u, e_psi, u, u_d, saturated, T_port, T_stbd,
                        position_error)

    def advance_clock(self, t: float, dt: float, has_position: bool) -> bool:
        """Count one tick; True when it falls in the position-error window (t >= 30 s)."""
        self.ticks += 1
        self.time += dt
        in_window = (
            self.track_position and has_position and t >= self.position_after_s - 1e-9
        )
        self.pos_n += int(in_window)
        return in_window

    def accumulate(
        self,
        dt: float,
        in_window: bool,
        e_u: Any,
        e_psi: Any,
        u: Any,
        u_d: Any,
        saturated: Any,
        T_port: Any,
        T_stbd: Any,
        position_error: Any = None,
    ) -> None:
        """Add one tick to the running sums (the part of `update` that is arithmetic)."""
        xp = self.xp
        self.iae_u = self.iae_u + xp.abs(e_u) * dt
        self.iae_psi = self.iae_psi + xp.abs(e_psi) * dt
        self.sq_u = self.sq_u + e_u * e_u
        self.sq_psi = self.sq_psi + e_psi * e_psi
        self.sat = self.sat + saturated
        if self.has_last:
            self.tv = (
                self.tv + xp.abs(T_port - self.last_T_port) + xp.abs(T_stbd - self.last_T_stbd)
            )
        self.last_T_port, self.last_T_stbd, self.has_last = T_port, T_stbd, True
        if self.track_overshoot:
            self.max_over = xp.maximum(self.max_over, u - u_d)
        if in_window:
            self.pos_sq = self.pos_sq + position_error * position_error
            self.pos_max = xp.maximum(self.pos_max, position_error)

    def result(self, wall_time_s: float) -> dict[str, Any]:
        """Metrics as floats (one vehicle) or arrays (a batch); None where not applicable."""
        xp = self.xp
        n = max(self.ticks, 1)
        out: dict[str, Any] = {
            "iae_u": self.iae_u,
            "iae_psi": self.iae_psi,
            "rms_u": xp.sqrt(self.sq_u / n),
            "rms_psi": xp.sqrt(self.sq_psi / n),
            "overshoot_u": xp.maximum(self.max_over, 0.0) if self.track_overshoot else None,
            "saturation_fraction": self.sat / n,
            "rms_position_error_after_30s": None,
            "max_position_error_after_30s": None,
            "thrust_total_variation": self.tv,
            "wall_time_s": wall_time_s,
        }
        if self.track_position and self.pos_n:
            out["rms_position_error_after_30s"] = xp.sqrt(self.pos_sq / self.pos_n)
            out["max_position_error_after_30s"] = self.pos_max
        return out
