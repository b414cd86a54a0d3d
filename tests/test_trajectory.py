"""Waypoint spline, analytic 5.2 path, sampling and geodesy (SPEC sections 1, 7 and 9)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from usv_companion.mavlink.mission_files import read_wpl
from usv_companion.trajectory.analytic import (
    LissajousTrajectory,
    paper_5_2_trajectory,
    sample_times,
    sample_waypoints,
)
from usv_companion.trajectory.base import Trajectory, TrajectoryPoint
from usv_companion.trajectory.from_mission import mission_to_trajectory
from usv_companion.trajectory.geodesy import (
    geodetic_to_ned,
    ned_to_geodetic,
    radii_of_curvature,
)
from usv_companion.trajectory.waypoints import WaypointTrajectory

REPO = Path(__file__).resolve().parents[1]
PAPER_WPL = REPO / "config" / "missions" / "paper-5.2.waypoints"

SQUARE = np.array([[0.0, 0.0], [20.0, 0.0], [20.0, 20.0], [0.0, 20.0], [0.0, 0.0]])
SQUARE_SPEEDS = np.array([0.5, 1.0, 0.7, 0.4])

# 5.2 reproduction tolerances (the report's numbers: ~7 mm, ~2 cm/s, both at t ~ 0 from the
# clamped end condition; ~7e-5 m and ~7e-5 m/s in the interior from 0.1 mm quantisation).
REPRO_POS_TOL_M = 0.02
REPRO_VEL_TOL_M_S = 0.03
REPRO_INTERIOR_TOL = 1e-3
INTERIOR_MARGIN_S = 10.0


def _as_array(p: TrajectoryPoint) -> np.ndarray:
    return np.asarray(p, dtype=float)


# --------------------------------------------------------------------------- spline


def test_passes_through_waypoints_at_waypoint_times() -> None:
    traj = WaypointTrajectory(SQUARE, SQUARE_SPEEDS)
    assert len(traj.waypoint_times) == len(SQUARE)
    for (x, y), t in zip(SQUARE, traj.waypoint_times, strict=True):
        p = traj.sample(t)
        assert p.x == pytest.approx(x, abs=1e-9)
        assert p.y == pytest.approx(y, abs=1e-9)


def test_knot_times_are_leg_length_over_speed() -> None:
    traj = WaypointTrajectory(SQUARE, SQUARE_SPEEDS)
    expected = np.concatenate(([0.0], np.cumsum(20.0 / SQUARE_SPEEDS)))
    np.testing.assert_allclose(traj.waypoint_times, expected)
    assert traj.duration == pytest.approx(expected[-1])


@given(
    st.lists(
        st.tuples(st.floats(-500, 500), st.floats(-500, 500)), min_size=3, max_size=12
    ).filter(
        lambda pts: all(
            math.dist(a, b) > 0.5 for a, b in zip(pts[:-1], pts[1:], strict=True)
        )
    ),
    st.floats(0.2, 2.0),
)
@settings(max_examples=60, deadline=None)
def test_c2_continuity_across_knots(pts: list[tuple[float, float]], speed: float) -> None:
    traj = WaypointTrajectory(pts, speed)
    eps = 1e-7 * max(1.0, traj.duration)
    knots = traj.knot_times
    scale = 1.0 + max(abs(v) for pt in pts for v in pt)
    for t in knots[1:-1]:
        left, right = _as_array(traj.sample(t - eps)), _as_array(traj.sample(t + eps))
        # Position, velocity and acceleration agree from both sides (to O(eps) slopes).
        np.testing.assert_allclose(left[:2], right[:2], atol=1e-5 * scale)
        np.testing.assert_allclose(left[2:4], right[2:4], atol=1e-5 * scale)
        np.testing.assert_allclose(left[4:], right[4:], atol=1e-4 * scale)


def test_velocity_is_continuous_across_knots_and_matches_position_differences() -> None:
    traj = WaypointTrajectory(SQUARE, SQUARE_SPEEDS)
    h = 1e-5
    for t in traj.knot_times[1:-1]:
        before, after = traj.sample(t - h), traj.sample(t + h)
        assert math.hypot(before.xdot - after.xdot, before.ydot - after.ydot) < 1e-4
        # One-sided finite differences of position give the same velocity from each side.
        p0 = traj.sample(t)
        v_left = ((p0.x - before.x) / h, (p0.y - before.y) / h)
        v_right = ((after.x - p0.x) / h, (after.y - p0.y) / h)
        assert v_left == pytest.approx((p0.xdot, p0.ydot), abs=1e-3)
        assert v_right == pytest.approx((p0.xdot, p0.ydot), abs=1e-3)


def test_derivatives_match_finite_differences_inside_segments() -> None:
    traj = WaypointTrajectory(SQUARE, SQUARE_SPEEDS)
    h = 1e-4
    for t in np.linspace(1.0, traj.duration - 1.0, 37):
        m, p, q = traj.sample(t - h), traj.sample(t), traj.sample(t + h)
        assert (q.x - m.x) / (2 * h) == pytest.approx(p.xdot, abs=1e-6)
        assert (q.y - m.y) / (2 * h) == pytest.approx(p.ydot, abs=1e-6)
        assert (q.xdot - m.xdot) / (2 * h) == pytest.approx(p.xddot, abs=1e-6)
        assert (q.ydot - m.ydot) / (2 * h) == pytest.approx(p.yddot, abs=1e-6)


def test_clamped_ends_follow_first_and_last_leg_at_their_speed() -> None:
    traj = WaypointTrajectory(SQUARE, SQUARE_SPEEDS)
    start, end = traj.sample(0.0), traj.sample(traj.duration)
    assert (start.xdot, start.ydot) == pytest.approx((0.5, 0.0), abs=1e-12)
    assert (end.xdot, end.ydot) == pytest.approx((0.0, -0.4), abs=1e-12)


def test_two_waypoints_give_a_straight_constant_speed_leg() -> None:
    traj = WaypointTrajectory([[0.0, 0.0], [3.0, 4.0]], [0.5])
    assert traj.duration == pytest.approx(10.0)
    for t in np.linspace(0.0, 10.0, 11):
        p = traj.sample(t)
        assert (p.x, p.y) == pytest.approx((0.3 * t, 0.4 * t), abs=1e-12)
        assert (p.xdot, p.ydot, p.xddot, p.yddot) == pytest.approx((0.3, 0.4, 0, 0), abs=1e-12)


def test_holds_start_before_zero_and_end_after_duration() -> None:
    traj = WaypointTrajectory(SQUARE[:-1], SQUARE_SPEEDS[:-1])
    assert traj.sample(-5.0) == TrajectoryPoint(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert traj.sample(traj.duration + 1.0) == TrajectoryPoint(0.0, 20.0, 0.0, 0.0, 0.0, 0.0)
    assert traj.sample(traj.duration).xdot < 0.0  # still moving exactly at the end time
    assert traj.sample(0.0).xdot > 0.0  # at t = 0 itself the path is already moving


def test_sample_returns_python_floats_even_for_numpy_time() -> None:
    traj = WaypointTrajectory(SQUARE, SQUARE_SPEEDS)
    p = traj.sample(np.float64(12.5))
    assert all(type(v) is float for v in p)
    assert isinstance(p, TrajectoryPoint)


def test_sample_many_matches_sample() -> None:
    traj = WaypointTrajectory(SQUARE, SQUARE_SPEEDS)
    ts = np.linspace(-3.0, traj.duration + 3.0, 501)
    expected = np.array([traj.sample(t) for t in ts])
    np.testing.assert_allclose(traj.sample_many(ts), expected, atol=1e-12)


def test_duplicate_waypoints_are_merged_and_share_a_time() -> None:
    pts = [[0.0, 0.0], [0.0, 0.0], [10.0, 0.0], [10.0, 0.0], [10.0, 10.0]]
    traj = WaypointTrajectory(pts, [9.0, 1.0, 9.0, 2.0])
    assert traj.waypoint_times == pytest.approx((0.0, 0.0, 10.0, 10.0, 15.0))
    assert traj.points.shape == (3, 2)
    np.testing.assert_allclose(traj.leg_speeds, [1.0, 2.0])


@pytest.mark.parametrize(
    ("waypoints", "speeds", "match"),
    [
        ([[0.0, 0.0]], [], "at least 2 waypoints"),
        ([0.0, 1.0, 2.0], [1.0], "shape"),
        ([[0.0, 0.0], [math.nan, 1.0]], [1.0], "waypoint 1 is not finite"),
        ([[0.0, 0.0], [math.inf, 1.0]], [1.0], "waypoint 1 is not finite"),
        ([[1.0, 1.0], [1.0, 1.0]], [1.0], "at least 2 distinct points"),
        ([[0.0, 0.0], [1.0, 0.0]], [0.0], "leg speed 0 must be > 0"),
        ([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]], [1.0, -1.0], "leg speed 1 must be > 0"),
        ([[0.0, 0.0], [1.0, 0.0]], [math.nan], "leg speed 0 is not finite"),
        ([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]], [1.0], "one speed per leg"),
    ],
)
def test_invalid_inputs_raise_value_error_naming_the_problem(
    waypoints: list, speeds: list, match: str
) -> None:
    with pytest.raises(ValueError, match=match):
        WaypointTrajectory(waypoints, speeds)


# --------------------------------------------------------------------------- analytic


def test_paper_5_2_coefficients() -> None:
    tr = paper_5_2_trajectory()
    assert tr.duration == 200.0
    assert tr.sample(0.0)[:2] == pytest.approx((0.0, 1.5))
    assert tr.sample(25.0)[:2] == pytest.approx((10.0, 21.5 - 20.0 * math.cos(0.25 * math.pi)))
    assert tr.sample(100.0)[:2] == pytest.approx((0.0, 41.5), abs=1e-12)
    assert tr.sample(0.0).xdot == pytest.approx(10.0 * 0.02 * math.pi)
    assert tr.sample(-1.0) == TrajectoryPoint(0.0, 1.5, 0.0, 0.0, 0.0, 0.0)
    end = tr.sample(201.0)
    assert (end.xdot, end.ydot, end.xddot, end.yddot) == (0.0, 0.0, 0.0, 0.0)
    assert end[:2] == pytest.approx((0.0, 1.5), abs=1e-12)


@given(st.floats(0.01, 199.99))
def test_analytic_derivatives_match_finite_differences(t: float) -> None:
    tr = paper_5_2_trajectory()
    h = 1e-5
    m, p, q = tr.sample(t - h), tr.sample(t), tr.sample(t + h)
    assert (q.x - m.x) / (2 * h) == pytest.approx(p.xdot, abs=1e-7)
    assert (q.y - m.y) / (2 * h) == pytest.approx(p.ydot, abs=1e-7)
    assert (q.xdot - m.xdot) / (2 * h) == pytest.approx(p.xddot, abs=1e-7)
    assert (q.ydot - m.ydot) / (2 * h) == pytest.approx(p.yddot, abs=1e-7)


def test_lissajous_rejects_bad_coefficients() -> None:
    with pytest.raises(ValueError, match="duration"):
        LissajousTrajectory(1.0, 1.0, 1.0, 1.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="finite"):
        LissajousTrajectory(math.nan, 1.0, 1.0, 1.0, 0.0, 10.0)


def test_sample_waypoints_of_paper_path() -> None:
    tr = paper_5_2_trajectory()
    wp, sp = sample_waypoints(tr, 2.0)
    assert wp.shape == (101, 2) and sp.shape == (100,)
    for k in (0, 1, 50, 100):
        assert tuple(wp[k]) == pytest.approx(tr.sample(2.0 * k)[:2])
    np.testing.assert_allclose(sp, np.hypot(*np.diff(wp, axis=0).T) / 2.0)


def test_sample_times_with_a_short_last_interval() -> None:
    np.testing.assert_allclose(sample_times(5.0, 2.0), [0.0, 2.0, 4.0, 5.0])
    np.testing.assert_allclose(sample_times(6.0, 2.0), [0.0, 2.0, 4.0, 6.0])
    with pytest.raises(ValueError, match="period_s"):
        sample_times(6.0, 0.0)


def _reproduction_errors(traj: Trajectory) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    tr = paper_5_2_trajectory()
    ts = np.linspace(0.0, tr.duration, 20_001)
    ref = np.array([tr.sample(t) for t in ts])
    got = np.array([traj.sample(t) for t in ts])
    pos = np.hypot(*(ref[:, :2] - got[:, :2]).T)
    vel = np.hypot(*(ref[:, 2:4] - got[:, 2:4]).T)
    return ts, pos, vel


def test_sampled_paper_path_reproduces_the_analytic_path() -> None:
    wp, sp = sample_waypoints(paper_5_2_trajectory(), 2.0)
    ts, pos, vel = _reproduction_errors(WaypointTrajectory(wp, sp))
    assert pos.max() < REPRO_POS_TOL_M
    assert vel.max() < REPRO_VEL_TOL_M_S
    inner = (ts >= INTERIOR_MARGIN_S) & (ts <= ts[-1] - INTERIOR_MARGIN_S)
    assert pos[inner].max() < REPRO_INTERIOR_TOL
    assert vel[inner].max() < REPRO_INTERIOR_TOL


def test_shipped_paper_mission_reproduces_the_analytic_path() -> None:
    mission = mission_to_trajectory(read_wpl(PAPER_WPL), start_xy=(0.0, 0.0))
    assert not mission.lead_in  # the boat at (0, 0) is 1.5 m from the first waypoint
    assert mission.duration == pytest.approx(200.0, abs=1e-9)
    ts, pos, vel = _reproduction_errors(mission)
    assert pos.max() < REPRO_POS_TOL_M
    assert vel.max() < REPRO_VEL_TOL_M_S
    inner = (ts >= INTERIOR_MARGIN_S) & (ts <= ts[-1] - INTERIOR_MARGIN_S)
    assert pos[inner].max() < REPRO_INTERIOR_TOL
    assert vel[inner].max() < REPRO_INTERIOR_TOL


# --------------------------------------------------------------------------- geodesy


@given(
    st.floats(-80.0, 80.0),
    st.floats(-180.0, 180.0),
    st.floats(-2000.0, 2000.0),
    st.floats(-2000.0, 2000.0),
)
def test_geodesy_round_trip_within_2_km(lat0: float, lon0: float, n: float, e: float) -> None:
    origin = (lat0, lon0)
    lat, lon = ned_to_geodetic(n, e, origin)
    assert -180.0 <= lon < 180.0
    n2, e2 = geodetic_to_ned(lat, lon, origin)
    assert abs(n2 - n) < 1e-3 and abs(e2 - e) < 1e-3
    lat2, lon2 = ned_to_geodetic(n2, e2, origin)
    assert math.hypot(lat2 - lat, lon2 - lon) < 1e-11


def test_geodesy_scales_match_wgs84() -> None:
    # Degree of latitude: 111132.954 - 559.822 cos(2 lat) + 1.175 cos(4 lat) metres
    # (111131.78 m at 45 deg); degree of longitude at the equator: 111319.49 m.
    n, _ = geodetic_to_ned(45.001, 0.0, (45.0, 0.0))
    assert n == pytest.approx(0.001 * (111_132.954 - 1.175), abs=1e-5)
    _, e = geodetic_to_ned(0.0, 0.001, (0.0, 0.0))
    assert e == pytest.approx(111.31949, abs=1e-4)
    r_m, r_n = radii_of_curvature(0.0)
    assert r_n == pytest.approx(6_378_137.0) and r_m == pytest.approx(6_335_439.327, abs=1e-2)


def test_geodesy_across_the_antimeridian() -> None:
    origin = (-17.0, 179.9999)
    lat, lon = ned_to_geodetic(0.0, 100.0, origin)
    assert lon < -179.99  # wrapped to the western side
    _, e = geodetic_to_ned(lat, lon, origin)
    assert e == pytest.approx(100.0, abs=1e-6)


def test_geodesy_north_east_directions() -> None:
    lat, lon = ned_to_geodetic(100.0, 0.0, (10.0, 20.0))
    assert lat > 10.0 and lon == pytest.approx(20.0)
    lat, lon = ned_to_geodetic(0.0, 100.0, (10.0, 20.0))
    assert lat == pytest.approx(10.0) and lon > 20.0


def test_geodesy_vectorised() -> None:
    n = np.array([0.0, 10.0, -1500.0])
    e = np.array([5.0, -20.0, 1999.0])
    lat, lon = ned_to_geodetic(n, e, (47.0, 8.0))
    n2, e2 = geodetic_to_ned(lat, lon, (47.0, 8.0))
    np.testing.assert_allclose(n2, n, atol=1e-6)
    np.testing.assert_allclose(e2, e, atol=1e-6)


@pytest.mark.parametrize("origin", [(90.0, 0.0), (math.nan, 0.0), (10.0, 200.0)])
def test_geodesy_rejects_bad_origins(origin: tuple[float, float]) -> None:
    with pytest.raises(ValueError, match="origin"):
        geodetic_to_ned(0.0, 0.0, origin)
