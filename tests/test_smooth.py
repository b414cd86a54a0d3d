"""`aitsmc-smooth` (issue 13 item 3): its laws, its registration everywhere, one code path."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from sim_bridge import kernels
from sim_bridge.campaign.uncertainty import perturbed_params
from sim_bridge.disturbances import load_disturbances
from sim_bridge.scenario import load_scenario, run_scenario
from usv_companion.config.companion import load_companion
from usv_companion.config.control import CONTROLLER_NAMES, control_from_mapping
from usv_companion.config.loader import ConfigError, config_dir, load_yaml, to_mapping
from usv_companion.control.registry import make_controller
from usv_companion.control.smooth import (
    GentleAitsmc,
    SmoothAitsmc,
    smooth_gain_rate,
    smooth_power,
)
from usv_companion.control.types import Measurement, Reference
from usv_companion.core.signals import curvature_power, increment_power
from usv_companion.core.xp import FLOAT
from usv_companion.service.tunables import CONTROLLER_PARAM, TunableState, tunables, with_value

COMPARED = ("iae_u", "iae_psi", "rms_u", "rms_psi", "saturation_fraction",
            "thrust_total_variation", "rms_position_error_after_30s",
            "max_position_error_after_30s")


@pytest.fixture(autouse=True)
def _private_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv(kernels.ENV_CACHE, str(tmp_path_factory.getbasetemp() / "kernels"))
    monkeypatch.delenv(kernels.ENV_BACKEND, raising=False)


def test_smooth_power_is_the_paper_power_away_from_zero_with_a_finite_slope():
    a, eps = 3 / 5, 0.02
    for x in (0.5, -1.0, 3.0):
        assert smooth_power(x, a, eps, FLOAT) == pytest.approx(math.copysign(abs(x) ** a, x),
                                                                rel=2e-3)
    h = 1e-9
    slope = (smooth_power(h, a, eps, FLOAT) - smooth_power(-h, a, eps, FLOAT)) / (2 * h)
    assert slope == pytest.approx(eps ** (a - 1.0), rel=1e-6)
    assert smooth_power(0.0, a, eps, FLOAT) == 0.0
    assert smooth_power(0.01, 0.5, eps, FLOAT) < math.sqrt(0.01)  # below sqrt in the layer


def test_gain_law_decays_inside_the_dead_zone_and_grows_outside(control, vehicle):
    g = control.controller.aitsmc_smooth.heading
    assert smooth_gain_rate(0.0, g.mu, g.k_theta, FLOAT) == pytest.approx(-g.k_theta)
    assert smooth_gain_rate(g.mu, g.mu, g.k_theta, FLOAT) == pytest.approx(0.0)
    assert smooth_gain_rate(-3 * g.mu, g.mu, g.k_theta, FLOAT) == pytest.approx(g.k_theta)
    ctl = SmoothAitsmc(control.controller.aitsmc_smooth, vehicle, FLOAT)
    ref = Reference(0.5, 0.0, 0.0, 0.0, 0.0)
    ctl.step(0.01, ref, Measurement(0.5, 0.0, 0.0, 0.0))
    for _ in range(2000):  # on the surface: K1 falls to K_min and stays there
        ctl.step(0.01, ref, Measurement(0.5, 0.0, 0.0, 0.0))
    assert ctl.K1_psi == g.K_min and ctl.K1_u == control.controller.aitsmc_smooth.surge.K_min


def test_engagement_starts_on_the_surface_without_a_filter_transient(control, vehicle):
    ctl = SmoothAitsmc(control.controller.aitsmc_smooth, vehicle, FLOAT)
    unfiltered = replace(control.controller.aitsmc_smooth, T_f=0.0)
    raw = SmoothAitsmc(unfiltered, vehicle, FLOAT)
    ref, meas = Reference(0.7, 0.0, 0.4, 0.1, 0.0), Measurement(0.2, 0.05, 0.0, 0.1)
    a, b = ctl.step(0.01, ref, meas), raw.step(0.01, ref, meas)
    assert a.s_u == pytest.approx(0.0, abs=1e-15) and a.s_psi == pytest.approx(0.0, abs=1e-15)
    assert a.tau_u == b.tau_u and a.tau_r == b.tau_r


def test_registered_in_config_cli_names_and_ctl_type(control, vehicle):
    assert "aitsmc-smooth" in CONTROLLER_NAMES
    ctl = make_controller(control.with_controller("aitsmc-smooth").controller, vehicle, FLOAT)
    assert isinstance(ctl, SmoothAitsmc)
    state = TunableState(control, load_companion().settings)
    t = next(t for t in tunables(state) if t.name == CONTROLLER_PARAM)
    new = with_value(state, t, float(CONTROLLER_NAMES.index("aitsmc-smooth")))
    assert new.control.controller.type == "aitsmc-smooth"
    names = {t.name for t in tunables(state)}
    assert {"ATSS_H_PHI", "ATSS_U_EPS", "ATSS_H_K_MAX", "ATSS_T_F"} <= names
    phi = next(t for t in tunables(state) if t.name == "ATSS_H_PHI")
    with pytest.raises(ConfigError, match="ATSS_H_PHI"):
        with_value(state, phi, -1.0)


def test_a_bad_yaml_value_names_its_key():
    data = load_yaml(config_dir() / "control.yaml")
    data["controller"]["aitsmc_smooth"]["heading"]["phi"] = 0.0
    with pytest.raises(ConfigError, match="phi"):
        control_from_mapping(data, "control.yaml")
    data = load_yaml(config_dir() / "control.yaml")
    data["controller"]["aitsmc_smooth"]["T_f"] = -0.1
    with pytest.raises(ConfigError, match="T_f"):
        control_from_mapping(data, "control.yaml")


@pytest.mark.parametrize("name", ["aitsmc-smooth", "aitsmc-gentle"])
def test_c_batch_equals_numpy_batch_equals_float(monkeypatch, control, vehicle, name):
    """Perturbed plants, the paper's 5.2 sea, 35 s: C == numpy to 1e-9 == single float run
    (aitsmc-gentle: with the guidance's along-track integral)."""
    spec = load_scenario("trajectory")
    dist = load_disturbances(spec.disturbances)
    seeds = [3, 8, 21]
    cfg = control.with_controller(name)
    plant = perturbed_params(vehicle, seeds, 0.2)
    args = (spec, cfg, plant, vehicle, dist, seeds)
    monkeypatch.setenv(kernels.ENV_BACKEND, "c")
    c = run_scenario(*args, duration_s=35.0).metrics
    monkeypatch.setenv(kernels.ENV_BACKEND, "numpy")
    ref = run_scenario(*args, duration_s=35.0).metrics
    for k in COMPARED:
        np.testing.assert_allclose(c[k], ref[k], rtol=1e-9, atol=1e-12, err_msg=k)
    for i, s in enumerate(seeds):
        one = perturbed_params(vehicle, s, 0.2)
        single = run_scenario(spec, cfg, one, vehicle, dist, s, duration_s=35.0).metrics
        for k in COMPARED:
            assert ref[k][i] == pytest.approx(single[k], rel=1e-9, abs=1e-9), k
    assert len(set(np.round(c["iae_psi"], 9))) == len(seeds)


def test_cli_runs_aitsmc_smooth():
    p = subprocess.run(
        [sys.executable, "-m", "sim_bridge.cli", "scenario", "trajectory", "--controller",
         "aitsmc-smooth", "--json", "--duration", "40"],
        capture_output=True, text=True, timeout=120,
    )
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["controller"] == "aitsmc-smooth"
    assert d["rms_position_error_after_30s"] < 0.2


def test_control_yaml_roundtrip_keeps_the_smooth_section(control):
    again = control_from_mapping(to_mapping(control), "roundtrip")
    assert again.controller.aitsmc_smooth == control.controller.aitsmc_smooth


def test_sideslip_filter_passes_a_clean_signal_and_low_passes_noise(control):
    """The noise-adaptive low-pass: a clean ramp goes through with little lag, white
    noise of the field preset's size (sigma_v / u = 0.05 / 0.6) is cut several-fold."""
    from usv_companion.guidance.tracking import SideslipFilter

    g = control.controller.aitsmc_smooth
    dt, rng = 0.01, np.random.default_rng(7)
    f = SideslipFilter(g.T_beta, g.beta_noise)
    ramp = [0.3 * math.sin(0.5 * k * dt) for k in range(3000)]  # 0.15 rad/s at most
    lag = max(abs(f.step(dt, b) - b) for b in ramp)
    assert lag < 0.01
    f = SideslipFilter(g.T_beta, g.beta_noise)
    sigma = 0.05 / 0.6
    noisy = 0.1 + sigma * rng.standard_normal(6000)
    out = np.array([f.step(dt, b) for b in noisy])[1000:]
    assert abs(out.mean() - 0.1) < 0.02
    assert out.std() < sigma / 3
    off = SideslipFilter(0.0, g.beta_noise)
    assert [off.step(dt, b) for b in noisy[:50]] == list(noisy[:50])


def test_only_the_smooth_pipeline_filters_the_sideslip(control, vehicle):
    from usv_companion.pipeline import ControlPipeline

    assert ControlPipeline(control, vehicle, FLOAT).sideslip.T_beta == 0.0  # eq (47) as printed
    smooth = ControlPipeline(control.with_controller("aitsmc-smooth"), vehicle, FLOAT)
    assert smooth.sideslip.T_beta == control.controller.aitsmc_smooth.T_beta > 0.0


def test_under_field_fidelity_it_tracks_without_the_paper_laws_saturation(control, vehicle):
    """One headless run of paper 5.2 with field sensing and thrusters (seed 5; the `field`
    estimate as measured on the ArduPilot firmware): the paper's AITSMC saturates nearly
    all the time, the smooth one much less (15 %; the firmware gave it 17 %), the gentle
    one (the default on real autopilots) rarely, all tracking within 0.2 m."""
    from sim_bridge.fidelity import load_fidelity
    from usv_companion.config.thrusters import load_thrusters

    spec = load_scenario("trajectory")
    dist = load_disturbances(spec.disturbances)
    fid, thr = load_fidelity("field"), load_thrusters()
    m = {ctl: run_scenario(spec, control.with_controller(ctl), vehicle, vehicle, dist, 5,
                           fidelity=fid, thrusters=thr).metrics
         for ctl in ("aitsmc", "aitsmc-smooth", "aitsmc-gentle")}
    assert m["aitsmc"]["saturation_fraction"] > 0.5
    assert m["aitsmc-smooth"]["saturation_fraction"] < 0.3
    assert m["aitsmc-gentle"]["saturation_fraction"] < 0.06
    tv = {ctl: m[ctl]["thrust_total_variation"] for ctl in m}
    assert tv["aitsmc-gentle"] < 0.5 * tv["aitsmc"]
    assert tv["aitsmc-smooth"] < tv["aitsmc"]
    for ctl in m:
        assert m[ctl]["rms_position_error_after_30s"] < 0.2, ctl


def test_curvature_power_sees_noise_not_the_signals_own_motion():
    """Second differences: white noise gives what the increment gives (2 sigma^2), a
    surface swinging at 1 Hz almost nothing, where its increment reads it as noise."""
    rng = np.random.default_rng(5)
    dt, T, n, sigma = 0.01, 1.0, 3000, 0.01
    noise = rng.normal(0.0, sigma, n)
    swing = 0.1 * np.sin(2 * np.pi * 1.0 * dt * np.arange(n))
    for x, lo, hi in ((noise, 1.6 * sigma ** 2, 2.4 * sigma ** 2), (swing, 0.0, 1e-7)):
        q1 = q2 = 0.0
        seen1, seen2 = [], []
        for k in range(2, n):
            q1 = increment_power(q1, x[k - 1], x[k], dt, T)
            q2 = curvature_power(q2, x[k - 2], x[k - 1], x[k], dt, T)
            seen1.append(q1)
            seen2.append(q2)
        assert lo <= np.mean(seen2[n // 2:]) <= hi  # averaged over 15 s of estimates
        if x is swing:
            assert np.mean(seen1[n // 2:]) > 100 * hi  # the increment widens the layers


@pytest.mark.parametrize("diff", [1, 2])
def test_layers_widen_with_measured_noise_only_above_the_floor(control, vehicle, diff):
    """aitsmc-gentle's heading layer: with sigma_0 above the yaw-rate noise it stays at
    phi; with sigma_0 = 0 the same noise widens it, by either difference."""
    g = replace(control.controller.aitsmc_gentle, noise_diff=diff)
    rng = np.random.default_rng(1)
    r_noise = rng.normal(0.0, 0.002, 500)
    widths = {}
    for floor in (0.0, 0.05):
        gains = replace(g, heading=replace(g.heading, sigma_0=floor))
        ctl = GentleAitsmc(gains, vehicle, FLOAT)
        ref = Reference(0.5, 0.0, 0.0, 0.0, 0.0)
        for r in r_noise:
            ctl.step(0.01, ref, Measurement(0.5, 0.0, float(r), 0.0))
        widths[floor] = ctl.layer[id(ctl.gp)][0]
    assert widths[0.05] == pytest.approx(g.heading.phi)
    assert widths[0.0] > 2.0 * g.heading.phi


def test_a_bad_noise_difference_names_its_key():
    data = load_yaml(config_dir() / "control.yaml")
    data["controller"]["aitsmc_gentle"]["noise_diff"] = 3
    with pytest.raises(ConfigError, match="noise_diff"):
        control_from_mapping(data, "control.yaml")


def test_gentle_keeps_the_paper_advantage_in_both_settings(control, vehicle):
    """The default on real autopilots, in the paper's ideal setting (4 seeds, one batch
    each): at least 90 % of AITSMC's mean advantage over ASMC in 5.1's iae_psi and in
    5.2's position error (the 10 000-seed figures: docs/benchmarks.md)."""
    seeds = [7, 12, 31, 44]
    for scenario, key in (("speed-heading", "iae_psi"),
                          ("trajectory", "rms_position_error_after_30s")):
        spec = load_scenario(scenario)
        dist = load_disturbances(spec.disturbances)
        mean = {ctl: float(np.mean(run_scenario(spec, control.with_controller(ctl), vehicle,
                                                vehicle, dist, seeds).metrics[key]))
                for ctl in ("aitsmc", "asmc", "aitsmc-gentle")}
        kept = (mean["asmc"] - mean["aitsmc-gentle"]) / (mean["asmc"] - mean["aitsmc"])
        assert kept >= 0.9, (scenario, mean)
