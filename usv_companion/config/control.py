"""Controller, guidance and reference-filter settings (`config/control.yaml`)."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

from usv_companion.config.loader import (
    ConfigError,
    config_dir,
    load_section,
    load_yaml,
    require_nonnegative,
    require_odd_exponents,
    require_positive,
)

ControllerName = Literal["aitsmc", "asmc", "pid", "aitsmc-smooth", "aitsmc-gentle"]
CONTROLLER_NAMES: tuple[str, ...] = ("aitsmc", "asmc", "pid", "aitsmc-smooth", "aitsmc-gentle")
"""In CTL_TYPE order (the MAVLink parameter is the index): append, never reorder."""


@dataclass(frozen=True)
class AdaptiveGains:
    """Adaptive law (34) and auxiliary control (33): k_theta, mu, K_min, K_max, K2."""

    k_theta: float
    mu: float
    K_min: float
    K_max: float
    K2: float

    def validate(self) -> None:
        for k in ("k_theta", "mu", "K_min", "K2"):
            require_positive(k, getattr(self, k))
        if self.K_max < self.K_min:
            raise ConfigError("K_max", f"must be >= K_min ({self.K_min}), got {self.K_max}")


@dataclass(frozen=True)
class SurgeGains(AdaptiveGains):
    """AITSMC surge surface, eqs (29)-(30): alpha_u, q_u, p_u."""

    alpha: float
    q: int
    p: int

    def validate(self) -> None:
        super().validate()
        require_positive("alpha", self.alpha)
        require_odd_exponents("", self.q, self.p)


@dataclass(frozen=True)
class HeadingGains(SurgeGains):
    """AITSMC heading surface, eqs (39)-(40): adds beta_psi."""

    beta: float

    def validate(self) -> None:
        super().validate()
        require_positive("beta", self.beta)


@dataclass(frozen=True)
class AitsmcGains:
    surge: SurgeGains
    heading: HeadingGains


@dataclass(frozen=True)
class SmoothSurgeGains(SurgeGains):
    """`aitsmc-smooth` surge: AITSMC's gains plus the boundary layers phi (on s), eps (on e).

    In this controller mu is the width of the gain law's smooth dead zone (K1 decays
    while |s| < mu, grows while |s| > mu; `usv_companion.control.smooth`)."""

    phi: float
    eps: float
    sigma_0: float  # surface noise [its unit] below which the layers do not widen

    def validate(self) -> None:
        super().validate()
        require_positive("phi", self.phi)
        require_positive("eps", self.eps)
        require_nonnegative("sigma_0", self.sigma_0)


@dataclass(frozen=True)
class SmoothHeadingGains(SmoothSurgeGains):
    """`aitsmc-smooth` heading: adds beta_psi (eq 39)."""

    beta: float

    def validate(self) -> None:
        super().validate()
        require_positive("beta", self.beta)


@dataclass(frozen=True)
class SmoothAitsmcGains:
    """`aitsmc-smooth`: surfaces and boundary layers; the time constants [s] (0: off) of
    the low-passes on the guidance's sideslip (T_beta), on the tracking errors (T_e) and
    on the commanded forces (T_f)."""

    surge: SmoothSurgeGains
    heading: SmoothHeadingGains
    T_beta: float
    beta_noise: float  # sideslip increment [rad] at which the filter is half way to T_beta
    T_e: float
    T_f: float
    noise_gain: float  # boundary layers widen to c x the surface's measured noise
    T_noise: float  # averaging time of that noise estimate [s]
    noise_diff: int  # it squares the surface's 1st or 2nd tick-to-tick difference

    def validate(self) -> None:
        require_nonnegative("noise_gain", self.noise_gain)
        require_positive("T_noise", self.T_noise)
        if self.noise_diff not in (1, 2):
            raise ConfigError("noise_diff", "must be 1 or 2")
        for k in ("T_beta", "T_e", "T_f"):
            require_nonnegative(k, getattr(self, k))
        require_positive("beta_noise", self.beta_noise)


@dataclass(frozen=True)
class GentleAitsmcGains(SmoothAitsmcGains):
    """`aitsmc-gentle`: `aitsmc-smooth`'s settings plus the largest change of each
    thruster's commanded thrust per second (thrust_rate [N/s], 0: none) and the
    guidance's along-track integral (k_I_x = 0: none)."""

    thrust_rate: float
    k_U: float  # its own along-track gain of eq (46) [1/s] (the guidance section's: the paper's)
    k_I_x: float  # along-track integral gain [1/s^2] (guidance.tracking.AlongTrackIntegral)
    dU_I_max: float  # bound on its speed correction [m/s]
    I_window_m: float  # it integrates while |x_e| and |y_e| are within this [m]

    def validate(self) -> None:
        super().validate()
        require_positive("k_U", self.k_U)
        for k in ("thrust_rate", "k_I_x", "dU_I_max", "I_window_m"):
            require_nonnegative(k, getattr(self, k))


@dataclass(frozen=True)
class AsmcGains:
    """ASMC baseline surfaces (SPEC 5.2); adaptive terms are shared with AITSMC."""

    lambda_u: float
    lambda_psi: float

    def validate(self) -> None:
        require_positive("lambda_u", self.lambda_u)
        require_positive("lambda_psi", self.lambda_psi)


@dataclass(frozen=True)
class PidGains:
    """PID heading autopilot and surge PI baseline (`usv_companion.control.pid`).

    Flat on purpose: each number is also a MAVLink parameter `PID_<FIELD>`.
    """

    kp_u: float  # surge proportional gain [N / (m/s)]
    ki_u: float  # surge integral gain [N / m]
    kp_psi: float  # heading proportional gain [N m / rad]
    ki_psi: float  # heading integral gain [N m / (rad s)]
    kd_psi: float  # yaw-rate (derivative-on-measurement) gain [N m s / rad]
    t_aw: float  # back-calculation anti-windup tracking time constant [s]
    ff_u: bool  # surge feed-forward of the nominal model at u_d (drag, udot_d)
    ff_psi: bool  # heading feed-forward of the nominal f_psi at r_d and rdot_d

    def validate(self) -> None:
        for k in ("kp_u", "kp_psi", "kd_psi", "t_aw"):
            require_positive(k, getattr(self, k))
        for k in ("ki_u", "ki_psi"):
            require_nonnegative(k, getattr(self, k))


@dataclass(frozen=True)
class ControllerSettings:
    type: ControllerName
    aitsmc: AitsmcGains
    asmc: AsmcGains
    pid: PidGains
    aitsmc_smooth: SmoothAitsmcGains
    aitsmc_gentle: GentleAitsmcGains


@dataclass(frozen=True)
class GuidanceParams:
    """Trajectory-tracking guidance, eqs (44)-(48)."""

    k_U: float
    Delta_L: float
    u_max: float
    u_beta_min: float  # surge floor inside the sideslip atan (loop gain <= 1/u_beta_min)

    def validate(self) -> None:
        for k in ("k_U", "Delta_L", "u_max", "u_beta_min"):
            require_positive(k, getattr(self, k))


@dataclass(frozen=True)
class ReferenceFilterParams:
    """Second-order linear differentiator for reference derivatives (SPEC 5.1)."""

    omega_n: float
    zeta: float

    def validate(self) -> None:
        require_positive("omega_n", self.omega_n)
        require_positive("zeta", self.zeta)


@dataclass(frozen=True)
class ControlConfig:
    controller: ControllerSettings
    guidance: GuidanceParams
    reference_filter: ReferenceFilterParams

    def with_controller(self, name: str) -> ControlConfig:
        if name not in CONTROLLER_NAMES:
            known = ", ".join(CONTROLLER_NAMES)
            raise ConfigError("controller.type", f"unknown controller {name!r} (known: {known})")
        return replace(self, controller=replace(self.controller, type=name))  # type: ignore[arg-type]


def control_from_mapping(data: dict, source: str) -> ControlConfig:
    """Build ControlConfig from the top-level mapping of a control YAML file."""
    return ControlConfig(
        controller=load_section(ControllerSettings, data, "controller", source),
        guidance=load_section(GuidanceParams, data, "guidance", source),
        reference_filter=load_section(ReferenceFilterParams, data, "reference_filter", source),
    )


def load_control(path: str | Path | None = None) -> ControlConfig:
    p = Path(path) if path is not None else config_dir() / "control.yaml"
    return control_from_mapping(load_yaml(p), str(p))
