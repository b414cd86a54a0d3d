"""The guidance's along-track integral (`AlongTrackIntegral`, aitsmc-gentle).

Eq (46) alone leaves a steady lead b / k_U when the speed estimate reads b low: on the real
ArduPilot firmware (EKF3, speed 3.6 % low) the boat ran 0.14 m ahead of its reference
point. The `field` preset carries that measured bias; these tests show the lead with the
integral off and its removal with it on, and the integral's bounds.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from sim_bridge.disturbances import load_disturbances
from sim_bridge.fidelity import load_fidelity
from sim_bridge.scenario import load_scenario, run_scenario
from usv_companion.config.thrusters import load_thrusters
from usv_companion.core.xp import FLOAT, NUMPY
from usv_companion.guidance.tracking import AlongTrackIntegral
from usv_companion.pipeline import ControlPipeline

DT = 0.01


def test_off_it_is_eq_46_as_printed():
    a = AlongTrackIntegral(0.0, 0.05, 0.5, FLOAT)
    for _ in range(1000):
        assert a.step(DT, 0.3, 0.0) == 0.0


def test_it_integrates_near_the_reference_only_and_is_bounded():
    a = AlongTrackIntegral(0.005, 0.05, 0.5, FLOAT)
    a.step(1.0, 0.2, 0.1)
    assert a.dU == pytest.approx(0.005 * 0.2)
    a.step(1.0, 0.8, 0.0)  # joining: |x_e| beyond the window
    a.step(1.0, 0.2, -0.9)  # |y_e| beyond the window
    assert a.dU == pytest.approx(0.005 * 0.2)
    for _ in range(1000):
        a.step(1.0, 0.4, 0.0)
    assert a.dU == pytest.approx(0.05)  # clamped: no windup beyond dU_I_max
    a.step(1.0, -0.4, 0.0)
    assert a.dU < 0.05  # unwinds at once
    a.reset()
    assert a.dU == 0.0


def test_a_batch_integrates_each_vehicle_as_one():
    a = AlongTrackIntegral(0.005, 0.05, 0.5, NUMPY)
    one = [AlongTrackIntegral(0.005, 0.05, 0.5, FLOAT) for _ in range(3)]
    xs = np.array([0.1, 0.7, -0.3])
    for _ in range(50):
        a.step(DT, xs, np.zeros(3))
        for o, x in zip(one, xs):
            o.step(DT, float(x), 0.0)
    assert np.allclose(a.dU, [o.dU for o in one])


def test_only_the_gentle_pipeline_integrates(control, vehicle):
    assert ControlPipeline(control, vehicle, FLOAT).along.k_I_x == 0.0  # the paper's aitsmc
    gentle = ControlPipeline(control.with_controller("aitsmc-gentle"), vehicle, FLOAT)
    assert gentle.along.k_I_x == control.controller.aitsmc_gentle.k_I_x > 0.0


def _along_track_mean(trace: dict[str, np.ndarray], after_s: float) -> float:
    t = trace["t"]
    gx, gy = np.gradient(trace["x_d"], t), np.gradient(trace["y_d"], t)
    g = np.arctan2(gy, gx)
    x_e = np.cos(g) * (trace["x"] - trace["x_d"]) + np.sin(g) * (trace["y"] - trace["y_d"])
    return float(x_e[t >= after_s].mean())


def test_under_the_firmware_measured_speed_bias_the_lead_is_removed(control, vehicle):
    """Paper 5.2, `field` (its speed estimate 0.018 m/s low, as measured on the firmware),
    one seed, 120 s: with eq (46) as printed (the paper's k_U 0.1, no integral) the true
    position leads its reference (b / k_U = 0.18 m at steady state); with the gentle
    controller's own loop the mean along-track error over 60-120 s is small."""
    spec = load_scenario("trajectory")
    dist = load_disturbances(spec.disturbances)
    fid, thr = load_fidelity("field"), load_thrusters()
    assert fid.sensing.velocity.bias < 0.0  # the preset this test is about
    gentle = control.with_controller("aitsmc-gentle")
    g = gentle.controller.aitsmc_gentle
    paper_loop = replace(g, k_I_x=0.0, k_U=gentle.guidance.k_U)
    off = replace(gentle, controller=replace(gentle.controller, aitsmc_gentle=paper_loop))
    mean = {}
    for name, cfg in (("off", off), ("on", gentle)):
        r = run_scenario(spec, cfg, vehicle, vehicle, dist, 11, duration_s=120.0, record=True,
                         fidelity=fid, thrusters=thr)
        mean[name] = _along_track_mean(r.trace, 60.0)
    print(f"along-track mean after 60 s: off {mean['off']:+.3f} m, on {mean['on']:+.3f} m")
    assert mean["off"] > 0.07
    assert abs(mean["on"]) < 0.03
