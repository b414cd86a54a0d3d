"""`usv-companion --sitl --firmware PATH`: the demo on real ArduPilot Rover SITL firmware.

Starts `usv-sim physics` (this project's boat as ArduPilot's JSON physics, a separate
process: the onboard package never imports the simulator) on the JSON port of a claimed
SITL instance, then `ardurover` with the shipped `ardupilot-rover.parm` and its radio
(RC7, the RC Override Enable switch, high from boot), runs the companion on the
firmware's SERIAL0 and plays the operator on SERIAL1: waits for the estimator's local
origin, uploads the demo mission (as latitude/longitude: ArduPilot refuses local
frames), arms (retried: the firmware refuses for its first seconds), MANUAL, watches,
disarms.

The errors of the summary are measured on the TRUE position: the physics' truth log
(CSV, on the firmware's own clock to the microsecond) at the autopilot timestamp of each
control tick, against the reference the companion flew. The companion's frame is the
firmware's local frame (origin: GPS_GLOBAL_ORIGIN); the physics frame's origin is the
`--home` given to the firmware: the offset between the two is taken out.

Timing: at `--speedup N` the firmware runs N times faster than the wall clock (or
slower, on a busy machine: it waits for every physics frame), so the companion runs on
the autopilot's clock (`runner.AutopilotClock`, read off its messages' time_boot_ms) with
odometry timing (one control tick per state sample, timed by the samples). Its timers
and failsafes count firmware seconds there: the stale-state failsafe (0.2 s), heartbeat
loss (5 s) and its own 1 Hz heartbeat, which feeds the firmware's GCS failsafe
(FS_GCS_TIMEOUT, on the firmware's clock) as it would on a boat. A wall-clock failsafe
would trip whenever the machine stalls the firmware, although no firmware time, and so
no boat motion, passed. Without `--speedup` the companion keeps the wall clock (realtime
timing), as on a boat.
"""

from __future__ import annotations

import asyncio
import contextlib
import csv
import dataclasses
import math
import shutil
import signal
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from usv_companion.config.companion import CompanionConfig, CompanionSettings
from usv_companion.config.loader import config_dir
from usv_companion.errors import UsageError
from usv_companion.mavlink.link import LinkUrl
from usv_companion.service.firmware import (
    FirmwareLauncher,
    FirmwareMissing,
    FirmwareOptions,
    claim_instance,
    find_firmware,
    free_udp_port,
    stop_process,
)
from usv_companion.service.logs import TICK_FIELDS
from usv_companion.service.operator import Operator, read_checked_mission
from usv_companion.service.runner import AutopilotClock, CompanionService
from usv_companion.service.sitl import (
    DEMO_MISSION,
    LOOPBACK,
    PARAM_FILES,
    FlyTimes,
    SitlOptions,
    _drain,
    _fly,
    _sim_port,
    _status_printer,
    _Stopped,
    _summary,
    _wait_or_stop,
    print_summary,
)
from usv_companion.trajectory.geodesy import geodetic_to_ned

PHYSICS_START_TIMEOUT_S = 30.0
FIRMWARE_TIMES = FlyTimes(start_s=60.0, mirror_s=120.0, upload_attempts=5, arm_s=60.0,
                          name="the firmware", end_per_path_s=5.0)
"""Wall-clock bounds (the estimator's origin comes 15-20 s of firmware time after boot;
on a busy machine the firmware runs slower than the wall clock, whatever --speedup)."""
POSITION_WINDOW_S = 30.0  # SPEC 8: position errors from 30 s of the path on
COL = {name: i for i, name in enumerate(TICK_FIELDS)}
__all__ = ["run_sitl_firmware", "true_position_errors"]


@dataclasses.dataclass
class TrueErrors:
    rms: float | None
    max: float | None
    samples: int


def at_speedup(settings: CompanionSettings, speedup: float) -> CompanionSettings:
    """The settings for a firmware at `speedup` N: the way from a command to its echo (this
    process, the sockets) is wall time, N times as many firmware seconds, so the effect
    check's window and timeout, counted on the firmware's clock, widen by N (a wrong
    SYSID_MYGCS is still caught, within N x timeout_s of firmware time)."""
    e = settings.effect_check
    return dataclasses.replace(settings, effect_check=dataclasses.replace(
        e, timeout_s=e.timeout_s * speedup, lag_s=e.lag_s * speedup))


def read_truth(path: Path) -> dict[str, np.ndarray]:
    """The physics' truth log as columns (t is the firmware's clock, seconds)."""
    with open(path, newline="", encoding="ascii") as fh:
        r = csv.reader(fh)
        header = next(r)
        rows = [[float(v) for v in row] for row in r if len(row) == len(header)]
    data = np.asarray(rows, dtype=float).reshape(-1, len(header))
    return {name: data[:, i] for i, name in enumerate(header)}


def true_position_errors(ticks: list[tuple[float, ...]], truth: dict[str, np.ndarray],
                         offset: tuple[float, float]) -> TrueErrors:
    """Distance from the TRUE position to the reference of each tick from 30 s of the path
    on. `offset` is the companion's frame origin (the firmware's local origin) in the
    physics frame; each tick's truth is interpolated at its sample's autopilot time."""
    sel = [r for r in ticks if r[COL["t"]] >= POSITION_WINDOW_S - 1e-9]
    t = truth["t"]
    sel = [r for r in sel if t[0] <= r[COL["sample_t"]] <= t[-1]]
    if not sel:
        return TrueErrors(None, None, 0)
    ts = np.array([r[COL["sample_t"]] for r in sel])
    n = np.interp(ts, t, truth["north"])
    e = np.interp(ts, t, truth["east"])
    xd = np.array([r[COL["x_d"]] for r in sel]) + offset[0]
    yd = np.array([r[COL["y_d"]] for r in sel]) + offset[1]
    d = np.hypot(n - xd, e - yd)
    return TrueErrors(float(np.sqrt(np.mean(d * d))), float(np.max(d)), len(sel))


async def _start_physics(opt: SitlOptions, port: int, truth: Path) -> asyncio.subprocess.Process:
    return await asyncio.create_subprocess_exec(
        sys.executable, "-m", "sim_bridge.cli", "physics", "--port", str(port), "--seed",
        str(opt.seed), "--disturbances", opt.disturbances, "--fidelity", opt.fidelity,
        "--truth-log", str(truth), "--hold-until-thrust",
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
    )


async def _run(cfg: CompanionConfig, opt: SitlOptions, binary: Path) -> int:
    items = read_checked_mission(opt.mission or config_dir() / DEMO_MISSION, cfg.settings,
                                 "vehicle")
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    speedup = opt.speedup or 1.0
    claim = claim_instance()
    workdir = Path(tempfile.mkdtemp(prefix="usv-firmware-"))
    truth_path = workdir / "truth.csv"
    operator = Operator(LinkUrl("udpin", LOOPBACK, 0))
    await operator.open()
    gcs = operator.link.local_address
    assert gcs is not None
    companion_port = free_udp_port()
    params = opt.params or config_dir() / PARAM_FILES["ardupilot"]
    fw_opt = FirmwareOptions(binary, serial0=companion_port, serial1=gcs[1], speedup=speedup,
                             params=(Path(params),))
    fw = FirmwareLauncher(fw_opt, claim)
    physics: asyncio.subprocess.Process | None = None
    err = bytearray()
    pipes: list[asyncio.Future[None]] = []
    service: CompanionService | None = None
    ticks: list[tuple[float, ...]] = []
    rc, elapsed = 1, 0.0
    try:
        physics = await _start_physics(opt, claim.ports.json, truth_path)
        assert physics.stdout is not None and physics.stderr is not None
        pipes.append(asyncio.ensure_future(_drain(physics.stderr, err)))
        try:
            await _wait_or_stop(_sim_port(physics.stdout, PHYSICS_START_TIMEOUT_S), stop)
        except (asyncio.TimeoutError, TimeoutError, RuntimeError) as exc:
            why = str(exc) if isinstance(exc, RuntimeError) else "did not start in time"
            sys.stderr.write(f"usv-companion --sitl: the physics {why}\n")
            return rc
        pipes.append(asyncio.ensure_future(_drain(physics.stdout)))
        await fw.start()
        settings = dataclasses.replace(
            at_speedup(cfg.settings, speedup), link=f"udpin:{LOOPBACK}:{companion_port}",
            autopilot="ardupilot", timing="odometry" if opt.speedup else "realtime",
        )
        clock: Any = time.monotonic
        observe = None
        if opt.speedup:  # the autopilot's clock: see the module docstring
            clock = AutopilotClock((settings.sysid, settings.autopilot_compid))
            observe = clock.observe
        service = CompanionService(dataclasses.replace(cfg, settings=settings),
                                   on_status=_status_printer(opt), clock=clock,
                                   observe=observe)
        service.on_record = ticks.append
        rc, elapsed = await _fly(service, operator, items, stop, times=FIRMWARE_TIMES)
    except _Stopped:
        rc = 130
    finally:
        operator.close()
        await fw.stop()
        if physics is not None:
            await stop_process(physics)
        await asyncio.gather(*pipes)
        claim.release()
        if rc == 1:
            tail = fw.output_tail().strip()
            if tail:
                sys.stderr.write("firmware said:\n" + tail + "\n")
            if err.strip():
                sys.stderr.write("physics said:\n" + err.decode(errors="replace"))
    try:
        if service is not None:
            summary = _summary(service.core, opt, elapsed)
            summary.update(_true_summary(ticks, truth_path, operator, service, fw_opt))
            summary.update(scenario="sitl-firmware", speedup=speedup, firmware=str(binary),
                           fidelity=opt.fidelity)
            print_summary(summary, opt)
    finally:
        if opt.truth_log is not None and truth_path.is_file():
            with contextlib.suppress(OSError):
                shutil.copyfile(truth_path, opt.truth_log)
        shutil.rmtree(workdir, ignore_errors=True)
    return rc


def _true_summary(ticks: list[tuple[float, ...]], truth_path: Path, operator: Operator,
                  service: CompanionService, fw: FirmwareOptions) -> dict[str, Any]:
    """rms/max position errors on the true position; the estimate's beside them."""
    s = service.cfg.settings
    out: dict[str, Any] = {
        "estimated_rms_position_error_after_30s": None,
        "estimated_max_position_error_after_30s": None,
        "position_error_measured_on": "true position (physics truth log)",
        "true_position_samples": 0,
    }
    m = service.core.metrics
    if m is not None:
        res = m.result(0.0)
        for k in ("rms", "max"):
            key = f"{k}_position_error_after_30s"
            v = res.get(key)
            out[f"estimated_{key}"] = None if v is None else float(v)
    origin = operator.origins.get((s.sysid, s.autopilot_compid))
    if origin is None or not truth_path.is_file():
        out["rms_position_error_after_30s"] = out["max_position_error_after_30s"] = None
        return out
    dn, de = geodetic_to_ned(origin[0], origin[1], fw.home[:2])
    te = true_position_errors(ticks, read_truth(truth_path), (float(dn), float(de)))
    out.update(rms_position_error_after_30s=te.rms, max_position_error_after_30s=te.max,
               true_position_samples=te.samples)
    return out


def run_sitl_firmware(cfg: CompanionConfig, opt: SitlOptions, firmware: str | None) -> int:
    """`--sitl --firmware [PATH]` (PATH empty: $USV_ARDUROVER)."""
    try:
        binary = find_firmware(firmware or None)
    except FirmwareMissing as exc:
        raise UsageError(str(exc)) from None
    if opt.lockstep:
        raise UsageError("--lockstep needs the bundled simulator; with --firmware use "
                         "--speedup N (the firmware paces its physics)")
    if opt.truth_log is not None and not opt.truth_log.parent.is_dir():
        raise UsageError(f"--truth-log: no folder {opt.truth_log.parent}")
    if opt.autopilot != "ardupilot":
        raise UsageError("--firmware runs ArduPilot Rover: --autopilot must be ardupilot")
    if opt.speedup is not None and not math.isfinite(opt.speedup):
        raise UsageError("--speedup must be finite")
    return asyncio.run(_run(cfg, opt, binary))
