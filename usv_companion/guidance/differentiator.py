"""Reference differentiators (SPEC 5.1): estimates of psidot_d, psiddot_d and udot_d.

A critically damped second-order linear filter
    z1dot = z2,   z2dot = omega_n^2 (y - z1) - 2 zeta omega_n z2
tracks the input y; z2 estimates ydot and z2dot estimates yddot, with a lag of about
2 zeta / omega_n. It is advanced with semi-implicit Euler at the control rate.
Headings are unwrapped first (`AngleUnwrapper`), never differenced wrapped.
"""

from __future__ import annotations

from typing import Any

from usv_companion.config.control import ReferenceFilterParams
from usv_companion.core.xp import Namespace


class AngleUnwrapper:
    """Continuous angle from a wrapped one: adds the wrapped increment each call."""

    STATE = ("value",)

    def __init__(self, xp: Namespace) -> None:
        self.xp = xp
        self.value: Any = None

    def reset(self) -> None:
        self.value = None

    def step(self, wrapped: Any) -> Any:
        if self.value is None:
            self.value = wrapped + 0.0
        else:
            self.value = self.value + self.xp.wrap(wrapped - self.value)
        return self.value


class LinearDifferentiator:
    """Second-order linear filter; `step` returns (ydot_hat, yddot_hat)."""

    STATE = ("z1", "z2")

    def __init__(self, params: ReferenceFilterParams, xp: Namespace) -> None:
        self.w2 = params.omega_n**2
        self.c = 2.0 * params.zeta * params.omega_n
        self.xp = xp
        self.z1: Any = None
        self.z2: Any = 0.0

    def reset(self) -> None:
        self.z1 = None

    def step(self, dt: float, y: Any) -> tuple[Any, Any]:
        if self.z1 is None:
            self.z1, self.z2 = y + 0.0, 0.0 * y
        acc = self.w2 * (y - self.z1) - self.c * self.z2
        self.z2 = self.z2 + dt * acc
        self.z1 = self.z1 + dt * self.z2
        return self.z2, acc
