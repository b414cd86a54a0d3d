"""The tuning search behind the `aitsmc-gentle` gains (issue 17).

    python -m sim_bridge.campaign.tune_gentle [--seeds 100] [--seed-base 0]
    python -m sim_bridge.campaign.tune_gentle --evaluate --seed-base 1000 --seeds 1000
                                     # the shipped gains (and aitsmc-smooth) on other seeds

Every point runs the `trajectory` scenario (paper-5.2) on the tuning seeds under the
`field` thrusters with four estimates (`VARIANTS`): the `field` preset as it is, and
three ArduPilot-like variants (40 Hz, the firmware's 20/40 ms gaps averaged) with less
noise and more latency or more noise, because the real firmware's estimate made
`aitsmc-smooth` saturate six times what `field` predicted with a *lower* position error:
in this model only a later, cleaner estimate does that (docs/design.md, "A gentle
AITSMC"). And under `ideal` for the paper's setting, with AITSMC and ASMC as references.
And the `speed-heading` scenario (paper-5.1) under `ideal`.
A point is admissible when under `ideal` it keeps at least MIN_ADVANTAGE of AITSMC's
advantage over ASMC in both of the paper's settings (5.2: the mean position error, issue
13's definition; 5.1: the mean iae_psi), on the `field` and `noisy` estimates its mean
pwm_end_fraction is at most MAX_END and its mean pwm_change_per_100ms_us at most
MAX_CHANGE_US (issue 17's firmware targets, 5 % and 100 us, with margin), and on `field`
its mean position error is at most MAX_FIELD_POS (issue 17's 0.10 m on the firmware,
with 5 % margin: on seeds 1000-1019 the firmware tracked at 0.93-0.96x of headless
`field`). Admissible points rank by their mean PWM change over the four estimates: the
gentlest point that still tracks. The evaluation campaigns use seeds from 1000
(docs/campaigns.md): tuning never sees them.
"""

from __future__ import annotations

import argparse
import itertools
from dataclasses import replace
from typing import Any

import numpy as np

from sim_bridge.campaign.runner import CampaignSpec, run_one
from sim_bridge.campaign.tune_smooth import campaigns as smooth_campaigns
from sim_bridge.disturbances import load_disturbances
from sim_bridge.fidelity import FidelityParams, load_fidelity
from sim_bridge.scenario import load_scenario
from usv_companion.config.control import ControlConfig
from usv_companion.config.thrusters import load_thrusters

TUNING_SEED_BASE = 0
TUNING_SEEDS = 100
MAX_END = 0.03
MAX_CHANGE_US = 80.0
BOUNDED = ("field", "noisy")  # the variants held to MAX_END, MAX_CHANGE_US
MIN_ADVANTAGE = 0.90
MAX_FIELD_POS = 0.095
POS = "rms_position_error_after_30s"
IAE_PSI = "iae_psi"  # the 5.1 advantage's metric
END, CHANGE = "pwm_end_fraction", "pwm_change_per_100ms_us"
ARDUPILOT_RATE_HZ = 40.0  # LOCAL_POSITION_NED + ATTITUDE at 0.8 x SCHED_LOOP_RATE 50
# name -> (noise scale on every channel's sigma, latency [s], rate [Hz]; None = preset's)
VARIANTS: dict[str, tuple[float, float | None, float | None]] = {
    "field": (1.0, None, None),
    "clean-late": (0.3, 0.08, ARDUPILOT_RATE_HZ),
    "clean-later": (0.3, 0.12, ARDUPILOT_RATE_HZ),
    "noisy": (2.0, 0.05, ARDUPILOT_RATE_HZ),
}
# the grid: settings of `controller.aitsmc_gentle` ("surge.K_max": its surge K_max)
GRID: dict[str, tuple[float, ...]] = {
    "noise_gain": (40.0, 50.0, 60.0, 80.0, 100.0),
}
# the stages before (docs/design.md, "The 5.1 heading advantage"): noise_gain 20-40 x
# heading.sigma_0 (0.002, 0.003, 0.005); noise_gain 30-40 x T_f (0.03, 0.06, 0.1);
# noise_gain 35-50 x heading.K2 (0.3, 1, 3) x surge.phi (0.05, 0.1)


def variant(base: FidelityParams, scale: float, latency: float | None,
            rate: float | None) -> FidelityParams:
    """`base` with every estimate error's sigma times `scale` and another latency/rate."""
    s = base.sensing
    chans = {c: replace(getattr(s, c), sigma=getattr(s, c).sigma * scale)
             for c in ("position", "heading", "velocity", "yaw_rate")}
    s = replace(s, **chans)
    if latency is not None:
        s = replace(s, latency_s=latency)
    if rate is not None:
        s = replace(s, rate_hz=rate)
    return replace(base, sensing=s)


def with_point(control: ControlConfig, point: dict[str, float]) -> ControlConfig:
    """`control` with the `aitsmc_gentle` settings of `point` (keys as in GRID)."""
    g = control.controller.aitsmc_gentle
    for key, value in point.items():
        if "." in key:
            loop, name = key.split(".")
            g = replace(g, **{loop: replace(getattr(g, loop), **{name: value})})
        else:
            g = replace(g, **{key: value})
    return replace(control, controller=replace(control.controller, aitsmc_gentle=g))


SPEED_HEADING = "ideal-5.1"  # the campaign of the 5.1 advantage
ESTIMATES = tuple(VARIANTS)


def shipped(cs: dict[str, CampaignSpec], refs: dict[str, dict[str, dict[str, np.ndarray]]]
            ) -> list[dict[str, Any]]:
    """The shipped `aitsmc-gentle` (the empty point) and `aitsmc-smooth` on `cs`."""
    rows = [evaluate(cs, {}, refs)]
    rows[0]["controller"] = "aitsmc-gentle"
    smooth = _row({f: _metrics(c, "aitsmc-smooth") for f, c in cs.items()}, refs)
    smooth.update(controller="aitsmc-smooth", admissible=False)
    return [*rows, smooth]


def _metrics(c: CampaignSpec, ctl: str) -> dict[str, np.ndarray]:
    m = run_one(c, ctl, list(c.seeds)).metrics
    return {k: np.asarray(m[k], dtype=float) for k in (POS, END, CHANGE, IAE_PSI)}


def campaigns(seed_base: int, n: int) -> dict[str, CampaignSpec]:
    """`ideal` (tune_smooth's paper-5.2 campaign), each estimate variant of `field`, and
    the paper-5.1 `speed-heading` campaign under `ideal`."""
    base = smooth_campaigns(seed_base, n)["ideal"]
    out = {"ideal": base}
    field = load_fidelity("field")
    for name, (k, lat, rate) in VARIANTS.items():
        out[name] = replace(base, fidelity=variant(field, k, lat, rate), fidelity_name=name,
                            thrusters=load_thrusters())
    spec = load_scenario("speed-heading")
    out[SPEED_HEADING] = replace(base, scenario="speed-heading", spec=spec,
                                 disturbances=load_disturbances(spec.disturbances),
                                 preset=spec.disturbances)
    return out


def references(cs: dict[str, CampaignSpec]) -> dict[str, dict[str, dict[str, np.ndarray]]]:
    """AITSMC and ASMC on the two ideal campaigns (the advantages' ends)."""
    return {f: {ctl: _metrics(cs[f], ctl) for ctl in ("aitsmc", "asmc")}
            for f in ("ideal", SPEED_HEADING)}


def kept(refs: dict[str, dict[str, np.ndarray]], value: np.ndarray, key: str) -> float:
    """Share of AITSMC's mean advantage over ASMC in `key` that `value` keeps."""
    asmc, aitsmc = np.mean(refs["asmc"][key]), np.mean(refs["aitsmc"][key])
    return float((asmc - np.mean(value)) / (asmc - aitsmc))


def _row(m: dict[str, dict[str, np.ndarray]],
         refs: dict[str, dict[str, dict[str, np.ndarray]]]) -> dict[str, Any]:
    row: dict[str, Any] = {
        "advantage": kept(refs["ideal"], m["ideal"][POS], POS),
        "advantage_51": kept(refs[SPEED_HEADING], m[SPEED_HEADING][IAE_PSI], IAE_PSI),
        "ideal_pos": float(np.mean(m["ideal"][POS])),
    }
    for f in ESTIMATES:
        row[f] = tuple(float(np.mean(m[f][k])) for k in (POS, END, CHANGE))
    row["change"] = float(np.mean([row[f][2] for f in ESTIMATES]))
    return row


def evaluate(cs: dict[str, CampaignSpec], point: dict[str, float],
             refs: dict[str, dict[str, dict[str, np.ndarray]]]) -> dict[str, Any]:
    m = {f: _metrics(replace(c, control=with_point(c.control, point)), "aitsmc-gentle")
         for f, c in cs.items()}
    row = {**point, **_row(m, refs)}
    row["admissible"] = (min(row["advantage"], row["advantage_51"]) >= MIN_ADVANTAGE
                         and row["field"][0] <= MAX_FIELD_POS
                         and all(row[f][1] <= MAX_END and row[f][2] <= MAX_CHANGE_US
                                 for f in BOUNDED))
    return row


def search(seed_base: int = TUNING_SEED_BASE, n: int = TUNING_SEEDS) -> list[dict[str, Any]]:
    cs = campaigns(seed_base, n)
    refs = references(cs)
    keys = list(GRID)
    rows = [evaluate(cs, dict(zip(keys, vals)), refs)
            for vals in itertools.product(*GRID.values())]
    rows.sort(key=lambda r: (not r["admissible"], r["change"]))
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed-base", type=int, default=TUNING_SEED_BASE)
    ap.add_argument("--seeds", type=int, default=TUNING_SEEDS)
    ap.add_argument("--evaluate", action="store_true",
                    help="the shipped gains and aitsmc-smooth instead of the grid")
    args = ap.parse_args(argv)
    names = list(VARIANTS)
    cols = ["controller"] if args.evaluate else list(GRID)
    print("| " + " | ".join(cols) + " | ideal pos [m] | 5.2 advantage kept | 5.1 advantage "
          "kept | " + " | ".join(f"{v}: pos [m] / end / change [us]" for v in names) + " |")
    print("|" + "---:|" * (len(cols) + 3 + len(names)))
    if args.evaluate:
        cs = campaigns(args.seed_base, args.seeds)
        rows = shipped(cs, references(cs))
    else:
        rows = search(args.seed_base, args.seeds)
    for r in rows:
        flag = "" if r["admissible"] or args.evaluate else " (not admissible)"
        cells = [f"{r[k]:g}" if not isinstance(r[k], str) else r[k] for k in cols]
        cells += [f"{r['ideal_pos']:.4f}{flag}", f"{100 * r['advantage']:.1f} %",
                  f"{100 * r['advantage_51']:.1f} %"]
        cells += [f"{r[v][0]:.4f} / {100 * r[v][1]:.2f} % / {r[v][2]:.0f}" for v in names]
        print("| " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
