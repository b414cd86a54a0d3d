"""Small signal estimators shared by the guidance and the controllers (on `xp`)."""

from __future__ import annotations

from typing import Any


def increment_power(q: Any, last: Any, x: Any, dt: float, T: float) -> Any:
    """One step of the running mean square of x's increment from `last` (time constant T)."""
    d = x - last
    return q + dt / (T + dt) * (d * d - q)


def curvature_power(q: Any, last2: Any, last: Any, x: Any, dt: float, T: float) -> Any:
    """One step of the running mean square of x's second difference, divided by 3.

    White noise of standard deviation sigma gives (x - 2 last + last2)^2 = 6 sigma^2 on
    average, so q ~ 2 sigma^2 as `increment_power` gives; a signal's own smooth motion
    adds only (xddot dt^2)^2, a factor (omega dt)^2 below its increment's (xdot dt)^2.
    """
    d = x - 2.0 * last + last2
    return q + dt / (T + dt) * (d * d / 3.0 - q)


class IncrementPower:
    """Running mean square q of a signal's tick-to-tick increment (first-order, time T).

    White measurement noise of standard deviation sigma, sampled at the tick rate, gives
    q ~ 2 sigma^2 (held at half the tick rate, q ~ sigma^2); a clean signal moving at a
    rate xdot gives q ~ (xdot dt)^2. `reset()`: the next `step` starts from q = 0.
    """

    STATE = ("last", "q")

    def __init__(self, T: float) -> None:
        self.T = T
        self.last: Any = None
        self.q: Any = 0.0

    def reset(self) -> None:
        self.last = None

    def step(self, dt: float, x: Any) -> Any:
        if self.last is None:
            self.last, self.q = x + 0.0, 0.0 * x
            return self.q
        self.q = increment_power(self.q, self.last, x, dt, self.T)
        self.last = x
        return self.q
