"""Speed of the core library (issue 2): one vehicle, a batch, and one full 200 s run.

Everything is measured on the project's real code: `sim_bridge.scenario.run_scenario`
on the `trajectory` scenario with the `paper-5.2` disturbances and the AITSMC controller
(what `usv-sim scenario trajectory` runs), and the `usv-sim` command itself.

1. One vehicle (FLOAT backend): wall of the closed loop / steps, and a breakdown
   (plant.step, pipeline.step_trajectory, ...) timed *inside* that loop by wrapping the
   real methods with a clock (separate runs, so the headline number carries no overhead).
2. A batch (a list of seeds): microseconds per vehicle-step and vehicle-steps per
   second, each batch size in its own child process (clean peak RSS), on each batch
   backend (`USV_SIM_KERNEL`: `c`, the model traced into C loops, the default where a
   compiler exists; `numpy`, the array expressions), and once more without
   OPENBLAS_CORETYPE / OPENBLAS_L2_SIZE when they are set.
3. `usv-sim scenario trajectory --json`: its `wall_time_s` and the whole process time.

The machine is shared and noisy: every number is a median over repeats (min-max shown),
each section notes a fixed pure-Python "reference loop" timed alongside (how fast the
machine was at that moment), and the header carries a fingerprint of the code measured.

    python bench/bench_core.py            # full run, a few minutes on 2 cores
    python bench/bench_core.py --quick    # smoke run (short, fewer repeats: not for quoting)
    python bench/bench_core.py --json     # one JSON object instead of the tables
    python bench/bench_core.py --json out.json   # the tables, and the JSON written to a file
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from _common import stats, usv_sim_cmd  # noqa: E402  (bench/ is on sys.path)

from sim_bridge import kernels
from sim_bridge.batch_tick import CompiledTick
from sim_bridge.disturbances import HeldNoise, load_disturbances
from sim_bridge.plant import Plant
from sim_bridge.scenario import load_scenario, run_scenario
from usv_companion.config.control import load_control
from usv_companion.config.vehicle import load_vehicle

REPO = Path(__file__).resolve().parents[1]
SCENARIO = "trajectory"
PRESET = "paper-5.2"
CONTROLLER = "aitsmc"
OPENBLAS_VARS = ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE")
TARGET_RUN_S = 2.0
TARGET_VEH_STEPS_PER_S = 1.0e6
BYTES_PER_VEHICLE_GUESS = 40_000  # generous: noise buffer 10 KB + generators + temporaries


# ------------------------------------------------------------------ instrumentation
REST = "rest of the loop (BoatState, position error, wrappers)"
COMPONENT_ORDER = (
    "plant.step",
    "noise.at (in plant.step)",
    "pipeline.step_trajectory",
    "guidance.step (in step_trajectory)",
    "controller.step (in step_trajectory)",
    "allocator.allocate (in step_trajectory)",
    "trajectory.sample",
    "pipeline.forces",
    "metrics.update",
    "compiled control tick",
    REST,
)


def _component_targets(level: str) -> dict[str, tuple[type, str]]:
    """Methods to time inside the loop: 'top' (disjoint parts of a tick), 'sub', or 'all'."""
    from usv_companion.control.aitsmc import Aitsmc
    from usv_companion.control.allocation import Allocator
    from usv_companion.guidance.tracking import TrajectoryGuidance
    from usv_companion.metrics import MetricsAccumulator
    from usv_companion.pipeline import ControlPipeline
    from usv_companion.trajectory.analytic import LissajousTrajectory

    top = {
        "plant.step": (Plant, "step"),
        "pipeline.step_trajectory": (ControlPipeline, "step_trajectory"),
        "trajectory.sample": (LissajousTrajectory, "sample"),
        "pipeline.forces": (ControlPipeline, "forces"),
        "metrics.update": (MetricsAccumulator, "accumulate"),
        "compiled control tick": (CompiledTick, "step"),
    }
    sub = {
        "noise.at (in plant.step)": (HeldNoise, "at"),
        "guidance.step (in step_trajectory)": (TrajectoryGuidance, "step"),
        "controller.step (in step_trajectory)": (Aitsmc, "step"),
        "allocator.allocate (in step_trajectory)": (Allocator, "allocate"),
    }
    chosen = {"top": top, "sub": sub, "all": {**top, **sub}}[level]
    # Other engineers edit these classes: skip a method that no longer exists.
    return {k: v for k, v in chosen.items() if callable(v[0].__dict__.get(v[1]))}


def _timed(fn: Callable[..., Any], totals: dict[str, float], name: str) -> Callable[..., Any]:
    clock = time.perf_counter

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        t0 = clock()
        out = fn(*args, **kwargs)
        totals[name] += clock() - t0
        return out

    return wrapper


def _rusage_at_first_call(fn: Callable[..., Any], marks: dict[str, Any]) -> Callable[..., Any]:
    """fn, noting getrusage() when it is first called (the start of the closed loop)."""

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        if "first" not in marks:
            marks["first"] = resource.getrusage(resource.RUSAGE_SELF)
        return fn(*args, **kwargs)

    return wrapper


@contextmanager
def instrumented(level: str | None) -> Iterator[dict[str, float]]:
    """Wrap the real methods with a clock for the duration of the block; yield the totals."""
    targets = _component_targets(level) if level else {}
    totals = dict.fromkeys(targets, 0.0)
    saved = []
    for name, (cls, attr) in targets.items():
        saved.append((cls, attr, cls.__dict__[attr]))
        setattr(cls, attr, _timed(cls.__dict__[attr], totals, name))
    try:
        yield totals
    finally:
        for cls, attr, orig in saved:
            setattr(cls, attr, orig)


# ------------------------------------------------------------------ helpers
def _inputs() -> tuple[Any, Any, Any, Any]:
    spec = load_scenario(SCENARIO)
    dist = load_disturbances(PRESET)
    control = load_control().with_controller(CONTROLLER)
    vp = load_vehicle()
    return spec, control, vp, dist


class RunTiming(NamedTuple):
    """One `run_scenario` call: loop wall (as it reports), call wall and CPU, components."""

    loop_s: float
    call_s: float
    cpu_s: float  # this thread's CPU time over the whole call (set-up included)
    components: dict[str, float]


def _one_run(seeds: int | list[int], duration_s: float, level: str | None) -> RunTiming:
    """Run the scenario once, optionally with the methods of `level` timed."""
    spec, control, vp, dist = _inputs()
    with instrumented(level) as totals:
        c0, t0 = time.thread_time(), time.perf_counter()
        res = run_scenario(spec, control, vp, vp, dist, seeds, duration_s=duration_s)
        call, cpu = time.perf_counter() - t0, time.thread_time() - c0
    return RunTiming(float(res.metrics["wall_time_s"]), call, cpu, dict(totals))


def calibration_ms(repeats: int = 5) -> float:
    """Median ms of a fixed pure-Python float loop: a machine-speed reference between runs."""

    def work() -> float:
        x = 0.0
        for i in range(100_000):
            x += math.sin(i * 1e-3) * 1.000001
        return x

    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        work()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def code_fingerprint() -> str:
    """sha256 (12 hex digits) of the project modules this benchmark loaded: the code timed."""
    import hashlib

    files = set()
    for mod in list(sys.modules.values()):
        f = Path(getattr(mod, "__file__", None) or "/").resolve()
        if f.suffix == ".py" and f.is_relative_to(REPO) and f.is_file():
            files.add(f)
    h = hashlib.sha256()
    for f in sorted(files):
        h.update(str(f.relative_to(REPO)).encode() + b"\0" + f.read_bytes())
    return f"{h.hexdigest()[:12]} ({len(files)} files)"


def machine_info() -> dict[str, Any]:
    """nproc, CPU model, Python/numpy versions, numpy SIMD, BLAS env vars, load average."""
    model = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        from numpy._core._multiarray_umath import __cpu_features__

        simd = [k for k in ("AVX2", "AVX512F", "AVX512_SKX", "AVX512_SPR") if __cpu_features__[k]]
    except (ImportError, KeyError):
        simd = []
    return {
        "date_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "nproc": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
        "cpu_model": model,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numpy_simd": simd,
        "openblas_env": {k: os.environ[k] for k in OPENBLAS_VARS if k in os.environ},
        "loadavg_start": list(os.getloadavg()),
        "calibration_ms_start": calibration_ms(),
        "code_start": code_fingerprint(),
    }


# ------------------------------------------------------------------ 1. one vehicle
def bench_single(duration_s: float, repeats: int) -> dict[str, Any]:
    """Closed-loop us/step for one FLOAT vehicle, plus the in-loop breakdown."""
    steps = int(round(duration_s / load_scenario(SCENARIO).dt))
    _one_run(0, min(duration_s, 2.0), None)  # warm imports and caches
    plain: list[float] = []
    plain_cpu: list[float] = []
    inst_total: list[float] = []
    comp: dict[str, list[float]] = {k: [] for k in COMPONENT_ORDER}
    # Interleave plain and instrumented runs so a change in machine load hits all alike.
    refs: list[float] = []
    for _ in range(repeats):
        refs.append(calibration_ms(3))
        run = _one_run(0, duration_s, None)
        plain.append(run.loop_s * 1e6 / steps)
        plain_cpu.append(run.cpu_s * 1e6 / steps)
        loop, _call, _cpu, top = _one_run(0, duration_s, "top")
        inst_total.append(loop * 1e6 / steps)
        comp[REST].append((loop - sum(top.values())) * 1e6 / steps)
        sub = _one_run(0, duration_s, "sub").components
        for k, v in {**top, **sub}.items():
            comp.setdefault(k, []).append(v * 1e6 / steps)
    comp = {k: v for k, v in comp.items() if v}
    return {
        "duration_s": duration_s,
        "steps": steps,
        "closed_loop_us_per_step": stats(plain),
        "closed_loop_cpu_us_per_step": stats(plain_cpu),
        "reference_ms": stats(refs),
        "instrumented_total_us_per_step": stats(inst_total),
        "components_us_per_step": {k: stats(v) for k, v in comp.items()},
    }


# ------------------------------------------------------------------ 2. batch
def batch_child(n: int, duration_s: float, repeats: int) -> dict[str, Any]:
    """In a fresh process: `repeats` batch runs of n vehicles; per-run walls and components."""
    runs = []
    _one_run(0, min(duration_s, 1.0), None)  # warm imports and caches
    original_step = Plant.__dict__["step"]
    for r in range(repeats):
        seeds = list(range(r * n, (r + 1) * n))
        # A scalar run right before each batch run: the speed-up is a ratio of neighbours.
        reference = calibration_ms(3)
        scalar_loop = _one_run(0, duration_s, None).loop_s
        marks: dict[str, Any] = {}
        Plant.step = _rusage_at_first_call(original_step, marks)  # type: ignore[method-assign]
        try:
            loop, call, _cpu, totals = _one_run(seeds, duration_s, "all")
        finally:
            Plant.step = original_step  # type: ignore[method-assign]
        before, after = marks["first"], resource.getrusage(resource.RUSAGE_SELF)
        runs.append(
            {
                "loop_s": loop,
                "scalar_loop_s": scalar_loop,
                "reference_ms": reference,
                "call_s": call,
                "components_s": totals,
                "minor_faults": after.ru_minflt - before.ru_minflt,
                "sys_s": after.ru_stime - before.ru_stime,
                "cpu_s": after.ru_stime - before.ru_stime + after.ru_utime - before.ru_utime,
            }
        )
    maxrss_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return {"n": n, "duration_s": duration_s, "runs": runs, "maxrss_mb": maxrss_kb / 1024.0}


def _mem_available_bytes() -> int | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def bench_batch(
    n: int, duration_s: float, repeats: int, backend: str, env: dict[str, str] | None = None
) -> dict[str, Any]:
    """Run `batch_child` in a subprocess (env as given) and summarise per vehicle-step."""
    env = dict(os.environ if env is None else env)
    env[kernels.ENV_BACKEND] = backend
    spec = load_scenario(SCENARIO)
    steps = int(round(duration_s / spec.dt))
    cmd = [
        sys.executable,
        str(Path(__file__).resolve()),
        "--child-batch",
        str(n),
        "--child-duration",
        str(duration_s),
        "--child-repeats",
        str(repeats),
    ]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True, cwd=REPO)
    raw = json.loads(out.stdout.strip().splitlines()[-1])
    vs = n * steps
    us = [r["loop_s"] * 1e6 / vs for r in raw["runs"]]
    comps: dict[str, list[float]] = {}
    for r in raw["runs"]:
        for k, v in r["components_s"].items():
            comps.setdefault(k, []).append(v * 1e6 / vs)
    return {
        "n": n,
        "backend": backend,
        "duration_s": duration_s,
        "steps": steps,
        "us_per_vehicle_step": stats(us),
        "vehicle_steps_per_s": stats([1e6 / u for u in us]),
        "cpu_us_per_vehicle_step": stats([r["cpu_s"] * 1e6 / vs for r in raw["runs"]]),
        "speedup_vs_scalar": stats([r["scalar_loop_s"] * n / r["loop_s"] for r in raw["runs"]]),
        "loop_s": stats([r["loop_s"] for r in raw["runs"]]),
        "setup_s": stats([r["call_s"] - r["loop_s"] for r in raw["runs"]]),
        "components_us_per_vehicle_step": {k: stats(v) for k, v in comps.items()},
        "minor_faults_per_step": stats([r["minor_faults"] / steps for r in raw["runs"]]),
        "sys_share": stats([r["sys_s"] / r["cpu_s"] for r in raw["runs"]]),
        "reference_ms": stats([r["reference_ms"] for r in raw["runs"]]),
        "maxrss_mb": raw["maxrss_mb"],
    }


# ------------------------------------------------------------------ 3. one 200 s run
def bench_cli(repeats: int) -> dict[str, Any]:
    """`usv-sim scenario trajectory --json`: reported wall_time_s and process wall."""
    cmd = [*usv_sim_cmd(), "scenario", SCENARIO, "--json"]
    walls, procs, cpus = [], [], []
    refs = []
    for _ in range(repeats):
        refs.append(calibration_ms(3))
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        out = subprocess.run(cmd, capture_output=True, text=True, check=True, cwd=REPO)
        procs.append(time.perf_counter() - t0)
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpus.append(r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime)
        walls.append(float(json.loads(out.stdout.strip().splitlines()[-1])["wall_time_s"]))
    return {
        "command": " ".join(["usv-sim", *cmd[-3:]]),
        "wall_time_s": stats(walls),
        "process_s": stats(procs),
        "process_cpu_s": stats(cpus),
        "reference_ms": stats(refs),
        "startup_s": stats([p - w for p, w in zip(procs, walls)]),
    }


# ------------------------------------------------------------------ report
def _fmt(s: dict[str, Any], digits: int = 2) -> tuple[str, str]:
    return f"{s['median']:.{digits}f}", f"{s['min']:.{digits}f}-{s['max']:.{digits}f}"


def markdown(res: dict[str, Any]) -> str:
    """The results as Markdown tables."""
    m, single, cli = res["machine"], res["single"], res["cli"]
    code = m["code_start"]
    if res["code_end"] != code:
        code += f", CHANGED during the run to {res['code_end']}"
    lines = [
        f"Machine: {m['cpu_model']}, nproc {m['nproc']}, Python {m['python']}, "
        f"numpy {m['numpy']} (SIMD {', '.join(m['numpy_simd']) or 'n/a'}), "
        f"OpenBLAS env {m['openblas_env'] or 'not set'}, "
        f"load average {m['loadavg_start'][0]:.2f} at start, {res['loadavg_end'][0]:.2f} at end;"
        f" reference loop (a fixed pure-Python loop, lower = faster machine at that moment) "
        f"{m['calibration_ms_start']:.1f} ms at start, {res['calibration_ms_end']:.1f} ms at end;"
        f" {m['date_utc']}. Code (sha256 of the project modules loaded): {code}."
        f" Mode: {res['mode']}.",
        "",
        f"One vehicle, FLOAT backend, `run_scenario` `{SCENARIO}` / `{PRESET}` / {CONTROLLER}, "
        f"{single['duration_s']:g} s ({single['steps']} steps), median of "
        f"{single['closed_loop_us_per_step']['n']} runs (reference loop "
        f"{single['reference_ms']['median']:.1f} ms):",
        "",
        "| per closed-loop step | median us | min-max us |",
        "|---|---:|---:|",
    ]
    med, rng = _fmt(single["closed_loop_us_per_step"])
    lines.append(f"| **closed loop (uninstrumented)** | **{med}** | {rng} |")
    med, rng = _fmt(single["closed_loop_cpu_us_per_step"])
    lines.append(f"| closed loop, CPU time of the same runs (incl. < 1% set-up) | {med} | {rng} |")
    med, rng = _fmt(single["instrumented_total_us_per_step"])
    lines.append(f"| closed loop, instrumented run (breakdown below) | {med} | {rng} |")
    for k, s in single["components_us_per_step"].items():
        med, rng = _fmt(s)
        lines.append(f"| {k} | {med} | {rng} |")
    scalar_us = single["closed_loop_us_per_step"]["median"]
    lines += [
        f"| = vehicle-steps per second | {1e6 / scalar_us:,.0f} | |",
        "",
        "Batch, by backend (`USV_SIM_KERNEL`), `run_scenario` with a list of N seeds,"
        " loop wall / (N x steps),"
        f" median of {res['batch'][0]['us_per_vehicle_step']['n'] if res['batch'] else 0} runs"
        " per size (each size in its own process; the speed-up divides by a one-vehicle FLOAT"
        " run of the same duration made just before each batch run; component columns in"
        " us / vehicle-step; page faults and the kernel's share of CPU time count the loop only):",
        "",
        "| backend | N | duration | us / vehicle-step (min-max) | vehicle-steps / s | CPU us / "
        "vehicle-step | speed-up vs 1 "
        "FLOAT vehicle | plant.step | noise.at | step_trajectory | metrics | compiled tick "
        "| setup s | page faults / step | sys share of CPU | peak RSS MB | reference loop ms |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    rows = [(b, "") for b in res["batch"]]
    rows += [(b, " (OPENBLAS vars unset)") for b in res.get("batch_openblas_unset", [])]
    for b, label in rows:
        med, rng = _fmt(b["us_per_vehicle_step"], 3)
        c = b["components_us_per_vehicle_step"]

        def cm(key: str, c: dict[str, Any] = c) -> str:
            return f"{c[key]['median']:.3f}" if key in c else "n/a"

        lines.append(
            f"| {b.get('backend', 'numpy')} | {b['n']}{label} | {b['duration_s']:g} s | "
            f"{med} ({rng}) | "
            f"{b['vehicle_steps_per_s']['median']:,.0f} | "
            f"{b['cpu_us_per_vehicle_step']['median']:.3f} | "
            f"{b['speedup_vs_scalar']['median']:.1f}x | {cm('plant.step')} | "
            f"{cm('noise.at (in plant.step)')} | {cm('pipeline.step_trajectory')} | "
            f"{cm('metrics.update')} | {cm('compiled control tick')} | "
            f"{b['setup_s']['median']:.2f} | "
            f"{b['minor_faults_per_step']['median']:.0f} | {b['sys_share']['median']:.0%} | "
            f"{b['maxrss_mb']:.0f} | {b['reference_ms']['median']:.1f} |"
        )
    for note in res.get("batch_skipped", []):
        lines.append(f"| {note} |" + " |" * 16)
    lines += [
        "",
        f"One full run, `{cli['command']}`, median of {cli['wall_time_s']['n']} (reference loop "
        f"{cli['reference_ms']['median']:.1f} ms):",
        "",
        "| | median s | min-max s |",
        "|---|---:|---:|",
    ]
    for label, key in (
        ("`wall_time_s` (loop, as reported)", "wall_time_s"),
        ("whole process (perf_counter around subprocess)", "process_s"),
        ("whole process, CPU time (user + sys)", "process_cpu_s"),
        ("process wall - `wall_time_s` (start-up, config, set-up)", "startup_s"),
    ):
        med, rng = _fmt(cli[key])
        lines.append(f"| {label} | {med} | {rng} |")
    lines += ["", "| target | measured | met? |", "|---|---|---|"]
    for t in res["targets"]:
        lines.append(f"| {t['target']} | {t['measured']} | {'yes' if t['met'] else '**no**'} |")
    return "\n".join(lines)


def targets(res: dict[str, Any]) -> list[dict[str, Any]]:
    """The issue's two targets, judged on the medians."""
    cli = res["cli"]
    proc, wall = cli["process_s"]["median"], cli["wall_time_s"]["median"]
    out = [
        {
            "target": f"one 200 s `{SCENARIO}` run <= {TARGET_RUN_S:g} s",
            "measured": f"process {proc:.2f} s (loop {wall:.2f} s)",
            "met": proc <= TARGET_RUN_S,
        },
        {
            "target": "(same, on CPU time: leaves out waiting for a core)",
            "measured": f"process CPU {cli['process_cpu_s']['median']:.2f} s",
            "met": cli["process_cpu_s"]["median"] <= TARGET_RUN_S,
        },
    ]
    if res["batch"]:
        best = max(res["batch"], key=lambda b: b["vehicle_steps_per_s"]["median"])
        rate = best["vehicle_steps_per_s"]["median"]
        out.append(
            {
                "target": f">= {TARGET_VEH_STEPS_PER_S:,.0f} vehicle-steps/s in a batch",
                "measured": f"best {rate:,.0f} /s (N = {best['n']})",
                "met": rate >= TARGET_VEH_STEPS_PER_S,
            }
        )
        at_1000 = [b for b in res["batch"] if b["n"] == 1000]
        for b in at_1000:
            r = b["vehicle_steps_per_s"]["median"]
            out.append(
                {
                    "target": f"(same, batch of 1000, {b.get('backend', 'numpy')} backend)",
                    "measured": f"{r:,.0f} /s",
                    "met": r >= TARGET_VEH_STEPS_PER_S,
                }
            )
        best_cpu = max(res["batch"], key=lambda b: 1e6 / b["cpu_us_per_vehicle_step"]["median"])
        cpu = 1e6 / best_cpu["cpu_us_per_vehicle_step"]["median"]
        out.append(
            {
                "target": "(same, on CPU time: leaves out waiting for a core)",
                "measured": f"best {cpu:,.0f} /s (N = {best_cpu['n']})",
                "met": cpu >= TARGET_VEH_STEPS_PER_S,
            }
        )
    return out


def main(argv: list[str] | None = None) -> int:
    """Parse the options, run the three benchmarks, print the tables (or JSON)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="short smoke run (not for quoting)")
    p.add_argument(
        "--json",
        nargs="?",
        const="-",
        metavar="PATH",
        help="print one JSON object instead of the tables, or write it to PATH",
    )
    p.add_argument("--repeats", type=int, help="repeats per measurement (default 5, quick 3)")
    p.add_argument(
        "--sizes", type=int, nargs="+", help="C batch sizes (default 500 1000 5000 10000 20000)"
    )
    p.add_argument(
        "--numpy-sizes", type=int, nargs="*", help="numpy batch sizes (default 1000 5000)"
    )
    p.add_argument("--batch-duration", type=float, help="simulated s per batch run (default 10)")
    p.add_argument("--child-batch", type=int, help=argparse.SUPPRESS)
    p.add_argument("--child-duration", type=float, help=argparse.SUPPRESS)
    p.add_argument("--child-repeats", type=int, help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.child_batch is not None:
        print(json.dumps(batch_child(a.child_batch, a.child_duration, a.child_repeats)))
        return 0
    repeats = a.repeats or (3 if a.quick else 5)
    sizes = a.sizes or ([1000] if a.quick else [500, 1000, 5000, 10000, 20000])
    np_sizes = a.numpy_sizes if a.numpy_sizes is not None else (
        [1000] if a.quick else [1000, 5000])
    plan = [("c", n) for n in sizes] + [("numpy", n) for n in np_sizes]
    batch_s = a.batch_duration or (2.0 if a.quick else 10.0)
    res: dict[str, Any] = {
        "mode": ("quick" if a.quick else "full") + f", {repeats} repeats",
        "command": " ".join(["python", "bench/bench_core.py", *(argv or sys.argv[1:])]),
        "machine": machine_info(),
    }
    res["single"] = bench_single(5.0 if a.quick else 50.0, repeats)
    res["batch"], res["batch_skipped"] = [], []
    avail = _mem_available_bytes()
    for backend, n in plan:
        if avail is not None and n * BYTES_PER_VEHICLE_GUESS > avail // 2:
            res["batch_skipped"].append(f"{backend} {n}: skipped, not enough free memory")
            continue
        res["batch"].append(bench_batch(n, batch_s, repeats, backend))
    if res["machine"]["openblas_env"] and res["batch"]:
        env = {k: v for k, v in os.environ.items() if k not in OPENBLAS_VARS}
        n = res["batch"][-1]["n"]
        res["batch_openblas_unset"] = [bench_batch(n, batch_s, repeats, "numpy", env)]
    res["cli"] = bench_cli(repeats)
    res["loadavg_end"] = list(os.getloadavg())
    res["calibration_ms_end"] = calibration_ms()
    res["code_end"] = code_fingerprint()
    res["targets"] = targets(res)
    if a.json == "-":
        print(json.dumps(res, indent=1, sort_keys=True))
    else:
        print(markdown(res))
        if a.json:
            Path(a.json).write_text(json.dumps(res, indent=1, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
