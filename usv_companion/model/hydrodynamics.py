"""Speed-dependent damping coefficients of the VTec S-III (SPEC section 2, eq 5).

The simulator's plant and the controllers' nominal model (eqs 27, 37) both call
these, so there is one implementation of each formula.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from usv_companion.config.vehicle import Hull, SurgeDamping
from usv_companion.core.xp import Namespace

# Empirical sway-damping formula of SPEC 2: Y_v = 0.5 (-40 rho |v_r|) (1.1 + 0.0045 L/T
# - 0.1 b/T + 0.016 (b/T)^2); the remaining factors scale Y_r, N_v, N_r with -pi rho U T^2 L.
_YV_HALF = 0.5
_YV_SCALE = -40.0
_YV_C0, _YV_C1, _YV_C2, _YV_C3 = 1.1, 0.0045, 0.1, 0.016
_YR_FACTOR = 6.0
_NV_FACTOR = 0.06
_NR_FACTOR = 0.02


@dataclass(frozen=True)
class LinearDampingFactors:
    """Y_v = k_Yv |v_r|;  Y_r = k_Yr U;  N_v = k_Nv U;  N_r = k_Nr U  (SPEC 2)."""

    k_Yv: Any
    k_Yr: Any
    k_Nv: Any
    k_Nr: Any

    @classmethod
    def from_hull(cls, hull: Hull) -> LinearDampingFactors:
        L, T, b, rho = hull.L, hull.T, hull.b, hull.rho_w
        shape = _YV_C0 + _YV_C1 * L / T - _YV_C2 * b / T + _YV_C3 * (b / T) ** 2
        base = -math.pi * rho * T * T * L
        return cls(
            k_Yv=_YV_HALF * _YV_SCALE * rho * shape,
            k_Yr=_YR_FACTOR * base,
            k_Nv=_NV_FACTOR * base,
            k_Nr=_NR_FACTOR * base * L,
        )


def surge_damping_coefficients(sd: SurgeDamping, speed_abs: Any, xp: Namespace) -> tuple[Any, Any]:
    """(X_u, X_u|u|) scheduled on |u_r| (SPEC 2)."""
    low = speed_abs <= sd.switch_speed
    return xp.where(low, sd.X_u_low, sd.X_u_high), xp.where(low, sd.X_uu_low, sd.X_uu_high)


def surge_damping_force(sd: SurgeDamping, u: Any, xp: Namespace) -> Any:
    """X_u u + X_u|u| |u| u: the surge damping force (sign as in eq 21)."""
    au = xp.abs(u)
    X_u, X_uu = surge_damping_coefficients(sd, au, xp)
    return (X_u + X_uu * au) * u

