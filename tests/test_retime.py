"""The clock of a path taken on part-way (`trajectory/retime.py`, issue 16): it starts at
the boat's speed along the path, nearly stops while the boat heads away, ramps to the
path's speed, and loses no path; `mission.join_ramp_s` is validated."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from usv_companion.config.companion import load_companion
from usv_companion.errors import ConfigError
from usv_companion.trajectory.base import TrajectoryPoint
from usv_companion.trajectory.retime import MIN_FRACTION, PathClock, along_path_fraction

EAST = TrajectoryPoint(0.0, 0.0, 0.0, 0.5, 0.0, 0.0)  # a path heading east at 0.5 m/s


class Line:
    """p(tau) = (0.05 tau^2, 0.5 tau): east at 0.5 m/s, accelerating north at 0.1 m/s^2
    (a second derivative to see scaled)."""

    duration = 100.0

    def sample(self, t: float) -> TrajectoryPoint:
        return TrajectoryPoint(0.05 * t * t, 0.5 * t, 0.1 * t, 0.5, 0.1, 0.0)


def test_the_start_fraction_is_the_boats_velocity_along_the_path():
    east = math.pi / 2
    assert along_path_fraction(EAST, east, 0.25, 0.0) == pytest.approx(0.5)
    assert along_path_fraction(EAST, 0.0, 0.0, 0.25) == pytest.approx(0.5)  # sway east
    assert along_path_fraction(EAST, east, 2.0, 0.0) == 1.0  # faster than the path
    assert along_path_fraction(EAST, -east, 0.3, 0.0) == 0.0  # going back
    assert along_path_fraction(EAST, 0.0, 0.4, 0.0) == 0.0  # across it


def test_the_clock_holds_while_the_boat_heads_away_then_ramps_to_the_paths_speed():
    c = PathClock(10.0, 40.0, sigma_0=0.2, ramp_s=4.0)
    dt = 0.01
    t = 10.0
    for _ in range(300):  # 3 s heading away: the reference crawls, the ramp waits
        t += dt
        c.step(t, math.cos(2.5))
    assert c.sigma == pytest.approx(0.2) and c.w == MIN_FRACTION
    assert c.tau == pytest.approx(40.0 + MIN_FRACTION * 3.0)
    tau_turned = c.tau
    for _ in range(400):  # heading along it: 0.2 -> 1 in 4 s
        t += dt
        c.step(t, 1.0)
    assert c.sigma == pytest.approx(1.0)
    assert c.tau == pytest.approx(tau_turned + 4.0 * 0.6, abs=0.01)  # the ramp's mean
    half = PathClock(0.0, 0.0, sigma_0=0.5, ramp_s=4.0)
    half.step(1.0, math.cos(math.pi / 3))  # 60 deg off: half the pace, half the speed
    assert half.sigma == pytest.approx(0.5 + 0.5 * 0.5 / 4.0)
    assert half.w == pytest.approx(0.5 * half.sigma)
    tau = c.tau
    c.step(t + 2.0, 0.0)  # after the ramp: the plain clock, whatever the heading
    assert c.tau == pytest.approx(tau + 2.0)


def test_the_reference_velocity_is_scaled_and_its_acceleration_has_the_ramps_term():
    c = PathClock(0.0, 10.0, sigma_0=0.5, ramp_s=5.0)
    tau = c.step(1.0, 1.0)
    p, q = Line().sample(tau), c.point(Line(), tau)
    s, sd = c.w, c.w_dot
    assert sd == pytest.approx(0.1) and s == pytest.approx(0.6)
    assert (q.x, q.y) == (p.x, p.y)
    assert (q.xdot, q.ydot) == pytest.approx((s * p.xdot, s * p.ydot))
    assert (q.xddot, q.yddot) == pytest.approx(
        (s * s * p.xddot + sd * p.xdot, s * s * p.yddot + sd * p.ydot))


def test_no_ramp_is_the_plain_clock():
    for c in (PathClock(5.0, 1.0), PathClock(5.0, 1.0, 0.3, 0.0), PathClock(5.0, 1.0, 1.0, 5.0)):
        assert c.step(7.5, -1.0) == pytest.approx(3.5)
        assert c.point(Line(), 3.5) == Line().sample(3.5)


@pytest.mark.parametrize("bad", [-1.0, math.inf, math.nan])
def test_join_ramp_s_must_be_finite_and_not_negative(bad):
    m = replace(load_companion().settings.mission, join_ramp_s=bad)
    with pytest.raises(ConfigError, match="join_ramp_s"):
        m.validate()
