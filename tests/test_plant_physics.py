"""Physics checks that catch sign and frame errors in the plant (SPEC 1-4)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_bridge.disturbances import load_disturbances
from sim_bridge.plant import Plant, coriolis_added_mass, coriolis_rigid_body
from usv_companion.control.allocation import Allocator
from usv_companion.core.xp import FLOAT
from usv_companion.model.hydrodynamics import surge_damping_force

DT = 0.01


def run(plant: Plant, seconds: float, tau_u: float, tau_r: float) -> None:
    for _ in range(int(round(seconds / DT))):
        plant.step(DT, tau_u, tau_r)


def test_rest_stays_at_rest(vehicle):
    p = Plant(vehicle, load_disturbances("calm"), 0)
    run(p, 20.0, 0.0, 0.0)
    assert max(abs(c) for c in p.z[:6]) == 0.0


def test_equal_thrust_runs_straight_at_balanced_speed(vehicle):
    p = Plant(vehicle, load_disturbances("calm"), 0)
    thrust = 10.0  # per thruster
    alloc = Allocator(vehicle, FLOAT)
    tau_u, tau_r = alloc.forces(thrust, thrust)
    assert tau_r == 0.0
    run(p, 60.0, tau_u, tau_r)
    x, y, psi, u, v, r = p.z[:6]
    assert v == 0.0 and r == 0.0 and psi == 0.0 and y == 0.0
    # Steady state: thrust balances surge damping, X(u) + tau_u = 0.
    residual = surge_damping_force(vehicle.surge_damping, u, FLOAT) + tau_u
    assert abs(residual) < 1e-6
    assert u == pytest.approx(2 * thrust / 25.0, rel=1e-6)  # X_u = -25 below 1.2 m/s
    assert x > 0


def test_more_port_thrust_turns_to_starboard(vehicle):
    p = Plant(vehicle, load_disturbances("calm"), 0)
    tau_u, tau_r = Allocator(vehicle, FLOAT).forces(12.0, 8.0)
    assert tau_r > 0
    run(p, 5.0, tau_u, tau_r)
    x, y, psi, u, v, r = p.z[:6]
    assert r > 0 and psi > 0
    assert y > 0  # heading clockwise from north moves the boat east


def test_coriolis_terms_do_no_work(vehicle):
    rng = np.random.default_rng(1)
    for u, v, r in rng.normal(size=(50, 3)):
        crb = coriolis_rigid_body(vehicle.m, u, v, r)
        ca = coriolis_added_mass(vehicle, u, v, r)
        assert abs(u * crb[0] + v * crb[1] + r * crb[2]) < 1e-12
        assert abs(u * ca[0] + v * ca[1] + r * ca[2]) < 1e-12


def test_coriolis_matrices_skew_symmetric(vehicle):
    """Recover C(nu) column by column from the force functions (they are linear in the
    second argument for fixed first) and check C + C^T = 0."""
    nu = (0.7, -0.2, 0.3)

    def c_rb(w):
        u, v, r = nu
        m = vehicle.m
        return (-m * v * w[2], m * u * w[2], m * v * w[0] - m * u * w[1])

    # C_A(nu) as eq (4) prints it; the force function must equal C_A(nu) nu
    u, v, r = nu
    a13 = 2.0 * (vehicle.Y_vdot * v + 0.5 * (vehicle.Y_rdot + vehicle.N_vdot) * r)
    a23 = -vehicle.X_udot * u
    C_A = np.array([[0, 0, a13], [0, 0, a23], [-a13, -a23, 0]])
    f = coriolis_added_mass(vehicle, u, v, r)
    assert np.allclose(C_A @ np.array(nu), f, atol=1e-12)
    C_RB = np.column_stack([c_rb(e) for e in np.eye(3)])
    assert np.allclose(C_RB @ np.array(nu), coriolis_rigid_body(vehicle.m, *nu), atol=1e-12)
    assert np.allclose(C_RB + C_RB.T, 0)
    assert np.allclose(C_A + C_A.T, 0)


def test_kinetic_energy_decays_without_input(vehicle):
    p = Plant(vehicle, load_disturbances("calm"), 0, nu0=(1.0, 0.2, 0.5))
    M = np.array(
        [[vehicle.m11, 0, 0], [0, vehicle.m22, vehicle.m23], [0, vehicle.m32, vehicle.m33]]
    )
    Ms = 0.5 * (M + M.T)
    last = math.inf
    for _ in range(300):
        nu = np.array(p.z[3:6])
        e = 0.5 * nu @ Ms @ nu
        assert e <= last + 1e-12
        last = e
        p.step(DT, 0.0, 0.0)
    assert last < 0.05 * 0.5 * np.array([1.0, 0.2, 0.5]) @ Ms @ np.array([1.0, 0.2, 0.5])


def test_pure_current_carries_the_boat(vehicle):
    """A steady current (no noise), no thrust: the boat drifts at the current velocity."""
    from dataclasses import replace

    d = load_disturbances("calm")
    d = replace(d, current=replace(d.current, enabled=True, sigma_w_c=0.0, V_c0=0.3, mu_c=1e-9))
    p = Plant(vehicle, d, 0)
    run(p, 60.0, 0.0, 0.0)
    x, y, psi, u, v, r = p.z[:6]
    beta = d.current.beta_c
    xdot = u * math.cos(psi) - v * math.sin(psi)
    ydot = u * math.sin(psi) + v * math.cos(psi)
    assert xdot == pytest.approx(0.3 * math.cos(beta), abs=1e-3)
    assert ydot == pytest.approx(0.3 * math.sin(beta), abs=1e-3)


def test_wind_on_still_boat_pushes_downwind(vehicle):
    from dataclasses import replace

    d = load_disturbances("calm")
    d = replace(d, wind=replace(load_disturbances("paper-5.1").wind, beta_wind=0.0))
    p = Plant(vehicle, d, 0)
    run(p, 10.0, 0.0, 0.0)
    assert p.z[0] > 0.1  # blown north (towards beta_wind = 0)


def test_headwind_from_own_motion_brakes(vehicle):
    """Moving through still air gives a backward wind force (Fossen's sign, SPEC 4)."""
    from dataclasses import replace

    from sim_bridge.disturbances import DisturbanceModel

    w = replace(load_disturbances("paper-5.1").wind, V_w=0.0)
    d = replace(load_disturbances("calm"), wind=w)
    model = DisturbanceModel(d, vehicle.wind_geometry, FLOAT)
    X, Y, N = model.wind_load(1.0, 0.0, 1.0, 0.0)
    assert X < 0 and abs(Y) < 1e-12


def test_dt_limit(vehicle):
    p = Plant(vehicle, load_disturbances("calm"), 0)
    with pytest.raises(ValueError):
        p.step(0.02, 0.0, 0.0)
