"""One control tick: reference -> guidance -> controller -> allocation (SPEC 5, 6).

The onboard service, the headless scenarios and the campaigns all call this class;
it does no I/O. Components are floats (one vehicle) or (N,) arrays (a batch).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, NamedTuple

from usv_companion.config.control import ControlConfig
from usv_companion.config.vehicle import VehicleParams
from usv_companion.control.allocation import Allocator
from usv_companion.control.registry import make_controller
from usv_companion.control.types import Measurement, Reference
from usv_companion.core.xp import Namespace
from usv_companion.guidance.differentiator import AngleUnwrapper, LinearDifferentiator
from usv_companion.guidance.tracking import (
    AlongTrackIntegral,
    SideslipFilter,
    TrajectoryGuidance,
)
from usv_companion.trajectory.base import TrajectoryPoint

UNFILTERED_SIDESLIP = 0.0  # T_beta of the guidance for the paper's controllers


class BoatState(NamedTuple):
    """Measured pose (local NED) and body velocities (FRD)."""

    x: Any
    y: Any
    psi: Any
    u: Any
    v: Any
    r: Any


class TickOutput(NamedTuple):
    u_d: Any
    psi_d: Any
    e_u: Any
    e_psi: Any
    s_u: Any
    s_psi: Any
    K1_u: Any
    K1_psi: Any
    tau_u: Any
    tau_r: Any
    T_port: Any
    T_stbd: Any
    saturated: Any
    x_e: Any
    y_e: Any


class ControlPipeline:
    """Guidance, controller and allocation with their state; `reset()` at engagement."""

    def __init__(self, cfg: ControlConfig, vp: VehicleParams, xp: Namespace) -> None:
        self.cfg = cfg
        self.vp = vp
        self.xp = xp
        self.controller = make_controller(cfg.controller, vp, xp)
        self.allocator = Allocator(vp, xp)
        # a controller with its own `k_U` (aitsmc-gentle) flies eq (46) with it
        k_U = getattr(self.controller, "k_U", cfg.guidance.k_U)
        self.guidance = TrajectoryGuidance(replace(cfg.guidance, k_U=k_U), xp)
        # The paper's controllers compensate the measured sideslip (eq 47); a controller
        # with `T_beta`, `beta_noise` attributes (aitsmc-smooth) gets it low-passed.
        self.sideslip = SideslipFilter(getattr(self.controller, "T_beta", UNFILTERED_SIDESLIP),
                                       getattr(self.controller, "beta_noise", 1.0))
        # A controller with `k_I_x`, `dU_I_max`, `I_window_m` (aitsmc-gentle) gets the
        # along-track integral; the paper's controllers fly eq (46) as printed.
        c = self.controller
        self.along = AlongTrackIntegral(getattr(c, "k_I_x", 0.0), getattr(c, "dU_I_max", 0.0),
                                        getattr(c, "I_window_m", 0.0), xp)
        self.unwrap = AngleUnwrapper(xp)
        self.d_psi = LinearDifferentiator(cfg.reference_filter, xp)
        self.d_u = LinearDifferentiator(cfg.reference_filter, xp)

    def reset(self) -> None:
        """Re-initialise every state so the next tick starts with s = 0 (SPEC 5.1)."""
        self.controller.reset()
        self.sideslip.reset()
        self.along.reset()
        self.unwrap.reset()
        self.d_psi.reset()
        self.d_u.reset()

    def state_holders(self) -> tuple[Any, ...]:
        """The objects whose `STATE` attributes carry this pipeline from tick to tick."""
        along = (self.along,) if self.along.k_I_x > 0.0 else ()  # off: no state
        return (self.controller, self.sideslip, self.sideslip.power, *along, self.unwrap,
                self.d_psi, self.d_u)

    def adopt_state(self, other: ControlPipeline) -> None:
        """Continue from `other`'s filter and (same controller type) controller state.

        Used when parameters change mid-run; the caller blends the two outputs."""
        self.unwrap.value = other.unwrap.value
        for mine, theirs in ((self.sideslip, other.sideslip),
                             (self.sideslip.power, other.sideslip.power),
                             (self.along, other.along)):
            for k in mine.STATE:
                setattr(mine, k, getattr(theirs, k))
        for mine, theirs in ((self.d_psi, other.d_psi), (self.d_u, other.d_u)):
            mine.z1, mine.z2 = theirs.z1, theirs.z2
        if type(self.controller) is type(other.controller):
            for k in getattr(other.controller, "STATE", ()):
                setattr(self.controller, k, getattr(other.controller, k))

    def _finish(self, dt: float, ref: Reference, s: BoatState, x_e: Any, y_e: Any) -> TickOutput:
        c = self.controller.step(dt, ref, Measurement(s.u, s.v, s.r, s.psi))
        th = self.allocator.allocate(c.tau_u, c.tau_r)
        return TickOutput(
            ref.u_d, ref.psi_d, c.e_u, c.e_psi, c.s_u, c.s_psi, c.K1_u, c.K1_psi,
            c.tau_u, c.tau_r, th.T_port, th.T_stbd, th.saturated, x_e, y_e,
        )

    def step_reference(self, dt: float, ref: Reference, s: BoatState) -> TickOutput:
        """A tick with speed/heading references given directly (paper 5.1)."""
        zero = 0.0 * s.x
        return self._finish(dt, ref, s, zero, zero)

    def step_trajectory(self, dt: float, p: TrajectoryPoint, s: BoatState) -> TickOutput:
        """A tick tracking p_d(t) through the guidance law, derivatives filtered."""
        beta = self.sideslip.step(dt, self.guidance.sideslip(s.u, s.v))
        g = self.guidance.step(p, s.x, s.y, s.v, beta, self.along.dU)
        self.along.step(dt, g.x_e, g.y_e)
        psi_cont = self.unwrap.step(g.psi_d)
        r_d, rdot_d = self.d_psi.step(dt, psi_cont)
        udot_d, _ = self.d_u.step(dt, g.u_d)
        ref = Reference(g.u_d, udot_d, g.psi_d, r_d, rdot_d)
        return self._finish(dt, ref, s, g.x_e, g.y_e)

    def forces(self, out: TickOutput) -> tuple[Any, Any]:
        """tau actually applied after saturation (eq 6)."""
        return self.allocator.forces(out.T_port, out.T_stbd)
