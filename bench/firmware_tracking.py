"""Where the 5.2 demo's tracking error on real ArduPilot firmware comes from (issue 16).

Runs `usv-companion --sitl --firmware PATH [--speedup N] --json` in this process (the same
code path as the command), keeps the companion's tick rows and the physics' truth log, and
reports several meters side by side, all from 30 s of the path on:

* `ref`: distance from the TRUE position to the reference point at the same instant
  (the summary's rms_position_error_after_30s);
* `path`: distance from the TRUE position to the nearest point of the path flown (the
  polyline of all references), i.e. the cross-track error, as the issue's prototype quoted;
* `est_ref`: the firmware estimate (tick x, y) to the reference;
* the firmware's estimate vs the truth at the sample's instant (frame offset, delay);
* the companion's tick gaps and state age on the autopilot's clock.

Usage: `python bench/firmware_tracking.py --firmware PATH [--speedup N] [--out DIR]`.
Run it under `nice -n -15` (root) to take machine load out of the measurement.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import sys
from pathlib import Path
from typing import Any

import numpy as np

from usv_companion.service import sitl_firmware as sf


def path_distance(px: np.ndarray, py: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Distance of each point (px, py) to the polyline (xs, ys)."""
    ax, ay, bx, by = xs[:-1], ys[:-1], xs[1:], ys[1:]
    dx, dy = bx - ax, by - ay
    ll = np.maximum(dx * dx + dy * dy, 1e-12)
    out = np.empty(len(px))
    for i, (x, y) in enumerate(zip(px, py, strict=True)):
        s = np.clip(((x - ax) * dx + (y - ay) * dy) / ll, 0.0, 1.0)
        out[i] = np.sqrt(np.min((ax + s * dx - x) ** 2 + (ay + s * dy - y) ** 2))
    return out


def rms_max(d: np.ndarray) -> dict[str, float]:
    return {"rms": float(np.sqrt(np.mean(d * d))), "max": float(np.max(d)), "n": len(d)}


def best_lag_ms(ts: np.ndarray, got: np.ndarray, t: np.ndarray, truth: np.ndarray,
                sign: float, lags_ms: range) -> int:
    """The delay (ms) that best lines `got` at times `ts` up with `truth(ts - sign*lag)`."""
    rms = [float(np.mean((got - np.interp(ts - sign * lag / 1e3, t, truth)) ** 2))
           for lag in lags_ms]
    return lags_ms[int(np.argmin(rms))]


def analyse(ticks: np.ndarray, truth: dict[str, np.ndarray],
            offset: tuple[float, float]) -> dict[str, Any]:
    c = sf.COL
    t, ts = ticks[:, c["t"]], ticks[:, c["sample_t"]]
    win = (t >= sf.POSITION_WINDOW_S) & (ts >= truth["t"][0]) & (ts <= truth["t"][-1])
    tn = np.interp(ts, truth["t"], truth["north"]) - offset[0]
    te = np.interp(ts, truth["t"], truth["east"]) - offset[1]
    xd, yd = ticks[:, c["x_d"]], ticks[:, c["y_d"]]
    x, y = ticks[:, c["x"]], ticks[:, c["y"]]
    out: dict[str, Any] = {
        "ref": rms_max(np.hypot(tn - xd, te - yd)[win]),
        "path": rms_max(path_distance(tn[win], te[win], xd, yd)),
        "est_ref": rms_max(np.hypot(x - xd, y - yd)[win]),
        "est_path": rms_max(path_distance(x[win], y[win], xd, yd)),
        "est_minus_truth_mean_n_e": [float(np.mean((x - tn)[win])), float(np.mean((y - te)[win]))],
        "est_vs_truth": rms_max(np.hypot(x - tn, y - te)[win]),
        "saturated": float(np.mean(ticks[win, c["saturated"]])),
    }
    # the estimate's best-fitting delay against the truth (ms)
    best = None
    for lag_ms in range(-20, 121, 5):
        lag = lag_ms / 1000.0
        n2 = np.interp(ts - lag, truth["t"], truth["north"]) - offset[0]
        e2 = np.interp(ts - lag, truth["t"], truth["east"]) - offset[1]
        r = float(np.sqrt(np.mean((np.hypot(x - n2, y - e2)[win]) ** 2)))
        if best is None or r < best[1]:
            best = (lag_ms, r)
    out["est_best_lag_ms_rms"] = best
    # ATTITUDE's yaw rate behind the truth; the thrust reaching the physics after the sample
    out["yaw_rate_lag_ms"] = best_lag_ms(ts[win], ticks[win, c["r"]], truth["t"], truth["r"],
                                         1.0, range(-20, 151, 5))
    out["thrust_lag_ms"] = best_lag_ms(ts[win], ticks[win, c["T_port"]], truth["t"],
                                       truth["T_port"], -1.0, range(0, 101, 5))
    out["rms_e_psi_rad"] = float(np.sqrt(np.mean(ticks[win, c["e_psi"]] ** 2)))
    gaps = np.diff(ts)
    out["sample_gap_s"] = {"median": float(np.median(gaps)), "p99": float(np.percentile(gaps, 99)),
                           "max": float(np.max(gaps)), "over_0.05": int(np.sum(gaps > 0.05))}
    out["ticks"] = len(t)
    out["onset"] = onset_lags(ticks, truth)
    return out


ONSET_WINDOWS_S = ((0.0, 1.0), (1.0, 2.0), (2.0, 4.0), (4.0, 8.0), (8.0, 16.0), (30.0, 200.0))
ONSET_LAGS_MS = range(-50, 501, 5)
ONSET_CHANNELS = {"x": "north", "y": "east", "psi": "psi", "u": "u", "v": "v", "r": "r"}


def onset_lags(ticks: np.ndarray, truth: dict[str, np.ndarray]) -> dict[str, Any]:
    """Each estimate channel's delay behind the truth in windows of path time from the
    engagement: the lag that minimises the error's variance (its bias, and the frames'
    offset, left out), the error's mean and spread at that lag, and the error's mean at
    the sample's stamp."""
    c = sf.COL
    t, ts = ticks[:, c["t"]], ticks[:, c["sample_t"]]
    out: dict[str, Any] = {}
    for ch, col in ONSET_CHANNELS.items():
        rows = []
        for lo, hi in ONSET_WINDOWS_S:
            w = (t >= lo) & (t < hi) & (ts >= truth["t"][0]) & (ts <= truth["t"][-1])
            if not np.any(w):
                continue
            got, at, true = ticks[w, c[ch]], ts[w], truth[col]
            errs = {ms: got - np.interp(at - ms / 1e3, truth["t"], true) for ms in ONSET_LAGS_MS}
            lag = min(errs, key=lambda ms: float(np.var(errs[ms])))
            e = errs[lag]
            rows.append({"window_s": [lo, hi], "lag_ms": lag, "mean": float(e.mean()),
                         "std": float(e.std()), "mean_at_stamp": float(errs[0].mean())})
        out[ch] = rows
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--firmware", required=True)
    ap.add_argument("--speedup", type=float)
    ap.add_argument("--controller", default=None)
    ap.add_argument("--out", type=Path, default=Path("firmware-tracking"))
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                    help="an extra SITL parameter for the firmware (e.g. SIM_RATE_HZ=1200)")
    ap.add_argument("--sched-loop-rate", type=float,
                    help="SCHED_LOOP_RATE for the firmware and the companion's setting")
    a, rest = ap.parse_known_args()
    extra = {k: float(v) for k, v in (kv.split("=", 1) for kv in a.param)}
    if a.sched_loop_rate:
        extra["SCHED_LOOP_RATE"] = a.sched_loop_rate
    base_opts = sf.FirmwareOptions

    def opts(*args, **kw):  # type: ignore[no-untyped-def]
        return base_opts(*args, **kw, extra_params=dict(extra))

    sf.FirmwareOptions = opts  # type: ignore[misc]
    base_run = sf._run

    async def run(cfg, opt, binary):  # type: ignore[no-untyped-def]
        if a.sched_loop_rate:
            s = cfg.settings
            ap_ = dataclasses.replace(s.ardupilot, sched_loop_rate_hz=a.sched_loop_rate)
            cfg = dataclasses.replace(cfg, settings=dataclasses.replace(s, ardupilot=ap_))
        return await base_run(cfg, opt, binary)

    sf._run = run
    a.out.mkdir(parents=True, exist_ok=True)
    orig = sf._true_summary
    kept: dict[str, Any] = {}

    def keep(ticks, truth_path, operator, service, fw):  # type: ignore[no-untyped-def]
        res = orig(ticks, truth_path, operator, service, fw)
        s = service.cfg.settings
        origin = operator.origins.get((s.sysid, s.autopilot_compid))
        if truth_path.is_file():
            shutil.copy(truth_path, a.out / "truth.csv")
        np.save(a.out / "ticks.npy", np.asarray(ticks, dtype=float))
        kept.update(origin=origin, home=fw.home, ap_origin=service.core.ap.origin,
                    mission=[dataclasses.astuple(it) for it in service.core.mission])
        return res

    sf._true_summary = keep
    from usv_companion.cli import main as cli_main

    argv = ["--sitl", "--firmware", a.firmware, "--json", *rest]
    if a.speedup:
        argv += ["--speedup", str(a.speedup)]
    rc = None
    try:
        cli_main(argv)
    except SystemExit as exc:
        rc = exc.code
    (a.out / "meta.json").write_text(json.dumps({k: list(v) if v else v for k, v in kept.items()}))
    ticks = np.load(a.out / "ticks.npy")
    from usv_companion.trajectory.geodesy import geodetic_to_ned

    o, h = kept["origin"], kept["home"]
    dn, de = geodetic_to_ned(o[0], o[1], h[:2])
    res = analyse(ticks, sf.read_truth(a.out / "truth.csv"), (float(dn), float(de)))
    res["rc"] = rc
    print(json.dumps(res, indent=2), file=sys.stderr)
    (a.out / "analysis.json").write_text(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
