"""Adaptive sliding mode control, the baseline the paper compares against (SPEC 5.2).

sigma_u = e_u + lambda_u int(e_u), sigma_psi = edot_psi + lambda_psi e_psi, with the
same u_a (33) and adaptive law (34) and the AITSMC's k_theta, mu, K_min, K_max, K2.
"""

from __future__ import annotations

from typing import Any

from usv_companion.config.control import AitsmcGains, AsmcGains
from usv_companion.config.vehicle import VehicleParams
from usv_companion.control.adaptive import advance_gain, auxiliary_control
from usv_companion.control.nominal import NominalModel
from usv_companion.control.types import ControlOutput, Measurement, Reference
from usv_companion.core.xp import Namespace


class Asmc:
    """ASMC surge and heading controller; the integral of e_u restarts at 0 on reset."""

    name = "asmc"
    STATE = ("int_e_u", "K1_u", "K1_psi", "engaged")

    def __init__(
        self, gains: AsmcGains, adaptive: AitsmcGains, vp: VehicleParams, xp: Namespace
    ) -> None:
        self.lam_u, self.lam_psi = gains.lambda_u, gains.lambda_psi
        self.gu, self.gp = adaptive.surge, adaptive.heading
        self.model = NominalModel(vp, xp)
        self.xp = xp
        self.int_e_u: Any = 0.0
        self.K1_u: Any = self.gu.K_min
        self.K1_psi: Any = self.gp.K_min
        self.engaged = False

    def reset(self) -> None:
        self.engaged = False

    def step(self, dt: float, ref: Reference, meas: Measurement) -> ControlOutput:
        xp, model = self.xp, self.model
        u, v, r, psi = meas
        e_u = ref.u_d - u
        e_psi = xp.wrap(ref.psi_d - psi)
        edot_psi = ref.r_d - r
        if not self.engaged:
            self.int_e_u = 0.0 * e_u
            self.K1_u = self.gu.K_min + 0.0 * e_u
            self.K1_psi = self.gp.K_min + 0.0 * e_psi
            self.engaged = True
        s_u = e_u + self.lam_u * self.int_e_u
        s_psi = edot_psi + self.lam_psi * e_psi
        ua_u = auxiliary_control(self.K1_u, self.gu.K2, s_u, xp)
        ua_psi = auxiliary_control(self.K1_psi, self.gp.K2, s_psi, xp)
        tau_u = (ref.udot_d + self.lam_u * e_u - model.f_u(u, v, r) - ua_u) / model.g_u
        tau_r = (ref.rdot_d + self.lam_psi * edot_psi - model.f_psi(u, v, r) - ua_psi) / model.g_psi
        out = ControlOutput(tau_u, tau_r, e_u, e_psi, s_u, s_psi, self.K1_u, self.K1_psi)
        self.int_e_u = self.int_e_u + dt * e_u
        self.K1_u = advance_gain(self.K1_u, s_u, self.gu, dt, xp)
        self.K1_psi = advance_gain(self.K1_psi, s_psi, self.gp, dt, xp)
        return out
