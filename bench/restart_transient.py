"""The transient after a restart mid-mission (issue 16; docs/design.md "Taking a path on
part-way"): how much further off the path the boat gets after the companion resumes.

The test suite's in-memory harness (tests/companion_harness.py: the simulator's plant and
thruster inputs, every message packed and parsed as on a link, lockstep): ArduPilot's
rules (LOCAL_POSITION_NED + ATTITUDE at 40 Hz, aitsmc-gentle), the 5.2 demo mission in
the paper-5.2 disturbances. The companion dies `--kill` s into the path, the thrusters go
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
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from companion_harness import Harness, demo_items  # noqa: E402
from test_mirror_ardupilot import HIGH, SWITCH, ArduPilotStore, arm_manual  # noqa: E402

from usv_companion.service.core import CompanionCore  # noqa: E402


def off_path(traj, h: Harness) -> float:
    return float(traj.distances((h.plant.z[0], h.plant.z[1]), 0.02)[1].min())


def run(seed: int, down: float, ramp: float | None, kill: float, watch: float,
        trace: bool) -> tuple[float, float]:
    h = Harness(seed=seed, preset="paper-5.2", autopilot="ardupilot", output="auto",
                state_dir=tempfile.mkdtemp())
    if ramp is not None:
        m = replace(h.cfg.settings.mission, join_ramp_s=ramp)
        h.cfg = replace(h.cfg, settings=replace(h.cfg.settings, mission=m))
        h.core = CompanionCore(h.cfg, h.now)
    h.state_kind, h.state_rate_hz, h.feedback_rate_hz = "local_position", 40.0, 10.0
    h.rc_extra = {SWITCH: HIGH}
    h.vehicle_missions = ArduPilotStore()
    h.run(1.0)
    assert h.upload_to_vehicle(h.core.profile.mission_for_upload(demo_items())) == 0
    h.run(3.0)
    arm_manual(h)
    traj = h.core.trajectory
    h.run(kill)
    h.inputs.reset()  # the process dies: neutral thrust, nothing heard for `down` s
    h.core = CompanionCore(h.cfg, h.now)
    h.odometry_on, h.heartbeat_on = False, False
    h.run(down)
    h.odometry_on, h.heartbeat_on = True, True
    while not h.core.engaged:
        h.step()
    t0, off0 = h.now, off_path(traj, h)
    worst = off0
    while h.now < t0 + watch:
        h.run(0.1)
        worst = max(worst, off_path(traj, h))
        o, z = h.core.last_out, h.plant.z
        if trace and o is not None:
            print(f"  {h.now - t0:5.1f} s off {off_path(traj, h):.2f} m  u {z[3]:+.2f} "
                  f"v {z[4]:+.2f} r {z[5]:+.2f}  u_d {o.u_d:.2f} e_psi {o.e_psi:+.2f} "
                  f"x_e {o.x_e:+.2f} y_e {o.y_e:+.2f}  T {o.T_port:+5.1f} {o.T_stbd:+5.1f}")
    return off0, worst


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--down", type=float, nargs="+", default=[3.0, 4.0, 6.0],
                    help="seconds the companion is away (the boat drifts)")
    ap.add_argument("--ramp", type=float, default=None,
                    help="mission.join_ramp_s [s]; 0 = the plain clock; default: shipped")
    ap.add_argument("--kill", type=float, default=45.0)
    ap.add_argument("--watch", type=float, default=20.0)
    ap.add_argument("--trace", action="store_true", help="print the transient every 0.1 s")
    a = ap.parse_args()
    gains = []
    for seed in a.seeds:
        for down in a.down:
            off0, worst = run(seed, down, a.ramp, a.kill, a.watch, a.trace)
            gains.append(worst - off0)
            print(f"seed {seed} down {down:g} s: {off0:.2f} m off when it resumed, "
                  f"{worst:.2f} m at most after: +{worst - off0:.2f} m", flush=True)
    print(f"largest gain +{max(gains):.2f} m over {len(gains)} runs")


if __name__ == "__main__":
    main()
