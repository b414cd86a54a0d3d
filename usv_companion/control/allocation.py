"""Thrust allocation and saturation (SPEC 5.3, inverse of eq 6)."""

from __future__ import annotations

from typing import Any, NamedTuple

from usv_companion.config.vehicle import VehicleParams
from usv_companion.core.xp import Namespace


class Thrusts(NamedTuple):
    T_port: Any
    T_stbd: Any
    saturated: Any  # True where either thruster was clamped


class Allocator:
    """T_port = tau_u/2 + tau_r/B, T_stbd = tau_u/2 - tau_r/B, each clamped to limits."""

    def __init__(self, vp: VehicleParams, xp: Namespace) -> None:
        self.B = vp.B
        self.lo, self.hi = vp.thrust_min, vp.thrust_max
        self.xp = xp

    def allocate(self, tau_u: Any, tau_r: Any) -> Thrusts:
        xp = self.xp
        half = 0.5 * tau_u
        diff = tau_r / self.B
        port, stbd = half + diff, half - diff
        cp, cs = xp.clip(port, self.lo, self.hi), xp.clip(stbd, self.lo, self.hi)
        return Thrusts(cp, cs, (cp != port) | (cs != stbd))

    def forces(self, T_port: Any, T_stbd: Any) -> tuple[Any, Any]:
        """tau_u, tau_r of eq (6)."""
        return T_port + T_stbd, (T_port - T_stbd) * (0.5 * self.B)
