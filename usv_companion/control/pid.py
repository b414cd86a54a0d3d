"""PID baseline: a heading autopilot and a surge PI, with the same interface as AITSMC/ASMC.

The classical autopilot every sliding-mode paper should beat (Fossen, *Handbook of
Marine Craft Hydrodynamics and Motion Control*, 2nd ed. 2021, sec. 16.3, "PID heading
autopilot"), with the notation of SPEC 5.1 (e_u = u_d - u, e_psi = wrap(psi_d - psi)):

    heading: tau_r = tau_ff,r + Kp_psi e_psi + Kd_psi (r_d - r) + I_psi
    surge:   tau_u = tau_ff,u + Kp_u e_u + I_u

The derivative acts on the measured yaw rate r (against the reference rate r_d), never
on a differenced wrapped angle, so a step in psi_d gives no derivative kick. The
feed-forwards use the nominal model of eqs (27)-(28), (37)-(38) evaluated on the
*reference*, not the measurement (so they are feed-forward, not feedback
linearisation), and each can be switched off in `config/control.yaml`:

    tau_ff,u   = (udot_d - f_u(u_d, v, r)) / g_u          (nominal drag at u_d, eq 27)
    tau_ff,r   = (rdot_d - f_psi(u, v, r_d)) / g_psi      (nominal yaw model at r_d, eq 37)

Integrators hold the integral *terms* (newtons, newton-metres) and use back-calculation
anti-windup (Astrom & Hagglund) against the thrust limits: with tau_a the force the
allocation of SPEC 5.3 can actually deliver (nominal B and thrust limits),

    I_dot = Ki e + (tau_a - tau) / t_aw.

Everything is written against the `xp` namespace: floats for one vehicle, (N,) arrays
for a batch. The controller never reads the simulator's truth model.
"""

from __future__ import annotations

from typing import Any

from usv_companion.config.control import PidGains
from usv_companion.config.vehicle import VehicleParams
from usv_companion.control.allocation import Allocator
from usv_companion.control.nominal import NominalModel
from usv_companion.control.types import ControlOutput, Measurement, Reference
from usv_companion.core.xp import Namespace


class Pid:
    """Surge PI and PID heading autopilot with nominal feed-forward and anti-windup.

    State: the integral terms I_u [N], I_psi [N m]; both restart at 0 when the
    controller engages (`reset()`). In `ControlOutput` the PID reports its integral
    terms in the `s_u`, `s_psi` slots (it has no sliding surface) and K1 = 0.
    """

    name = "pid"
    STATE = ("I_u", "I_psi", "engaged")

    def __init__(self, gains: PidGains, vp: VehicleParams, xp: Namespace) -> None:
        self.g = gains
        self.model = NominalModel(vp, xp)
        self.allocator = Allocator(vp, xp)
        self.xp = xp
        self.inv_t_aw = 1.0 / gains.t_aw
        self.I_u: Any = 0.0
        self.I_psi: Any = 0.0
        self.engaged = False

    def reset(self) -> None:
        """Zero the integral terms; the next `step` starts from them (SPEC 5.1 engagement)."""
        self.I_u = 0.0
        self.I_psi = 0.0
        self.engaged = False

    def step(self, dt: float, ref: Reference, meas: Measurement) -> ControlOutput:
        xp, g, model = self.xp, self.g, self.model
        u, v, r, psi = meas
        e_u = ref.u_d - u
        e_psi = xp.wrap(ref.psi_d - psi)
        if not self.engaged:
            self.I_u = 0.0 * e_u
            self.I_psi = 0.0 * e_psi
            self.engaged = True
        tau_u = g.kp_u * e_u + self.I_u
        if g.ff_u:
            tau_u = tau_u + (ref.udot_d - model.f_u(ref.u_d, v, r)) / model.g_u
        tau_r = g.kp_psi * e_psi + g.kd_psi * (ref.r_d - r) + self.I_psi
        if g.ff_psi:
            tau_r = tau_r + (ref.rdot_d - model.f_psi(u, v, ref.r_d)) / model.g_psi
        zero = 0.0 * e_u
        out = ControlOutput(tau_u, tau_r, e_u, e_psi, self.I_u, self.I_psi, zero, zero)
        # Back-calculation anti-windup against what the thrusters can deliver (SPEC 5.3).
        th = self.allocator.allocate(tau_u, tau_r)
        tau_u_a, tau_r_a = self.allocator.forces(th.T_port, th.T_stbd)
        if g.ki_u > 0.0:
            self.I_u = self.I_u + dt * (g.ki_u * e_u + (tau_u_a - tau_u) * self.inv_t_aw)
        if g.ki_psi > 0.0:
            self.I_psi = self.I_psi + dt * (g.ki_psi * e_psi + (tau_r_a - tau_r) * self.inv_t_aw)
        return out
