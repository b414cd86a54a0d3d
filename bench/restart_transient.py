"""The transient after a restart mid-mission (issue 16; docs/design.md "Taking a path on
part-way"): how much further off the path the boat gets after the companion resumes.

The test suite's in-memory harness (tests/companion_harness.py: the simulator's plant and
thruster inputs, every message packed and parsed as on a link, lockstep): ArduPilot's
rules (LOCAL_POSITION_NED + ATTITUDE at 40 Hz, aitsmc-gentle), the 5.2 demo mission in
the paper-5.2 disturbances. The companion dies 45 s into the path, the thrusters go
neutral, the boat drifts `--down` s, a new core on the same state folder resumes. Prints,
per seed and drift: the distance off the path (nearest point of the whole path) when it
resumed and the most in the `--watch` s after; `--ramp 0` is the plain clock (before the
fix), the default is the shipped `mission.join_ramp_s`.

    python bench/restart_transient.py --seeds 0 1 2 --down 3 4 6 [--ramp 0] [--trace]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from test_restart_resume import drifted_restart, off_path  # noqa: E402


def run(seed: int, down: float, ramp: float | None, watch: float,
        trace: bool) -> tuple[float, float]:
    h, traj = drifted_restart(Path(tempfile.mkdtemp()), seed, down, ramp)
    while not h.core.engaged:
        h.step()
    t0, off0 = h.now, off_path(traj, (h.plant.z[0], h.plant.z[1]))
    worst = off0
    while h.now < t0 + watch:
        h.run(0.1)
        z, o = h.plant.z, h.core.last_out
        off = off_path(traj, (z[0], z[1]))
        worst = max(worst, off)
        if trace and o is not None:
            print(f"  {h.now - t0:5.1f} s off {off:.2f} m  u {z[3]:+.2f} v {z[4]:+.2f} "
                  f"r {z[5]:+.2f}  u_d {o.u_d:.2f} e_psi {o.e_psi:+.2f} x_e {o.x_e:+.2f} "
                  f"y_e {o.y_e:+.2f}  T {o.T_port:+5.1f} {o.T_stbd:+5.1f}")
    return off0, worst


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--down", type=float, nargs="+", default=[3.0, 4.0, 6.0],
                    help="seconds the companion is away (the boat drifts)")
    ap.add_argument("--ramp", type=float, default=None,
                    help="mission.join_ramp_s [s]; 0 = the plain clock; default: shipped")
    ap.add_argument("--watch", type=float, default=20.0)
    ap.add_argument("--trace", action="store_true", help="print the transient every 0.1 s")
    a = ap.parse_args()
    gains = []
    for seed in a.seeds:
        for down in a.down:
            off0, worst = run(seed, down, a.ramp, a.watch, a.trace)
            gains.append(worst - off0)
            print(f"seed {seed} down {down:g} s: {off0:.2f} m off when it resumed, "
                  f"{worst:.2f} m at most after: +{worst - off0:.2f} m", flush=True)
    print(f"largest gain +{max(gains):.2f} m over {len(gains)} runs")


if __name__ == "__main__":
    main()
