"""The PID baseline (issue 7): interface, floats vs batch, reset, anti-windup, feed-forward."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from sim_bridge.disturbances import load_disturbances
from sim_bridge.scenario import load_scenario, run_scenario
from usv_companion.config.control import control_from_mapping
from usv_companion.config.loader import ConfigError, config_dir, load_yaml
from usv_companion.control.pid import Pid
from usv_companion.control.registry import make_controller
from usv_companion.control.types import Measurement, Reference
from usv_companion.core.xp import FLOAT, NUMPY

COMPARED = ("iae_u", "iae_psi", "rms_u", "rms_psi", "saturation_fraction",
            "thrust_total_variation")
DT = 0.01


def _with_pid(control, **changes):
    pid = replace(control.controller.pid, **changes)
    return replace(control, controller=replace(control.controller, type="pid", pid=pid))


def test_registry_builds_pid_with_configured_gains(control, vehicle):
    ctl = make_controller(control.with_controller("pid").controller, vehicle, FLOAT)
    assert isinstance(ctl, Pid) and ctl.name == "pid"
    assert ctl.g == control.controller.pid
    assert ctl.g.kp_u > 0 and ctl.g.kd_psi > 0


@pytest.mark.parametrize("name", ["speed-heading", "trajectory"])
def test_pid_on_floats_equals_pid_in_a_batch(control, vehicle, name):
    spec = load_scenario(name)
    dist = load_disturbances(spec.disturbances)
    cfg = control.with_controller("pid")
    seeds = [4, 9, 1]
    batch = run_scenario(spec, cfg, vehicle, vehicle, dist, seeds, duration_s=20.0).metrics
    for i, s in enumerate(seeds):
        single = run_scenario(spec, cfg, vehicle, vehicle, dist, s, duration_s=20.0).metrics
        for k in COMPARED:
            assert batch[k][i] == pytest.approx(single[k], rel=1e-9, abs=1e-9), k
    assert len(set(np.round(batch["iae_psi"], 12))) == len(seeds)


def _drive(ctl, n, ref, meas):
    out = None
    for _ in range(n):
        out = ctl.step(DT, ref, meas)
    return out


def test_reset_zeroes_the_integrators(control, vehicle):
    ref = Reference(0.7, 0.0, 0.02, 0.0, 0.0)  # small errors: no saturation
    meas = Measurement(0.65, 0.0, 0.0, 0.0)
    ctl = Pid(control.controller.pid, vehicle, FLOAT)
    first = ctl.step(DT, ref, meas)
    _drive(ctl, 200, ref, meas)
    g = control.controller.pid
    assert ctl.I_u == pytest.approx(g.ki_u * 0.05 * 2.01, rel=1e-6)
    assert ctl.I_psi == pytest.approx(g.ki_psi * 0.02 * 2.01, rel=1e-6)
    ctl.reset()
    assert ctl.I_u == 0.0 and ctl.I_psi == 0.0
    again = ctl.step(DT, ref, meas)
    assert again.tau_u == first.tau_u and again.tau_r == first.tau_r


def test_back_calculation_bounds_the_integrator(control, vehicle):
    """A demand the thrusters cannot meet: the integral settles, it does not grow as ki e t."""
    g = control.controller.pid
    ref = Reference(3.0, 0.0, 0.0, 0.0, 0.0)  # 3 m/s: far beyond the thrust limits
    meas = Measurement(0.5, 0.0, 0.0, 0.0)
    e_u, seconds = ref.u_d - meas.u, 20.0
    n = int(seconds / DT)
    aw = Pid(g, vehicle, FLOAT)
    _drive(aw, n, ref, meas)
    windup = Pid(replace(g, t_aw=1e9), vehicle, FLOAT)
    _drive(windup, n, ref, meas)
    assert windup.I_u == pytest.approx(g.ki_u * e_u * seconds, rel=1e-3)
    # Equilibrium of I_dot = ki e + (tau_a - tau) / t_aw with tau_a = 2 T_max.
    tau = _drive(aw, 1, ref, meas).tau_u
    assert tau - 2.0 * vehicle.thrust_max == pytest.approx(g.ki_u * e_u * g.t_aw, rel=1e-3)
    assert aw.I_u < 0.1 * windup.I_u


def test_pid_settles_in_calm_water(control, vehicle):
    spec = load_scenario("speed-heading")
    r = run_scenario(spec, control.with_controller("pid"), vehicle, vehicle,
                     load_disturbances("calm"), 0, record=True)
    t, e_u, e_psi = r.trace["t"], r.trace["e_u"], r.trace["e_psi"]
    late = t >= 10.0
    assert np.max(np.abs(e_u[late])) < 0.01
    assert np.max(np.abs(e_psi[late])) < 0.02


def test_feedforward_terms_are_the_nominal_model_on_the_reference(control, vehicle):
    """Zero errors and zero integrals: tau is exactly the feed-forward (or 0 without it)."""
    from usv_companion.control.nominal import NominalModel

    ref = Reference(0.7, 0.05, 0.3, 0.1, -0.02)
    meas = Measurement(0.7, 0.04, 0.1, 0.3)  # u = u_d, r = r_d, psi = psi_d
    nom = NominalModel(vehicle, FLOAT)
    out = Pid(control.controller.pid, vehicle, FLOAT).step(DT, ref, meas)
    assert out.tau_u == pytest.approx((ref.udot_d - nom.f_u(0.7, 0.04, 0.1)) / nom.g_u)
    assert out.tau_r == pytest.approx((ref.rdot_d - nom.f_psi(0.7, 0.04, 0.1)) / nom.g_psi)
    off = replace(control.controller.pid, ff_u=False, ff_psi=False)
    out = Pid(off, vehicle, FLOAT).step(DT, ref, meas)
    assert out.tau_u == 0.0 and out.tau_r == 0.0


def test_surge_feedforward_reduces_speed_error_in_calm(control, vehicle):
    spec = load_scenario("speed-heading")
    calm = load_disturbances("calm")
    on = run_scenario(spec, _with_pid(control), vehicle, vehicle, calm, 0).metrics
    off = run_scenario(spec, _with_pid(control, ff_u=False), vehicle, vehicle, calm, 0).metrics
    assert on["iae_u"] < off["iae_u"]


def test_pid_runs_on_numpy_arrays(control, vehicle):
    ctl = Pid(control.controller.pid, vehicle, NUMPY)
    ref = Reference(0.7, 0.0, np.array([0.1, -0.2]), 0.0, 0.0)
    meas = Measurement(np.array([0.1, 0.3]), np.zeros(2), np.zeros(2), np.zeros(2))
    out = _drive(ctl, 3, ref, meas)
    assert out.tau_u.shape == (2,) and out.tau_r.shape == (2,)
    assert np.sign(out.tau_r[0]) == 1 and np.sign(out.tau_r[1]) == -1


@pytest.mark.parametrize("key, value", [("kp_u", -1.0), ("t_aw", 0.0), ("ki_psi", -0.1)])
def test_bad_pid_gain_names_the_key(key, value):
    data = load_yaml(config_dir() / "control.yaml")
    data["controller"]["pid"][key] = value
    with pytest.raises(ConfigError) as exc:
        control_from_mapping(data, "control.yaml")
    assert f"controller.pid.{key}" in str(exc.value)
