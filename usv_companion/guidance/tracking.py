"""Trajectory-tracking guidance law of Huang et al. (2019), paper eqs (44)-(48), SPEC 6.

The sideslip of eq (47) is the paper's atan2(v, u) wherever u >= u_beta_min, and
beta = atan(v / max(u, u_beta_min)) below (docs/design.md, "Choices where the paper is
silent"): `-beta` in psi_d closes a loop v -> beta -> psi_d -> r -> v whose gain
d(beta)/dv is about 1/u, unbounded as u -> 0, and atan2 flips psi_d by pi when u
crosses zero. The floor bounds the gain by 1/u_beta_min and keeps |beta| < pi/2.

A controller may ask for the compensated sideslip to be low-passed (`SideslipFilter`,
`aitsmc-smooth`): a measured sway velocity with GNSS-class noise makes the raw beta a
heading reference noise of sigma_v / u (0.1 rad at 0.5 m/s).
"""

from __future__ import annotations

from typing import Any, NamedTuple

from usv_companion.config.control import GuidanceParams
from usv_companion.core.signals import IncrementPower
from usv_companion.core.xp import Namespace
from usv_companion.trajectory.base import TrajectoryPoint


class GuidanceOutput(NamedTuple):
    u_d: Any
    psi_d: Any  # wrapped to (-pi, pi]
    x_e: Any  # along-track error (eq 44)
    y_e: Any  # cross-track error (eq 44)
    gamma_p: Any  # desired path angle
    U_d: Any  # desired speed |pdot_d|


def sideslip(u: Any, v: Any, u_beta_min: float, xp: Namespace) -> Any:
    """beta = atan(v / max(u, u_beta_min)): eq (47)'s atan2(v, u) for u >= u_beta_min."""
    return xp.atan(v / xp.maximum(u, u_beta_min))


class SideslipFilter:
    """Noise-adaptive first-order low-pass of the measured sideslip beta_m.

    q is the mean square of beta_m's tick-to-tick increment (`IncrementPower`, time
    constant T_beta): about sigma^2 for white noise of standard deviation sigma, tiny for
    a clean beta_m. The low-pass time constant is

        T = T_beta q / (q + beta_noise^2),   beta dot = (beta_m - beta) / T

    so a clean measurement passes almost unfiltered and a noisy one is low-passed with up
    to T_beta. T_beta = 0 passes beta_m through (the paper's eq 47).
    """

    STATE = ("beta",)

    def __init__(self, T_beta: float, beta_noise: float) -> None:
        self.T_beta = T_beta
        self.noise_sq = beta_noise * beta_noise
        self.power = IncrementPower(T_beta)
        self.beta: Any = None

    def reset(self) -> None:
        self.beta = None
        self.power.reset()

    def step(self, dt: float, beta_m: Any) -> Any:
        q = self.power.step(dt, beta_m)
        if self.beta is None or self.T_beta == 0.0:
            self.beta = beta_m + 0.0
            return self.beta
        T = self.T_beta * q / (q + self.noise_sq)
        self.beta = self.beta + dt / (T + dt) * (beta_m - self.beta)
        return self.beta


class AlongTrackIntegral:
    """Integral of the along-track error x_e (eq 44) as a speed correction dU [m/s].

    Eq (46)'s `-k_U x_e` leaves a steady along-track error b / k_U under a steady speed
    error b: a speed estimate that reads low (measured on ArduPilot's EKF3: -0.018 m/s,
    docs/benchmarks.md) puts the boat 0.14-0.18 m ahead of its reference point. A
    controller may ask (`k_I_x` [1/s^2], `dU_I_max` [m/s], `I_window_m` [m]) for

        x_I dot = x_e  while |x_e| <= I_window_m and |y_e| <= I_window_m,
        dU = k_I_x x_I,  |dU| <= dU_I_max (x_I clamped there: no windup),

    subtracted in eq (46). k_I_x = 0 (the paper's controllers) gives dU = 0.
    """

    STATE = ("x_I",)

    def __init__(self, k_I_x: float, dU_I_max: float, I_window_m: float, xp: Namespace) -> None:
        self.k_I_x = k_I_x
        self.x_I_max = dU_I_max / k_I_x if k_I_x > 0.0 else 0.0
        self.window = I_window_m
        self.xp = xp
        self.x_I: Any = 0.0

    def reset(self) -> None:
        self.x_I = 0.0

    @property
    def dU(self) -> Any:
        return self.k_I_x * self.x_I

    def step(self, dt: float, x_e: Any, y_e: Any) -> Any:
        """Integrate this tick's errors; returns the correction for the next tick."""
        if self.k_I_x == 0.0:
            return self.dU
        xp = self.xp
        near = (xp.abs(x_e) <= self.window) & (xp.abs(y_e) <= self.window)
        x_I = self.x_I + xp.where(near, dt * x_e, 0.0 * x_e)
        self.x_I = xp.clip(x_I, -self.x_I_max, self.x_I_max)
        return self.dU


class TrajectoryGuidance:
    """Stateless map from (p_d(t), pdot_d(t), boat state, sideslip) to (u_d, psi_d)."""

    def __init__(self, params: GuidanceParams, xp: Namespace) -> None:
        self.p = params
        self.xp = xp

    def sideslip(self, u: Any, v: Any) -> Any:
        """The measured sideslip of eq (47), floored (module docstring)."""
        return sideslip(u, v, self.p.u_beta_min, self.xp)

    def step(self, ref: TrajectoryPoint, x: Any, y: Any, v: Any, beta: Any,
             dU: Any = 0.0) -> GuidanceOutput:
        """`dU`: the along-track integral's speed correction (`AlongTrackIntegral`)."""
        xp, p = self.xp, self.p
        gamma_p = xp.atan2(ref.ydot, ref.xdot)
        U_d = xp.sqrt(ref.xdot * ref.xdot + ref.ydot * ref.ydot)
        cg, sg = xp.cos(gamma_p), xp.sin(gamma_p)
        dx, dy = x - ref.x, y - ref.y
        x_e = cg * dx + sg * dy  # eq (44)
        y_e = -sg * dx + cg * dy
        L = p.Delta_L
        U_pseudo = (U_d - p.k_U * x_e - dU) * xp.sqrt(y_e * y_e + L * L) / L  # eq (46)
        u_sq = xp.maximum(U_pseudo * U_pseudo - v * v, 0.0)
        u_d = xp.where(U_pseudo > 0.0, xp.clip(xp.sqrt(u_sq), 0.0, p.u_max), 0.0)  # eqs 45, 48
        psi_d = xp.wrap(gamma_p + xp.atan(-y_e / L) - beta)  # eq (47)
        return GuidanceOutput(u_d, psi_d, x_e, y_e, gamma_p, U_d)
