"""The one-off tuning search behind the PID gains in `config/control.yaml` (issue 7).

    python -m sim_bridge.campaign.tune_pid            # prints the table and the best gains

Pole placement on the nominal model (SPEC 2), one bandwidth per loop:
- surge, a first-order plant m11 udot = tau_u - drag (drag fed forward): PI with
  kp_u = m11 omega_u, ki_u = m11 omega_u^2 / 4 (closed loop critically damped);
- heading, a double integrator m33 psiddot = tau_r (nominal yaw model fed forward):
  PID with kp_psi = m33 omega_psi^2, kd_psi = 2 zeta omega_psi m33 (zeta = 1) and
  ki_psi = kp_psi omega_psi / 10 (Fossen's rule of thumb: integral a decade below).

The grid of (omega_u, omega_psi) is run on seed TUNING_SEED of both scenarios with their
paper disturbances; the cost is the sum of five ratios to AITSMC on the same seed
(iae_u and iae_psi of both scenarios, rms_position_error_after_30s of `trajectory`), so
J = 5 means "as good as AITSMC". A point is admissible if both bandwidths are at most
MAX_BANDWIDTH and its chattering (`thrust_total_variation`) is at most AITSMC's in both
scenarios. The bandwidth bound stands for what the simulator leaves out (thruster spin-up, sensor
noise, perfect state feedback): without it the error-only cost keeps improving up to
the largest gains of the grid. The full grid, inadmissible points included, is printed
(and quoted in docs/campaigns.md).
Campaign evaluations use other seeds (docs/campaigns.md).
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from typing import Any

from sim_bridge.disturbances import load_disturbances
from sim_bridge.scenario import load_scenario, run_scenario
from usv_companion.config.control import ControlConfig, PidGains, load_control
from usv_companion.config.vehicle import VehicleParams, load_vehicle

TUNING_SEED = 0
OMEGA_U_GRID = (1.0, 2.0, 4.0, 8.0, 16.0)  # [rad/s]
OMEGA_PSI_GRID = (1.0, 2.0, 3.0, 4.0, 6.0)  # [rad/s]
ZETA_PSI = 1.0
SURGE_PI_RATIO = 4.0  # ki_u = m11 omega_u^2 / SURGE_PI_RATIO: critically damped PI
HEADING_I_DECADE = 10.0  # ki_psi = kp_psi omega_psi / HEADING_I_DECADE
COST_TERMS = (
    ("speed-heading", "iae_u"),
    ("speed-heading", "iae_psi"),
    ("trajectory", "iae_u"),
    ("trajectory", "iae_psi"),
    ("trajectory", "rms_position_error_after_30s"),
)
MAX_BANDWIDTH = 4.0
"""[rad/s] Admissible loop bandwidth: a factor ~2-3 below the spin-up of a T200-class
thruster (time constant ~0.1 s), which the simulator does not model."""
CHATTER_KEY = "thrust_total_variation"
SATURATION_KEY = "saturation_fraction"
GAIN_DIGITS = 4


def gains_for(omega_u: float, omega_psi: float, vp: VehicleParams, base: PidGains) -> PidGains:
    """PID gains of the pole placement above (t_aw and feed-forward flags from `base`)."""
    kp_psi = vp.m33 * omega_psi**2
    return replace(
        base,
        kp_u=round(vp.m11 * omega_u, GAIN_DIGITS),
        ki_u=round(vp.m11 * omega_u**2 / SURGE_PI_RATIO, GAIN_DIGITS),
        kp_psi=round(kp_psi, GAIN_DIGITS),
        ki_psi=round(kp_psi * omega_psi / HEADING_I_DECADE, GAIN_DIGITS),
        kd_psi=round(2.0 * ZETA_PSI * omega_psi * vp.m33, GAIN_DIGITS),
    )


def _metrics(control: ControlConfig, ctl: str, vp: VehicleParams) -> dict[str, dict[str, Any]]:
    out = {}
    for name in sorted({s for s, _ in COST_TERMS}):
        spec = load_scenario(name)
        dist = load_disturbances(spec.disturbances)
        out[name] = run_scenario(spec, control.with_controller(ctl), vp, vp, dist,
                                 TUNING_SEED).metrics
    return out


def search() -> list[dict[str, Any]]:
    """Every grid point with its cost J, best first."""
    vp, control = load_vehicle(), load_control()
    ref = _metrics(control, "aitsmc", vp)
    rows = []
    for wu in OMEGA_U_GRID:
        for wp in OMEGA_PSI_GRID:
            g = gains_for(wu, wp, vp, control.controller.pid)
            cfg = replace(control, controller=replace(control.controller, pid=g))
            m = _metrics(cfg, "pid", vp)
            ratios = {f"{s}:{k}": m[s][k] / ref[s][k] for s, k in COST_TERMS}
            tv = max(m[s][CHATTER_KEY] / ref[s][CHATTER_KEY] for s in m)
            sat = max(m[s][SATURATION_KEY] - ref[s][SATURATION_KEY] for s in m)
            rows.append({"omega_u": wu, "omega_psi": wp, "J": sum(ratios.values()),
                         "tv_ratio": tv, "sat_excess": sat,
                         "admissible": tv <= 1.0 and max(wu, wp) <= MAX_BANDWIDTH,
                         "gains": g, **ratios})
    return sorted(rows, key=lambda r: (not r["admissible"], r["J"]))


def main(argv: list[str] | None = None) -> int:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args(argv)
    rows = search()
    terms = " | ".join(f"{s} {k}" for s, k in COST_TERMS)
    print(f"| omega_u | omega_psi | J | max TV ratio | max saturation excess | {terms} |")
    print("|---:|---:|---:|---:|---:|" + "---:|" * len(COST_TERMS))
    for r in rows:
        cells = " | ".join(f"{r[f'{s}:{k}']:.3f}" for s, k in COST_TERMS)
        flag = "" if r["admissible"] else " (not admissible)"
        print(f"| {r['omega_u']:g} | {r['omega_psi']:g} | {r['J']:.3f}{flag} | "
              f"{r['tv_ratio']:.3f} | {r['sat_excess']:+.4f} | {cells} |")
    best = rows[0]["gains"]
    print("\nbest gains (config/control.yaml, controller.pid):")
    for k in ("kp_u", "ki_u", "kp_psi", "ki_psi", "kd_psi"):
        print(f"  {k}: {getattr(best, k)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
