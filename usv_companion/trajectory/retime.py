"""The clock of a path taken on part-way: the reference starts at the boat's own speed
along the path, waits for the boat to head along it, and reaches the path's speed over a
ramp (issue 16; docs/design.md "Taking a path on part-way").

A path p(tau) is planned on path time tau; flown from its start, tau = t - t_start. A
session that takes a boat on mid-path (a restart resumed, an edited mission joined) may
find it far from the path's speed and heading: after seconds without thrust it has
slowed and weathervaned. Set off on the plain clock, the reference runs away from it at
the path's speed, the along-track error (eq 44) grows, and eq (46) asks for more speed
still (u_max = 1 m/s 1.7 m off a 0.5 m/s path), which drives the boat along its wrong
heading while the heading controller, sharing saturated thrusters, turns it. Here the
reference moves at a fraction sigma of the path's speed, dtau/dt = sigma:

    sigma(t_start) = sigma_0 = (the boat's velocity along the path) / (the path's speed),
                     clipped to [MIN_FRACTION, 1]
    dsigma/dt = (1 - sigma_0) / ramp_s * max(cos e_psi, 0),  up to sigma = 1
    p_d = p(tau),  pdot_d = sigma p'(tau),  pddot_d = sigma^2 p''(tau) + sigma_dot p'(tau)

with e_psi the heading error of the last control tick: a boat pointing more than 90 deg
away from its desired heading turns with the reference nearly still (a twin-thruster
boat turns in place) and gathers way as it comes round, the desired speed (eqs 45-46)
growing with sigma. After the ramp tau runs at the path's speed, behind the plan by what
the ramp took: the path is not shortened. sigma_0 = 1 or ramp_s = 0 is the plain clock.
"""

from __future__ import annotations

import math

from usv_companion.trajectory.base import Trajectory, TrajectoryPoint

MIN_FRACTION = 0.01
"""Lowest sigma_0: the reference always moves, so its velocity keeps the path's direction
(gamma_p of eq 44 is atan2 of it); a boat still or moving backwards along the path starts
the reference at 1 % of the path's speed."""


def along_path_fraction(p: TrajectoryPoint, psi: float, u: float, v: float) -> float:
    """sigma_0: the boat's velocity (body u, v at yaw psi, eq 2) along the path's direction
    at `p`, over the path's speed there, clipped to [MIN_FRACTION, 1]."""
    U = math.hypot(p.xdot, p.ydot)
    if U <= 0.0:
        return 1.0
    c, s = math.cos(psi), math.sin(psi)
    vn, ve = c * u - s * v, s * u + c * v
    return min(max((vn * p.xdot + ve * p.ydot) / (U * U), MIN_FRACTION), 1.0)


class PathClock:
    """Path time tau on the autopilot's clock: tau_start at t_start, dtau/dt = sigma from
    sigma_0 to 1 over ramp_s of the boat heading along its reference (module docstring)."""

    def __init__(self, t_start: float, tau_start: float, sigma_0: float = 1.0,
                 ramp_s: float = 0.0) -> None:
        self.t = t_start
        self.tau = tau_start
        self.sigma = 1.0 if ramp_s <= 0.0 else min(max(sigma_0, MIN_FRACTION), 1.0)
        self.rate = 0.0 if self.sigma >= 1.0 else (1.0 - self.sigma) / ramp_s
        self.sigma_dot = 0.0

    @property
    def ramping(self) -> bool:
        return self.sigma < 1.0

    def step(self, t: float, heading: float) -> float:
        """Advance to time t; `heading`: cos of the boat's heading error, the ramp's pace
        (a boat pointing away from its reference turns first). Path time at t."""
        dt = max(t - self.t, 0.0)
        self.t = max(t, self.t)
        if self.sigma >= 1.0:
            self.sigma_dot = 0.0
            self.tau += dt
            return self.tau
        self.sigma_dot = self.rate * max(heading, 0.0)
        sigma = min(self.sigma + self.sigma_dot * dt, 1.0)
        self.tau += 0.5 * (self.sigma + sigma) * dt
        self.sigma = sigma
        return self.tau

    def point(self, traj: Trajectory, tau: float) -> TrajectoryPoint:
        """p_d at path time tau with its derivatives on the autopilot's clock."""
        p = traj.sample(tau)
        sigma, sigma_dot = self.sigma, self.sigma_dot
        if sigma == 1.0 and sigma_dot == 0.0:
            return p
        s2 = sigma * sigma
        return TrajectoryPoint(
            p.x, p.y, sigma * p.xdot, sigma * p.ydot,
            s2 * p.xddot + sigma_dot * p.xdot, s2 * p.yddot + sigma_dot * p.ydot)
