"""`usv-sim physics`: the simulated VTec S-III as the physics of a real ArduPilot SITL.

Run `ardurover --model JSON:127.0.0.1 ...` beside it: the firmware sends its servo
outputs, this answers with the boat's true state (ArduPilot's JSON physics interface).
Its options are `sim_bridge.cli_args.add_physics_parser`'s; `usv-sim` imports this module
only to run the command (it loads asyncio and pymavlink, as `serve` does).
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import time

from sim_bridge.cli_args import PHYSICS_PROG as PROG
from sim_bridge.disturbances import load_disturbances, preset_names
from sim_bridge.fidelity import fidelity_names, load_fidelity
from sim_bridge.physics.boat import Boat
from sim_bridge.physics.protocol import JsonPhysics
from sim_bridge.physics.server import serve_physics
from sim_bridge.vehicle.config import load_sim_settings
from usv_companion.cli_util import UsageError, choice
from usv_companion.config.resources import config_file
from usv_companion.config.thrusters import load_thrusters
from usv_companion.config.vehicle import load_vehicle


def cmd_physics(args: argparse.Namespace) -> int:
    if not 0 <= args.port <= 0xFFFF:
        raise UsageError(f"--port must be 0..65535, got {args.port}")
    settings = load_sim_settings(config_file(args.config, "sim.yaml")[0])
    dist_file = settings.path(settings.disturbance_file)
    preset = args.disturbances or settings.disturbances
    choice(preset, preset_names(dist_file), "disturbance preset")
    choice(args.fidelity, fidelity_names(args.fidelity_file), "fidelity preset")
    fidelity = load_fidelity(args.fidelity, args.fidelity_file)
    seed = settings.seed if args.seed is None else args.seed
    vp = load_vehicle(settings.path(settings.vehicle_file))
    thrusters = load_thrusters(settings.path(settings.thrusters_file))
    dist = load_disturbances(preset, dist_file)
    wiring = settings.wiring["ardupilot"]
    physics = JsonPhysics(lambda: Boat(vp, dist, thrusters, seed, fidelity.thrusters),
                          wiring.port, wiring.stbd, int(thrusters.neutral_pwm),
                          args.hold_until_thrust)
    if args.truth_log is not None:
        try:
            args.truth_log.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UsageError(f"cannot write --truth-log {args.truth_log}: {exc}") from None

    def announce(bound: tuple[str, int]) -> None:
        print(f"{PROG}: {vp.name} listening on udp {bound[0]}:{bound[1]}, outputs "
              f"SERVO{wiring.port} (port) SERVO{wiring.stbd} (starboard), disturbances "
              f"{preset}, seed {seed}, fidelity {args.fidelity}", flush=True)

    started = time.monotonic()
    try:
        asyncio.run(serve_physics(physics, args.host, args.port, args.truth_log, announce))
    except OSError as exc:
        raise UsageError(f"cannot listen on {args.host}:{args.port}: "
                         f"{exc.strerror or exc}") from None
    wall = time.monotonic() - started
    ign = sum(physics.ignored.values())
    print(f"{PROG}: stopped at t = {physics.t:.2f} s after {wall:.1f} s wall "
          f"({physics.steps} frames, {physics.resent} resent, {physics.lost} lost, "
          f"{physics.restarts} restarts, {ign} ignored packets)", flush=True)
    sys.stdout.flush()
    return 0
