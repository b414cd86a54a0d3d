"""Thrust <-> PWM through the configured monotone table (SPEC 9)."""

from __future__ import annotations

import bisect
import math

from usv_companion.config.thrusters import ThrusterConfig


class ThrustMap:
    """Piecewise-linear thrust(pwm) and its inverse; zero thrust maps to neutral PWM.

    The table's dead band (thrust 0 over a PWM interval) is why the inverse needs the
    neutral special case. Out-of-range inputs are clamped to the table's ends.
    """

    def __init__(self, cfg: ThrusterConfig) -> None:
        self.pwm = [float(p) for p in cfg.table.pwm]
        self.thrust = [float(t) for t in cfg.table.thrust]
        self.neutral = int(cfg.neutral_pwm)
        self.act_min, self.act_max = cfg.actuator_pwm_min, cfg.actuator_pwm_max
        self.t_min, self.t_max = self.thrust[0], self.thrust[-1]

    def pwm_to_thrust(self, pwm: float) -> float:
        xs, ys = self.pwm, self.thrust
        if not math.isfinite(pwm):
            return 0.0
        if pwm <= xs[0]:
            return ys[0]
        if pwm >= xs[-1]:
            return ys[-1]
        i = bisect.bisect_right(xs, pwm) - 1
        f = (pwm - xs[i]) / (xs[i + 1] - xs[i])
        return ys[i] + f * (ys[i + 1] - ys[i])

    def thrust_to_pwm(self, thrust: float) -> int:
        """Integer microseconds; 0 N (or a non-finite input) gives neutral."""
        if not math.isfinite(thrust) or thrust == 0.0:
            return self.neutral
        xs, ys = self.thrust, self.pwm
        if thrust <= xs[0]:
            return int(round(ys[0]))
        if thrust >= xs[-1]:
            return int(round(ys[-1]))
        if thrust > 0.0:
            i = bisect.bisect_right(xs, thrust) - 1  # rightmost segment with xs[i] <= T
        else:
            i = bisect.bisect_left(xs, thrust) - 1
        i = min(max(i, 0), len(xs) - 2)
        x0, x1 = xs[i], xs[i + 1]
        if x1 == x0:
            return int(round(ys[i + 1] if thrust > 0 else ys[i]))
        f = (thrust - x0) / (x1 - x0)
        return int(round(ys[i] + f * (ys[i + 1] - ys[i])))

    def pwm_to_actuator(self, pwm: float) -> float:
        """DO_SET_ACTUATOR's normalised value in [-1, 1] for a PWM."""
        half = 0.5 * (self.act_max - self.act_min)
        return max(-1.0, min(1.0, (pwm - self.neutral) / half))

    def actuator_to_pwm(self, value: float) -> float:
        half = 0.5 * (self.act_max - self.act_min)
        return self.neutral + max(-1.0, min(1.0, value)) * half
