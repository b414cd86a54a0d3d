"""Pieces shared by AITSMC and ASMC: the adaptive gain law (34) and u_a (33)."""

from __future__ import annotations

from typing import Any

from usv_companion.config.control import AdaptiveGains
from usv_companion.core.xp import Namespace


def auxiliary_control(K1: Any, K2: float, s: Any, xp: Namespace) -> Any:
    """u_a = -K1 |s|^(1/2) sign(s) - K2 s   (eq 33, 43)."""
    return -K1 * xp.copysign(xp.sqrt(xp.abs(s)), s) - K2 * s


def adaptive_gain_rate(K1: Any, s: Any, g: AdaptiveGains, xp: Namespace) -> Any:
    """K1dot of eq (34), exactly: k_theta sign(|s| - mu) while K1 > K_min, else K_min."""
    return xp.where(K1 > g.K_min, g.k_theta * xp.sign(xp.abs(s) - g.mu), g.K_min)


def advance_gain(K1: Any, s: Any, g: AdaptiveGains, dt: float, xp: Namespace) -> Any:
    """Forward-Euler step of eq (34), bounded above by K_max (SPEC 5.1)."""
    return xp.minimum(K1 + dt * adaptive_gain_rate(K1, s, g, xp), g.K_max)


def signed_power(x: Any, a: float, xp: Namespace) -> Any:
    """sign(x) |x|^a  (eqs 30, 40)."""
    return xp.copysign(xp.abs(x) ** a, x)
