"""Monte Carlo campaigns (issue 7): parameter draws, batch = single, executors agree, CLI."""

from __future__ import annotations

import csv
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from sim_bridge.campaign.runner import CampaignSpec, batches, preset_for, run_one
from sim_bridge.campaign.uncertainty import (
    N_FACTORS,
    SURGE_DAMPING_FIELDS,
    VEHICLE_FIELDS,
    draw_factors,
    perturbed_params,
)
from sim_bridge.disturbances import load_disturbances
from sim_bridge.plant import Plant
from sim_bridge.scenario import load_scenario
from usv_companion.metrics import METRIC_KEYS

COMPARED = ("iae_u", "iae_psi", "rms_u", "rms_psi", "saturation_fraction",
            "thrust_total_variation")
SMALL = ["--seeds", "4", "--batch-size", "2", "--duration", "2", "--controllers",
         "aitsmc,pid", "--scenario", "speed-heading", "--no-plots"]


def _campaign(control, vehicle, name="speed-heading", fraction=0.0, seeds=(3, 8, 5)):
    spec = load_scenario(name)
    return CampaignSpec(
        scenario=name, spec=spec, controllers=("aitsmc", "pid"), control=control,
        vehicle=vehicle, disturbances=load_disturbances(spec.disturbances), sea_state="paper",
        preset=spec.disturbances, seeds=tuple(seeds), param_uncertainty=fraction,
        duration_s=10.0,
    )


# ------------------------------------------------------------------ parameter draws
def test_draws_are_reproducible_within_bounds_and_differ_across_seeds(vehicle):
    f = 0.3
    a = np.stack([draw_factors(s, f, vehicle) for s in range(200)])
    b = np.stack([draw_factors(s, f, vehicle) for s in range(200)])
    assert a.shape == (200, N_FACTORS)
    assert np.array_equal(a, b)
    assert np.all(a >= 1.0 - f) and np.all(a <= 1.0 + f)
    assert len({tuple(row) for row in a}) == 200
    # uniform over the whole band, not a corner of it
    assert a.min() < 1.0 - 0.9 * f and a.max() > 1.0 + 0.9 * f
    assert abs(a.mean() - 1.0) < 0.02


def test_perturbed_params_scale_every_coefficient(vehicle):
    seeds = [0, 1, 2, 3]
    vp = perturbed_params(vehicle, seeds, 0.3)
    table = np.stack([draw_factors(s, 0.3, vehicle) for s in seeds])
    for j, k in enumerate(VEHICLE_FIELDS):
        assert np.shape(getattr(vp, k)) == (4,)
        assert np.allclose(getattr(vp, k), getattr(vehicle, k) * table[:, j])
    for j, k in enumerate(SURGE_DAMPING_FIELDS, start=len(VEHICLE_FIELDS)):
        assert np.allclose(getattr(vp.surge_damping, k), getattr(vehicle.surge_damping, k)
                           * table[:, j])
    single = perturbed_params(vehicle, 2, 0.3)
    assert isinstance(single.m, float) and single.m == vp.m[2]
    assert perturbed_params(vehicle, seeds, 0.0) is vehicle
    assert vp.B == vehicle.B and vp.thrust_max == vehicle.thrust_max  # geometry untouched


def test_large_fractions_keep_the_mass_matrix_physical(vehicle):
    for s in range(100):
        vp = perturbed_params(vehicle, s, 0.9)
        off = 0.5 * (vp.m23 + vp.m32)
        assert vp.m11 > 0 and vp.m22 * vp.m33 - off * off > 0


def test_parameter_stream_leaves_the_disturbances_alone(vehicle):
    dist = load_disturbances("paper-5.1")
    a = Plant(vehicle, dist, [7, 9])
    b = Plant(perturbed_params(vehicle, [7, 9], 0.5), dist, [7, 9])
    for t in np.arange(0.0, 20.0, 0.05):
        assert all(np.array_equal(x, y) for x, y in zip(a.noise.at(t), b.noise.at(t)))


# ------------------------------------------------------------------ batch = single
@pytest.mark.parametrize("fraction", [0.0, 0.3])
@pytest.mark.parametrize("name", ["speed-heading", "trajectory"])
def test_vehicle_in_a_batch_equals_single_run(control, vehicle, name, fraction):
    c = _campaign(control, vehicle, name, fraction)
    for ctl in c.controllers:
        batch = run_one(c, ctl, list(c.seeds)).metrics
        for i, s in enumerate(c.seeds):
            single = run_one(c, ctl, s).metrics
            for k in COMPARED:
                assert batch[k][i] == pytest.approx(single[k], rel=1e-9, abs=1e-9), (ctl, k)


def test_param_uncertainty_changes_the_runs(control, vehicle):
    nominal = run_one(_campaign(control, vehicle), "aitsmc", [3, 8]).metrics
    perturbed = run_one(_campaign(control, vehicle, fraction=0.3), "aitsmc", [3, 8]).metrics
    assert not np.allclose(nominal["iae_u"], perturbed["iae_u"], rtol=1e-6)


def test_batches_cut_is_independent_of_workers():
    assert batches(list(range(5)), 2) == [(0, 1), (2, 3), (4,)]
    assert preset_for("paper", load_scenario("trajectory")) == "paper-5.2"
    assert preset_for("paper", load_scenario("speed-heading")) == "paper-5.1"
    assert preset_for("rough", load_scenario("trajectory")) == "rough"


# ------------------------------------------------------------------ CLI
def _cli(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "sim_bridge.cli", "campaign", *args], capture_output=True,
        text=True, timeout=300, cwd=cwd,
    )


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _results(out: Path) -> list[tuple[str, ...]]:
    """runs.csv without wall_time_s (the only field that may differ between executors)."""
    return [tuple(v for k, v in r.items() if k != "wall_time_s") for r in _rows(out / "runs.csv")]


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    p = _cli(*SMALL, "--out", str(out), "--param-uncertainty", "0.2")
    assert p.returncode == 0, p.stderr
    return out, p


def test_csvs_have_one_row_per_controller_and_seed(local_run):
    out, p = local_run
    rows = _rows(out / "runs.csv")
    assert [(r["controller"], r["seed"]) for r in rows] == [
        (c, str(s)) for c in ("aitsmc", "pid") for s in range(4)
    ]
    assert set(METRIC_KEYS) <= set(rows[0])
    assert all(r["scenario"] == "speed-heading" and r["disturbances"] == "paper-5.1"
               and r["param_uncertainty"] == "0.2" and float(r["iae_u"]) > 0 for r in rows)
    assert all(r["rms_position_error_after_30s"] == "" for r in rows)  # n/a on speed-heading
    summary = _rows(out / "summary.csv")
    keys = {(r["controller"], r["metric"]) for r in summary}
    assert ("pid", "iae_psi") in keys and ("aitsmc", "overshoot_u") in keys
    assert ("aitsmc", "rms_position_error_after_30s") not in keys
    # the statistics are those of the runs
    for r in summary:
        x = np.array([float(q[r["metric"]]) for q in rows if q["controller"] == r["controller"]])
        assert int(r["n"]) == 4
        assert float(r["mean"]) == pytest.approx(x.mean())
        assert float(r["median"]) == pytest.approx(np.median(x))
        assert float(r["p95"]) == pytest.approx(np.percentile(x, 95))
    assert "iae_u" in p.stdout and "p95" in p.stdout and "pid" in p.stdout


def test_workers_give_exactly_the_local_results(local_run, tmp_path):
    out, _ = local_run
    p = _cli(*SMALL, "--out", str(tmp_path), "--param-uncertainty", "0.2", "--workers", "2")
    assert p.returncode == 0, p.stderr
    assert "2 processes" in p.stdout
    assert _results(tmp_path) == _results(out)


def test_dask_cluster_gives_exactly_the_local_results(local_run, tmp_path):
    distributed = pytest.importorskip("distributed")
    out, _ = local_run
    cluster = distributed.LocalCluster(
        host="127.0.0.1", n_workers=2, threads_per_worker=1, processes=True,
        dashboard_address=None,
    )
    try:
        p = _cli(*SMALL, "--out", str(tmp_path), "--param-uncertainty", "0.2",
                 "--dask", cluster.scheduler_address)
    finally:
        cluster.close()
    assert p.returncode == 0, p.stderr
    assert "dask tcp://127.0.0.1" in p.stdout
    assert _results(tmp_path) == _results(out)


def test_same_seeds_same_results_and_other_seeds_differ(local_run, tmp_path):
    out, _ = local_run
    p = _cli(*SMALL, "--out", str(tmp_path), "--param-uncertainty", "0.2", "--seed-base", "1")
    assert p.returncode == 0, p.stderr
    mine = {(r[0], r[1]): r for r in _results(tmp_path)}
    ref = {(r[0], r[1]): r for r in _results(out)}
    for ctl in ("aitsmc", "pid"):
        for seed in ("1", "2", "3"):  # in both campaigns, in other batch positions
            assert mine[(ctl, seed)] == ref[(ctl, seed)]
        assert mine[(ctl, "4")] != ref[(ctl, "3")]


@pytest.mark.parametrize(
    "args, option",
    [
        (["--controllers", "aitsmc,lqr"], "--controllers"),
        (["--scenario", "docking"], "--scenario"),
        (["--sea-state", "stormy"], "--sea-state"),
        (["--seeds", "0"], "--seeds"),
        (["--param-uncertainty", "0.95"], "--param-uncertainty"),
        (["--param-uncertainty", "-0.1"], "--param-uncertainty"),
        (["--workers", "0"], "--workers"),
        (["--batch-size", "0"], "--batch-size"),
        (["--duration", "0"], "--duration"),
        (["--dask", "127.0.0.1"], "--dask"),
    ],
)
def test_cli_errors_exit_2_with_one_line_naming_the_option(args, option, tmp_path):
    p = _cli(*args, "--out", str(tmp_path / "x"))
    assert p.returncode == 2
    assert len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert option in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "x").exists()


def _without(module: str, *args: str) -> subprocess.CompletedProcess[str]:
    code = (
        f"import sys; sys.modules[{module!r}] = None\n"
        "from sim_bridge.cli import main\n"
        f"raise SystemExit(main({['campaign', *args]!r}))"
    )
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300)


def test_dask_missing_says_how_to_install_and_exits_2(tmp_path):
    p = _without("distributed", "--dask", "tcp://127.0.0.1:1", "--out", str(tmp_path))
    assert p.returncode == 2
    assert "pip install 'usv-companion[dask]'" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1


def test_plots_written_with_matplotlib(tmp_path):
    pytest.importorskip("matplotlib")
    args = [a for a in SMALL if a != "--no-plots"]
    p = _cli(*args, "--out", str(tmp_path))
    assert p.returncode == 0, p.stderr
    for name in ("metrics.png", "worst_runs.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "worst pid run: seed" in p.stdout


def test_without_matplotlib_skips_plots_and_exits_0(tmp_path):
    args = [a for a in SMALL if a != "--no-plots"]
    p = _without("matplotlib", *args, "--out", str(tmp_path))
    assert p.returncode == 0, p.stderr
    assert "pip install 'usv-companion[plot]'" in p.stderr
    assert (tmp_path / "runs.csv").exists() and not (tmp_path / "metrics.png").exists()


def test_progress_bar_on_request(tmp_path):
    p = _cli(*SMALL, "--out", str(tmp_path), "--progress")
    assert p.returncode == 0, p.stderr
    assert "campaign [" in p.stderr and "4/4 batches" in p.stderr and "8/8 runs" in p.stderr
    quiet = _cli(*SMALL, "--out", str(tmp_path))
    assert "campaign [" not in quiet.stderr  # stderr is a pipe here, not a TTY


def test_rough_sea_state_is_rougher_than_the_paper(vehicle):
    paper, rough = load_disturbances("paper-5.1"), load_disturbances("rough")
    assert rough.wind.V_w > paper.wind.V_w
    assert rough.waves.sigma_w_F1 > paper.waves.sigma_w_F1
    assert replace(rough.current) == paper.current
