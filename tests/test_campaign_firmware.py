"""`usv-sim campaign --firmware`: seeds through the real ArduPilot Rover firmware, the
physics and the companion as separate processes (issue 17). Needs $USV_ARDUROVER."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

from firmware_support import firmware_binary, run_session  # noqa: F401 - the fixture

from usv_companion.config.loader import config_dir

SHORT_ITEMS = 31  # home + 15 (speed, waypoint) pairs of the 5.2 demo: about 30 s of path
WALL_BOUND_S = 900.0  # two runs one after the other on a loaded 2-core machine


def _short_mission(tmp: Path) -> Path:
    lines = (config_dir() / "missions" / "paper-5.2.waypoints").read_text().splitlines()
    out = tmp / "short.waypoints"
    out.write_text("\n".join(lines[: 1 + SHORT_ITEMS]) + "\n")
    return out


def test_two_seeds_on_the_firmware_give_the_campaign_tables(firmware_binary, tmp_path):  # noqa: F811
    out = tmp_path / "out"
    truth = tmp_path / "truth"
    cmd = [sys.executable, "-m", "sim_bridge.cli", "campaign", "--firmware",
           str(firmware_binary), "--controllers", "aitsmc", "--seeds", "2", "--seed-base", "3",
           "--workers", "1", "--speedup", "10", "--fidelity", "field", "--mission",
           str(_short_mission(tmp_path)), "--out", str(out), "--keep-truth", str(truth)]
    r = run_session(cmd, WALL_BOUND_S)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert "failed:" not in r.stdout
    assert "pwm_end_fraction" in r.stdout and "pwm_change_per_100ms_us" in r.stdout
    with open(out / "runs.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [(row["controller"], row["seed"]) for row in rows] == [("aitsmc", "3"), ("aitsmc", "4")]
    for row in rows:
        assert 0.0 <= float(row["pwm_end_fraction"]) <= 1.0
        assert float(row["energy_wh"]) > 0.0
        assert float(row["iae_u"]) > 0.0
    # each run's truth log kept: the boat moved, on its own seed's sea
    logs = sorted(truth.glob("*.csv"))
    assert [p.name for p in logs] == ["aitsmc-seed3.csv", "aitsmc-seed4.csv"]
    last = []
    for p in logs:
        with open(p, newline="") as fh:
            rows = list(csv.DictReader(fh))
        assert float(rows[-1]["t_boat"]) > 20.0
        last.append((rows[-1]["north"], rows[-1]["east"]))
    assert last[0] != last[1]


def test_firmware_options_are_checked_before_any_run(tmp_path):
    base = [sys.executable, "-m", "sim_bridge.cli", "campaign", "--out", str(tmp_path)]
    for extra, needle in ((["--speedup", "5"], "--speedup: needs --firmware"),
                          (["--firmware", "/no/such/ardurover", "--duration", "10"],
                           "--duration: not with --firmware"),
                          (["--firmware", "/no/such/ardurover", "--scenario", "speed-heading"],
                           "--scenario: the firmware flies the trajectory demo only")):
        r = subprocess.run([*base, *extra], capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and needle in r.stderr, r.stderr
    r = subprocess.run([*base, "--firmware", "/no/such/ardurover", "--seeds", "1"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "/no/such/ardurover: no such file" in r.stderr, r.stderr
