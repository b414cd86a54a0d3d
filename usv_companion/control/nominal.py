"""Nominal model terms f, g of the surge (eqs 27-28) and yaw (eqs 37-38) dynamics.

They use the nominal parameters from config; whatever the plant does beyond them is
part of the uncertainty Delta. The controllers never see the simulator's truth model.
"""

from __future__ import annotations

from typing import Any

from usv_companion.config.vehicle import VehicleParams
from usv_companion.core.xp import Namespace
from usv_companion.model.hydrodynamics import LinearDampingFactors, surge_damping_force


class NominalModel:
    """f_u, g_u, f_psi, g_psi for the VTec S-III (or any twin-hull in vehicle.yaml)."""

    def __init__(self, vp: VehicleParams, xp: Namespace) -> None:
        self.vp = vp
        self.xp = xp
        self.g_u = 1.0 / vp.m11  # eq 28
        self.g_psi = 1.0 / vp.m33  # eq 38
        self.k_Nr = LinearDampingFactors.from_hull(vp.hull).k_Nr

    def f_u(self, u: Any, v: Any, r: Any) -> Any:
        """Eq (27): [(m - Y_vdot) v r + X_u|u| |u| u + X_u u] / (m - X_udot)."""
        vp = self.vp
        return self.g_u * (vp.m22 * v * r + surge_damping_force(vp.surge_damping, u, self.xp))

    def f_psi(self, u: Any, v: Any, r: Any) -> Any:
        """Eq (37): [(Y_vdot - X_udot) u v + N_r|r| |r| r + N_r r] / m33, N_r = k_Nr U."""
        vp, xp = self.vp, self.xp
        N_r = self.k_Nr * xp.sqrt(u * u + v * v)
        return self.g_psi * ((vp.Y_vdot - vp.X_udot) * u * v + (vp.N_rr * xp.abs(r) + N_r) * r)
