"""The paper's experiments, headless (issue 2 'must show'), and the CLI contract."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from sim_bridge.disturbances import load_disturbances
from sim_bridge.scenario import load_scenario, run_scenario


def _run(control, vehicle, name, ctl, seed, preset=None, record=False):
    spec = load_scenario(name)
    dist = load_disturbances(preset or spec.disturbances)
    return run_scenario(spec, control.with_controller(ctl), vehicle, vehicle, dist, seed,
                        record=record)


def test_5_1_aitsmc_beats_asmc_mean_over_seeds(control, vehicle):
    a = [_run(control, vehicle, "speed-heading", "aitsmc", s).metrics for s in range(10)]
    b = [_run(control, vehicle, "speed-heading", "asmc", s).metrics for s in range(10)]
    for key in ("iae_u", "iae_psi"):
        assert np.mean([m[key] for m in a]) < np.mean([m[key] for m in b]), key


def test_5_1_calm_no_overshoot_and_heading_converges(control, vehicle):
    r = _run(control, vehicle, "speed-heading", "aitsmc", 0, "calm", record=True)
    assert r.metrics["overshoot_u"] < 0.01 * 0.7
    t, e_psi = r.trace["t"], r.trace["e_psi"]
    assert np.max(np.abs(e_psi[t >= 10.0])) < 0.02


@pytest.mark.parametrize("seed", range(5))
def test_5_2_tracking_accuracy(control, vehicle, seed):
    m = _run(control, vehicle, "trajectory", "aitsmc", seed).metrics
    assert m["rms_position_error_after_30s"] <= 0.25
    assert m["max_position_error_after_30s"] <= 1.0


def _cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "sim_bridge.cli", *args], capture_output=True, text=True,
        timeout=120,
    )


def test_json_is_deterministic_per_seed_and_differs_across_seeds():
    outs = []
    for seed in (3, 3, 4):
        p = _cli("scenario", "speed-heading", "--json", "--seed", str(seed), "--duration", "5")
        assert p.returncode == 0, p.stderr
        lines = p.stdout.strip().splitlines()
        assert len(lines) == 1
        d = json.loads(lines[0])
        for key in ("scenario", "controller", "seed", "disturbances", "duration_s", "iae_u",
                    "iae_psi", "rms_u", "rms_psi", "overshoot_u", "saturation_fraction",
                    "rms_position_error_after_30s", "max_position_error_after_30s",
                    "thrust_total_variation", "wall_time_s"):
            assert key in d
        d.pop("wall_time_s")
        outs.append(json.dumps(d, sort_keys=True))
    assert outs[0] == outs[1]
    assert outs[0] != outs[2]


@pytest.mark.parametrize(
    "args, needle",
    [
        (["scenario", "nope"], "unknown scenario"),
        (["scenario", "trajectory", "--controller", "lqr"], "unknown controller"),
        (["scenario", "trajectory", "--disturbances", "stormy"], "unknown disturbance preset"),
    ],
)
def test_cli_bad_names_one_line_exit_2(args, needle):
    p = _cli(*args)
    assert p.returncode == 2
    assert needle in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
    assert "Traceback" not in p.stderr


@pytest.mark.parametrize(
    "edit, key",
    [
        (("  m: 30.0", "  m: -30.0"), "vehicle.m"),
        (("  I_z: 4.1           # yaw", "  I_z: abc  # yaw"), "vehicle.I_z"),
    ],
)
def test_cli_bad_vehicle_yaml_names_key(tmp_path, edit, key):
    from usv_companion.config.loader import config_dir

    text = (config_dir() / "vehicle.yaml").read_text()
    assert edit[0] in text
    bad = tmp_path / "v.yaml"
    bad.write_text(text.replace(edit[0], edit[1], 1))
    p = _cli("scenario", "speed-heading", "--duration", "1", "--vehicle", str(bad))
    assert p.returncode == 2 and key in p.stderr and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize(
    "old, new, key",
    [
        ("      q: 3                # q_u", "      q: 4                # q_u", "surge.q"),
        ("      p: 5                # p_u, odd", "      p: 3  # p_u", "surge.p"),
        ("      p: 5                # p_u, odd", "      p: 7.5", "surge.p"),
        ("  k_U: 0.1", "  k_U: -0.1", "guidance.k_U"),
        ("  Delta_L: 1.0", "  Delta_Lx: 1.0", "guidance.Delta_Lx"),
    ],
)
def test_cli_bad_control_yaml_names_key(tmp_path, old, new, key):
    from usv_companion.config.loader import config_dir

    text = (config_dir() / "control.yaml").read_text()
    assert old in text
    bad = tmp_path / "c.yaml"
    bad.write_text(text.replace(old, new, 1))
    p = _cli("scenario", "speed-heading", "--duration", "1", "--control", str(bad))
    assert p.returncode == 2, p.stderr
    assert key in p.stderr and "Traceback" not in p.stderr


def test_cli_unreadable_and_invalid_yaml(tmp_path):
    p = _cli("scenario", "speed-heading", "--vehicle", str(tmp_path / "missing.yaml"))
    assert p.returncode == 2 and "cannot read" in p.stderr
    bad = tmp_path / "bad.yaml"
    bad.write_text("vehicle: [unclosed\n")
    p = _cli("scenario", "speed-heading", "--vehicle", str(bad))
    assert p.returncode == 2 and "invalid YAML" in p.stderr


def test_plot_writes_png(tmp_path):
    pytest.importorskip("matplotlib")
    out = tmp_path / "f.png"
    p = _cli("scenario", "trajectory", "--duration", "20", "--plot", str(out), "--compare")
    assert p.returncode == 0, p.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plot_without_matplotlib_says_how_to_install(tmp_path):
    code = (
        "import sys; sys.modules['matplotlib'] = None\n"
        "from sim_bridge.cli import main\n"
        f"raise SystemExit(main(['scenario','speed-heading','--plot',r'{tmp_path / 'x.png'}']))"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    assert "pip install 'usv-companion[plot]'" in p.stderr
