"""Speed of Monte Carlo campaigns (issue 7): 1000 runs of the 200 s trajectory scenario.

Target: `usv-sim campaign --scenario trajectory --controllers aitsmc --seeds 1000
--workers 2` finishes in <= 20 s on the 2-core machine. Measured on the real command
(a subprocess, whole-process wall clock, so start-up and the two spawned workers count)
and on its own report of the campaign loop, with the CPU seconds of all its processes
(user + system, `RUSAGE_CHILDREN`): on a loaded machine the wall clock grows with the
other jobs' share of the two cores, the CPU time much less. The rate is compared with the scalar
single-run rate (one FLOAT vehicle, `run_scenario` with an int seed, 200 s = 20 000
steps), measured in this process.

The machine is shared and noisy: every number is a median over repeats (min-max
shown), with the load average at start and end.

    python bench/bench_campaign.py                 # 3 repeats (a few minutes)
    python bench/bench_campaign.py --quick         # 100 seeds, 1 repeat (smoke, not for quoting)
    python bench/bench_campaign.py --json out.json # also write the raw numbers
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from _common import stats, usv_sim_cmd  # noqa: E402  (bench/ is on sys.path)

from sim_bridge.disturbances import load_disturbances
from sim_bridge.scenario import load_scenario, run_scenario
from usv_companion.config.control import load_control
from usv_companion.config.vehicle import load_vehicle

REPO = Path(__file__).resolve().parents[1]
SCENARIO = "trajectory"
CONTROLLER = "aitsmc"
SEEDS = 1000
QUICK_SEEDS = 100
WORKERS = 2
BATCH_SIZE = 500
TARGET_S = 20.0
LOOP_RE = re.compile(r"\(([\d,]+) vehicle-steps\) in ([\d.]+) s")


def scalar_rate(repeats: int) -> dict[str, Any]:
    """One FLOAT vehicle, the full 200 s trajectory run: steps per second of the loop."""
    spec = load_scenario(SCENARIO)
    cfg = load_control().with_controller(CONTROLLER)
    vp = load_vehicle()
    dist = load_disturbances(spec.disturbances)
    steps = int(round(spec.duration_s / spec.dt))
    walls = [run_scenario(spec, cfg, vp, vp, dist, 0).metrics["wall_time_s"]
             for _ in range(repeats)]
    return {"steps": steps, "wall_s": stats(walls),
            "steps_per_s": stats([steps / w for w in walls])}


def campaign_command(seeds: int, workers: int, out: Path) -> list[str]:
    return [
        *usv_sim_cmd(), "campaign", "--scenario", SCENARIO, "--controllers", CONTROLLER,
        "--seeds", str(seeds), "--workers", str(workers), "--batch-size", str(BATCH_SIZE),
        "--no-plots", "--out", str(out),
    ]


def bench_campaign(seeds: int, workers: int, repeats: int) -> dict[str, Any]:
    """Whole-process wall and the campaign's own loop wall, per repeat."""
    procs, loops, cpus = [], [], []
    vsteps = 0
    with tempfile.TemporaryDirectory() as tmp:
        cmd = campaign_command(seeds, workers, Path(tmp))
        for _ in range(repeats):
            ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            out = subprocess.run(cmd, capture_output=True, text=True, check=True, cwd=REPO)
            procs.append(time.perf_counter() - t0)
            ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpus.append(ru1.ru_utime - ru0.ru_utime + ru1.ru_stime - ru0.ru_stime)
            m = LOOP_RE.search(out.stdout)
            if m is None:
                raise RuntimeError(f"unexpected campaign output: {out.stdout[:500]}")
            vsteps = int(m.group(1).replace(",", ""))
            loops.append(float(m.group(2)))
    shown = ["usv-sim", *cmd[len(usv_sim_cmd()):]]
    shown[shown.index("--out") + 1] = "DIR"
    return {
        "command": " ".join(shown), "seeds": seeds, "workers": workers,
        "vehicle_steps": vsteps, "process_s": stats(procs), "loop_s": stats(loops),
        "cpu_s": stats(cpus),
        "vehicle_steps_per_s": stats([vsteps / p for p in procs]),
    }


def markdown(res: dict[str, Any]) -> str:
    sc = res["scalar"]
    scalar = sc["steps_per_s"]["median"]
    lines = [
        f"Machine: nproc {res['nproc']}, load average {res['load_start']:.2f} at start, "
        f"{res['load_end']:.2f} at end; Python {res['python']}. Mode: {res['mode']}.",
        "",
        f"Scalar reference: one FLOAT vehicle, `{SCENARIO}` 200 s ({sc['steps']} steps), loop "
        f"{sc['wall_s']['median']:.2f} s (min-max {sc['wall_s']['min']:.2f}-"
        f"{sc['wall_s']['max']:.2f}) = {scalar:,.0f} steps/s.",
        "",
        "| command | runs | workers | process s (min-max) | campaign loop s | CPU s (all "
        "processes) | vehicle-steps / s | x scalar | <= 20 s? |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for c in res["campaigns"]:
        p, lo = c["process_s"], c["loop_s"]
        rate = c["vehicle_steps_per_s"]["median"]
        ok = "yes" if p["median"] <= TARGET_S else "**no**"
        lines.append(
            f"| `{c['command']}` | {c['seeds']} | {c['workers']} | {p['median']:.1f} "
            f"({p['min']:.1f}-{p['max']:.1f}) | {lo['median']:.1f} | "
            f"{c['cpu_s']['median']:.1f} | {rate:,.0f} | "
            f"{rate / scalar:.1f}x | {ok if c['seeds'] == SEEDS else 'n/a'} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help=f"{QUICK_SEEDS} seeds, 1 repeat")
    p.add_argument("--repeats", type=int, help="repeats per measurement (default 3)")
    p.add_argument("--single-worker", action="store_true", help="also run with --workers 1")
    p.add_argument("--json", metavar="PATH", help="also write the raw numbers as JSON")
    a = p.parse_args(argv)
    repeats = a.repeats or (1 if a.quick else 3)
    seeds = QUICK_SEEDS if a.quick else SEEDS
    res: dict[str, Any] = {
        "mode": ("quick" if a.quick else "full") + f", {repeats} repeats",
        "nproc": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "python": sys.version.split()[0], "load_start": os.getloadavg()[0],
    }
    res["scalar"] = scalar_rate(repeats)
    res["campaigns"] = [bench_campaign(seeds, WORKERS, repeats)]
    if a.single_worker:
        res["campaigns"].append(bench_campaign(seeds, 1, repeats))
    res["load_end"] = os.getloadavg()[0]
    print(markdown(res))
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
