"""The clock of a path taken on part-way: the reference starts at the boat's own speed
along the path, waits while the boat heads away from it, and reaches the path's speed over
a ramp (issue 16; docs/design.md "Taking a path on part-way").

A path p(tau) is planned on path time tau; flown from its start, tau = t - t_start. A
session that takes a boat on mid-path (a restart resumed, an edited mission joined) may
find it far from the path's speed and heading: after seconds without thrust it has
slowed and weathervaned. Set off on the plain clock, the reference runs away from it at
the path's speed, the along-track error (eq 44) grows, and eq (46) asks for more speed
still (u_max = 1 m/s 1.7 m off a 0.5 m/s path), which drives the boat along its wrong
heading while the heading controller, sharing saturated thrusters, turns it. Here the
reference moves at a fraction w of the path's speed, dtau/dt = w, while a ramp sigma
goes from sigma_0 to 1:

    sigma_0 = (the boat's velocity along the path) / (the path's speed), in [0, 1]
    g = max(cos e_psi, 0)                  (e_psi: the last control tick's heading error)
    dsigma/dt = g (1 - sigma_0) / ramp_s,  w = max(g sigma, MIN_FRACTION)
    p_d = p(tau),  pdot_d = w p'(tau),  pddot_d = w^2 p''(tau) + g sigma_dot p'(tau)

A boat pointing more than 90 deg away from its desired heading (g = 0) turns with the
reference nearly still (a twin-thruster boat turns in place, and eq 46 asks almost no
speed of it); as it comes round the reference and the ramp go on, the desired speed
(eqs 45-46) growing with them: the speed reduction by the cosine of the heading error of
LOS practice, for the join only. The guidance (eqs 44-48) reads p_d and pdot_d; pddot_d
leaves out the change of g. At sigma = 1 the plain clock runs on, tau behind the plan by
what the ramp took: the path is not shortened. sigma_0 = 1 or ramp_s = 0 is the plain
clock.
"""

from __future__ import annotations

import math

from usv_companion.trajectory.base import Trajectory, TrajectoryPoint

MIN_FRACTION = 0.01
"""Lowest speed fraction w of the reference: it always moves, so its velocity keeps the
path's direction (gamma_p of eq 44 is atan2 of it)."""


def along_path_fraction(p: TrajectoryPoint, psi: float, u: float, v: float) -> float:
    """sigma_0: the boat's velocity (body u, v at yaw psi, eq 2) along the path's direction
    at `p`, over the path's speed there, clipped to [0, 1]."""
    U = math.hypot(p.xdot, p.ydot)
    if U <= 0.0:
        return 1.0
    c, s = math.cos(psi), math.sin(psi)
    vn, ve = c * u - s * v, s * u + c * v
    return min(max((vn * p.xdot + ve * p.ydot) / (U * U), 0.0), 1.0)


class PathClock:
    """Path time tau on the autopilot's clock: tau_start at t_start, then the ramp of the
    module docstring (sigma from sigma_0 to 1 over ramp_s, paced by the boat's heading)."""

    def __init__(self, t_start: float, tau_start: float, sigma_0: float = 1.0,
                 ramp_s: float = 0.0) -> None:
        self.t = t_start
        self.tau = tau_start
        self.sigma = 1.0 if ramp_s <= 0.0 else min(max(sigma_0, 0.0), 1.0)
        self.rate = 0.0 if self.sigma >= 1.0 else (1.0 - self.sigma) / ramp_s
        self.w = self.sigma  # the reference's speed over the path's
        self.w_dot = 0.0

    def step(self, t: float, cos_e_psi: float) -> float:
        """Advance to time t, the ramp paced by `cos_e_psi` (of the boat's heading error:
        a boat pointing away from its reference turns first). Path time at t."""
        dt = max(t - self.t, 0.0)
        self.t = max(t, self.t)
        if self.sigma >= 1.0:
            self.w, self.w_dot = 1.0, 0.0
            self.tau += dt
            return self.tau
        g = max(cos_e_psi, 0.0)
        sigma_dot = g * self.rate
        self.w_dot = g * sigma_dot
        self.sigma = min(self.sigma + sigma_dot * dt, 1.0)
        self.w = max(g * self.sigma, MIN_FRACTION)
        self.tau += self.w * dt
        return self.tau

    def point(self, traj: Trajectory, tau: float) -> TrajectoryPoint:
        """p_d at path time tau with its derivatives on the autopilot's clock."""
        p = traj.sample(tau)
        w, w_dot = self.w, self.w_dot
        if w == 1.0 and w_dot == 0.0:
            return p
        w2 = w * w
        return TrajectoryPoint(
            p.x, p.y, w * p.xdot, w * p.ydot,
            w2 * p.xddot + w_dot * p.xdot, w2 * p.yddot + w_dot * p.ydot)
