"""AITSMC made smooth and noise-aware (`aitsmc-smooth`; docs/design.md, "A smooth AITSMC").

The surfaces are the paper's (eqs 29, 39) and so is the structure of the laws (32, 42):
`SmoothAitsmc` is `Aitsmc` with its non-smooth pieces replaced. With sat(x) = clip(x,
-1, 1), eps > 0 a boundary layer on each tracking error e, and for each surface s its
measured noise power q_s (mean square of the tick-to-tick increment, `increment_power`,
or of the second difference over 3, `curvature_power`: `noise_diff` 1 or 2;
averaged over T_noise) widening the layers phi and mu by the noise gain c, where it is
above the loop's noise floor sigma_0:

    phi_s = sqrt(phi^2 + c^2 w),   mu_s = sqrt(mu^2 + c^2 w),   w = max(q_s - sigma_0^2, 0)
    e_I dot = e (e^2 + eps^2)^((q/p - 1) / 2)          smooth sign(e)|e|^(q/p)  (30, 40)
    u_a     = -K1 s (s^2 + phi_s^2)^(-1/4) - K2 s        smooth |s|^(1/2) sign(s)  (33, 43)
    K1 dot  = k_theta sat(|s| / mu_s - 1),  K_min <= K1 <= K_max            (34, smoothed)

then optional first-order low-passes of the errors (T_e) and the commanded forces (T_f),
and the guidance's sideslip beta low-passed by the pipeline (`SideslipFilter`, T_beta,
beta_noise). Away from the layers the laws are the paper's; inside them the slopes are
finite (phi_s^(-1/2), eps^(q/p - 1)), so sampled noisy state does not meet the infinite
gain of |s|^(1/2) and |e|^(3/5) at zero, and K1 settles where |s| is about mu_s instead
of ratcheting to K_max whenever noise keeps |s| above the paper's mu = 0.01.
"""

from __future__ import annotations

from typing import Any

from usv_companion.config.control import GentleAitsmcGains, SmoothAitsmcGains, SmoothSurgeGains
from usv_companion.config.vehicle import VehicleParams
from usv_companion.control.aitsmc import Aitsmc
from usv_companion.control.allocation import Allocator
from usv_companion.core.signals import curvature_power, increment_power
from usv_companion.core.xp import Namespace


def smooth_power(x: Any, a: float, eps: float, xp: Namespace) -> Any:
    """x (x^2 + eps^2)^((a - 1)/2): sign(x)|x|^a for |x| >> eps, slope eps^(a-1) at 0."""
    return x * (x * x + eps * eps) ** (0.5 * (a - 1.0))


def smooth_gain_rate(s: Any, mu: Any, k_theta: float, xp: Namespace) -> Any:
    """K1 dot = k_theta sat(|s|/mu - 1): grows outside 2 mu, decays inside mu."""
    return k_theta * xp.clip(xp.abs(s) / mu - 1.0, -1.0, 1.0)


class SmoothAitsmc(Aitsmc):
    """`aitsmc-smooth`: the paper's surfaces with smooth laws and a force filter.

    State: AITSMC's plus the filtered forces tau_u_f, tau_r_f. After `reset()` the next
    `step` sets e_I so that s(0) = 0, K1 = K_min and the filter to the first unfiltered
    command (so engaging gives no filter transient).
    """

    name = "aitsmc-smooth"
    STATE = (*Aitsmc.STATE, "e_u_f", "e_psi_f", "edot_psi_f", "tau_u_f", "tau_r_f",
             "q_u", "q_psi", "s_u_last", "s_psi_last", "s_u_last2", "s_psi_last2")

    def __init__(self, gains: SmoothAitsmcGains, vp: VehicleParams, xp: Namespace) -> None:
        super().__init__(gains, vp, xp)
        self.T_beta, self.beta_noise = gains.T_beta, gains.beta_noise  # for the pipeline
        self.T_e, self.T_f = gains.T_e, gains.T_f
        self.c_noise, self.T_noise = gains.noise_gain, gains.T_noise
        self.noise_diff = gains.noise_diff
        for k in self.STATE[len(Aitsmc.STATE):]:  # filter and noise states, set on engaging
            setattr(self, k, 0.0)
        self.layer: dict[int, tuple[Any, Any]] = {}
        self.allocator = Allocator(vp, xp)  # the nominal thrust limits (SPEC 5.3)
        self.saturated: Any = False

    def _eI_rate(self, e: Any, a: float, g: SmoothSurgeGains) -> Any:  # type: ignore[override]
        return smooth_power(e, a, g.eps, self.xp)

    def _observe(self, dt: float, s_u: Any, s_psi: Any, first: bool) -> None:
        """Noise power q of each surface (mean square of its 1st or 2nd tick difference,
        `noise_diff`) -> layer widths."""
        if first:
            self.q_u, self.q_psi = 0.0 * s_u, 0.0 * s_psi
            self.s_u_last2, self.s_psi_last2 = s_u + 0.0, s_psi + 0.0
        else:
            self.q_u = self._noise(self.q_u, self.s_u_last2, self.s_u_last, s_u, dt)
            self.q_psi = self._noise(self.q_psi, self.s_psi_last2, self.s_psi_last, s_psi, dt)
            self.s_u_last2, self.s_psi_last2 = self.s_u_last, self.s_psi_last
        self.s_u_last, self.s_psi_last = s_u, s_psi
        self.layer = {id(g): self._widths(g, q) for g, q in ((self.gu, self.q_u),
                                                             (self.gp, self.q_psi))}

    def _noise(self, q: Any, last2: Any, last: Any, s: Any, dt: float) -> Any:
        """One step of a surface's noise power; the second difference (noise_diff 2) is
        blind to the surface's own smooth motion (a disturbance it rejects)."""
        if self.noise_diff == 1:
            return increment_power(q, last, s, dt, self.T_noise)
        return curvature_power(q, last2, last, s, dt, self.T_noise)

    def _widths(self, g: SmoothSurgeGains, q: Any) -> tuple[Any, Any]:
        """(phi_s, mu_s) of one loop this tick: widened by the noise above its floor."""
        xp = self.xp
        w2 = self.c_noise * self.c_noise * xp.maximum(q - g.sigma_0 * g.sigma_0, 0.0)
        return xp.sqrt(g.phi ** 2 + w2), xp.sqrt(g.mu ** 2 + w2)

    def _aux(self, K1: Any, s: Any, g: SmoothSurgeGains) -> Any:  # type: ignore[override]
        phi = self.layer[id(g)][0]
        return -K1 * smooth_power(s, 0.5, phi, self.xp) - g.K2 * s

    def _advance_gain(self, K1: Any, s: Any, g: SmoothSurgeGains,  # type: ignore[override]
                      dt: float) -> Any:
        """Forward-Euler step of the smoothed eq (34), projected onto [K_min, K_max]."""
        xp = self.xp
        mu = self.layer[id(g)][1]
        # Actuator-aware: while a thruster is clamped the gain only decays.
        K1dot = xp.where(self.saturated, -g.k_theta, smooth_gain_rate(s, mu, g.k_theta, xp))
        return xp.clip(K1 + dt * K1dot, g.K_min, g.K_max)

    def _errors(self, dt: float, e_u: Any, e_psi: Any, edot_psi: Any, first: bool
                ) -> tuple[Any, Any, Any]:
        """First-order low-pass T_e of the errors (e_psi arrives continuous, see Aitsmc)."""
        if first:
            self.e_u_f, self.e_psi_f, self.edot_psi_f = e_u + 0.0, e_psi + 0.0, edot_psi + 0.0
        elif self.T_e > 0.0:
            a = dt / (self.T_e + dt)
            self.e_u_f = self.e_u_f + a * (e_u - self.e_u_f)
            self.e_psi_f = self.e_psi_f + a * (e_psi - self.e_psi_f)
            self.edot_psi_f = self.edot_psi_f + a * (edot_psi - self.edot_psi_f)
        else:
            self.e_u_f, self.e_psi_f, self.edot_psi_f = e_u, e_psi, edot_psi
        return self.e_u_f, self.e_psi_f, self.edot_psi_f

    def _output(self, dt: float, tau_u: Any, tau_r: Any, first: bool) -> tuple[Any, Any]:
        if first:
            self.tau_u_f, self.tau_r_f = tau_u + 0.0, tau_r + 0.0
        if self.T_f > 0.0:
            a = dt / (self.T_f + dt)  # backward-Euler step of the low-pass
            tau_u = self.tau_u_f + a * (tau_u - self.tau_u_f)
            tau_r = self.tau_r_f + a * (tau_r - self.tau_r_f)
        self.tau_u_f, self.tau_r_f = tau_u, tau_r
        self.saturated = self.allocator.allocate(tau_u, tau_r).saturated
        return tau_u, tau_r


class GentleAitsmc(SmoothAitsmc):
    """`aitsmc-gentle` (docs/design.md, "A gentle AITSMC"): `aitsmc-smooth` with its own
    gains (narrow layers that the measured surface activity widens strongly) and an
    optional thrust-rate limit R = thrust_rate [N/s] on each allocated thrust:

        T_i = clip(T_i,alloc, T_i,last - R dt, T_i,last + R dt)      (SPEC 5.3, then R)

    from zero thrust on engaging (the thrusters are neutral before); a rate-limited tick
    counts as clamped for the actuator-aware gain law (K1 only decays), and the low-pass
    state follows the limited forces, so nothing winds up behind the limit.
    """

    name = "aitsmc-gentle"
    STATE = (*SmoothAitsmc.STATE, "T_port_last", "T_stbd_last")

    def __init__(self, gains: GentleAitsmcGains, vp: VehicleParams, xp: Namespace) -> None:
        super().__init__(gains, vp, xp)
        self.thrust_rate = gains.thrust_rate
        # for the pipeline's guidance: its along-track gain and integral
        self.k_U = gains.k_U
        self.k_I_x, self.dU_I_max, self.I_window_m = gains.k_I_x, gains.dU_I_max, gains.I_window_m
        self.T_port_last: Any = 0.0
        self.T_stbd_last: Any = 0.0

    def _output(self, dt: float, tau_u: Any, tau_r: Any, first: bool) -> tuple[Any, Any]:
        tau_u, tau_r = super()._output(dt, tau_u, tau_r, first)
        if self.thrust_rate == 0.0:
            return tau_u, tau_r
        xp = self.xp
        a = self.allocator.allocate(tau_u, tau_r)
        if first:
            self.T_port_last, self.T_stbd_last = 0.0 * a.T_port, 0.0 * a.T_stbd
        step = self.thrust_rate * dt
        T_p = xp.clip(a.T_port, self.T_port_last - step, self.T_port_last + step)
        T_s = xp.clip(a.T_stbd, self.T_stbd_last - step, self.T_stbd_last + step)
        limited = (T_p != a.T_port) | (T_s != a.T_stbd)
        self.saturated = self.saturated | limited
        self.T_port_last, self.T_stbd_last = T_p, T_s
        # the law's forces where the limit does not bind (the allocation sees its clamps)
        lim_u, lim_r = self.allocator.forces(T_p, T_s)
        tau_u, tau_r = xp.where(limited, lim_u, tau_u), xp.where(limited, lim_r, tau_r)
        self.tau_u_f, self.tau_r_f = tau_u, tau_r
        return tau_u, tau_r
