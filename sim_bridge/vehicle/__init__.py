"""`usv-sim serve`: the simulated VTec S-III as a MAVLink vehicle over UDP (SPEC 9, issue 3).

* `config`   - settings from `config/sim.yaml` (typed, every error names its key)
* `vehicle`  - `SimVehicle`, the sans-I/O autopilot: messages + explicit time in, messages
  out, explicit physics step (the headless runner's `sim_bridge.plant.Plant`)
* `thrusters`, `streams` - thruster command inputs and message rates, used by `vehicle`
* `router`   - `Router`, pure MAVLink routing decisions between UDP peers
* `server`   - the asyncio shell: socket, per-peer parsers, realtime/speedup/lockstep pacing
* `cli`      - the `serve` subcommand of `usv-sim`
* `harness`  - run `usv-sim serve` as a subprocess and talk to it (tests, tools)
"""
