"""The mirror and the restart on the real ArduPilot Rover firmware (issue 16), with this
project's boat as its JSON physics (`usv-sim physics`) and the shipped parameter file:

* engaged on the 5.2 demo mission (199 items with home): no `disengaged: new mission`
  (home moves until arming), one engagement, and the MISSION_* traffic on the companion's
  link at most 2 kB/s while nothing changes; then a same-count edit at the autopilot
  (from the ground station's link) is mirrored within 10 s and joined from where the boat
  is, without a disengagement;
* the companion killed (SIGKILL) mid-mission and started again takes the boat on from
  where it is: no more than 0.5 m further off the path (true position) than at the restart.

Clocks: the firmware runs at --speedup SPEEDUP (the restart at real time), the companion
on the wall clock, as on a boat: its mission checks, their bytes per second and the 10 s
bound are on its clock (at a speed-up the firmware answers each request sooner than at
real time; the real-time read time of the demo mission is in docs/benchmarks.md). Path
times and the boat's drift are on the firmware's clock.

Runs when USV_ARDUROVER names an `ardurover` SITL binary (`.ci/run` sets it); skips with
the reason otherwise."""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import os
import signal
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml
from firmware_support import FIRMWARE_BINARY, requires_firmware
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from test_restart_resume import companion_config

from usv_companion.autopilots import make_profile
from usv_companion.autopilots.ardupilot import ArduPilotProfile
from usv_companion.config.companion import load_companion
from usv_companion.config.loader import config_dir
from usv_companion.mavlink.codec import Decoder
from usv_companion.mavlink.link import LinkUrl
from usv_companion.mavlink.mission_files import read_wpl
from usv_companion.service.firmware import (
    LOOPBACK,
    FirmwareLauncher,
    FirmwareOptions,
    claim_instance,
    free_udp_port,
    stop_process,
)
from usv_companion.service.operator import Operator, upload_items
from usv_companion.service.runner import AutopilotClock, CompanionService
from usv_companion.service.sitl import _sim_port
from usv_companion.service.sitl_firmware import at_speedup, read_truth
from usv_companion.trajectory.from_mission import mission_to_trajectory, to_global_items
from usv_companion.trajectory.geodesy import geodetic_to_ned

BINARY = FIRMWARE_BINARY
pytestmark = requires_firmware
SPEEDUP = 4.0
RESTART_SPEEDUP = 1.0  # the restart at real time: the new process's start-up (seconds of
# the wall clock) is part of the time the boat drifts, as on a boat
VEHICLE = (1, 1)
MANUAL = ArduPilotProfile.modes["MANUAL"]
BUDGET_B_S = 2000.0  # issue 16: mission traffic while nothing changes
MIRROR_WITHIN_S = 10.0  # issue 16: a same-count edit while engaged is mirrored within this
OFF_PATH_GAIN_M = 0.5  # issue 16: no further off the path than this after a restart
STEADY_S = 120.0  # firmware seconds engaged with nothing changing
KILL_AT_S = 45.0  # firmware seconds after engaging (as in the report)
DOWN_S = 3.0  # firmware seconds the companion is away
WATCH_S = 20.0  # firmware seconds watched after the restart
RESTART_GCS_TIMEOUT_S = 15.0  # FS_GCS_TIMEOUT for the restart (ArduPilot's default: 5 s)
BOOT_S = 120.0  # wall bound of boot, EKF origin, upload, arming
STEP_S = 0.05
TAIL_BYTES = 4096


def _profile() -> ArduPilotProfile:
    cfg = load_companion()
    return make_profile("ardupilot", cfg.settings, cfg.thrusters)


PROFILE = _profile()


def demo():
    return read_wpl(config_dir() / "missions" / "paper-5.2.waypoints")


class Rig:
    """ardurover (JSON physics, shipped .parm, radio RC7 high) + `usv-sim physics` with a
    truth log + a ground station on SERIAL1; the companion's UDP port for SERIAL0."""

    def __init__(self, tmp: Path, speedup: float = SPEEDUP,
                 params: dict[str, float] | None = None) -> None:
        self.tmp = tmp
        self.speedup = speedup
        self.params = params or {}
        self.truth = tmp / "truth.csv"
        self.companion_port = free_udp_port()
        self.claim = claim_instance()
        self.op = Operator(LinkUrl("udpin", LOOPBACK, 0))
        self.fw: FirmwareLauncher | None = None
        self.physics: asyncio.subprocess.Process | None = None
        self._drain: asyncio.Future | None = None

    async def __aenter__(self) -> Rig:
        await self.op.open()
        gcs = self.op.link.local_address
        self.physics = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "sim_bridge.cli", "physics", "--port",
            str(self.claim.ports.json), "--seed", "0", "--disturbances", "paper-5.2",
            "--truth-log", str(self.truth), "--hold-until-thrust",
            stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.DEVNULL)
        await _sim_port(self.physics.stdout, 60.0)
        self._drain = asyncio.ensure_future(self.physics.stdout.read())
        opt = FirmwareOptions(Path(BINARY), serial0=self.companion_port, serial1=gcs[1],
                              speedup=self.speedup,
                              params=(config_dir() / "autopilots" / "ardupilot-rover.parm",),
                              extra_params=self.params)
        self.fw = FirmwareLauncher(opt, self.claim)
        await self.fw.start()
        await self.op.wait_heartbeat(VEHICLE, 60.0)
        return self

    async def __aexit__(self, *exc) -> None:
        self.op.close()
        if self.fw is not None:
            await self.fw.stop()
        if self.physics is not None:
            await stop_process(self.physics)
        if self._drain is not None:
            with contextlib.suppress(Exception):
                await self._drain
        self.claim.release()

    async def upload(self, items) -> None:
        origin = await self.op.local_origin(VEHICLE, BOOT_S)
        self.origin = origin
        for _ in range(10):  # "no space" in the first seconds after boot
            result, text = await upload_items(self.op, PROFILE.mission_for_upload(items),
                                              VEHICLE, ArduPilotProfile, 30.0, lambda s: None)
            if result == 0:
                return
            await asyncio.sleep(2.0)
        raise AssertionError(f"upload refused: {text}")

    async def arm_manual(self) -> None:
        end = time.monotonic() + BOOT_S
        while await self.op.arm(VEHICLE, True) != mavlink.MAV_RESULT_ACCEPTED:
            assert time.monotonic() < end, "the firmware refused to arm"
            await asyncio.sleep(1.0)
        while await self.op.set_mode(VEHICLE, MANUAL) != mavlink.MAV_RESULT_ACCEPTED:
            assert time.monotonic() < end, "the firmware refused MANUAL"
            await asyncio.sleep(1.0)

    def fw_time(self) -> float:
        """The firmware's clock: the newest physics frame's time in the truth log."""
        try:
            with open(self.truth, "rb") as fh:
                fh.seek(0, os.SEEK_END)
                fh.seek(max(0, fh.tell() - TAIL_BYTES))
                lines = fh.read().splitlines()
        except OSError:
            return 0.0
        for ln in reversed(lines[1:]):
            with contextlib.suppress(ValueError, IndexError):
                return float(ln.split(b",")[1])
        return 0.0

    def local_truth(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(t firmware s, north, east) of the true position in the firmware's local frame
        (its EKF origin), as the companion's path is."""
        tr = read_truth(self.truth)
        dn, de = geodetic_to_ned(self.origin[0], self.origin[1], self.fw.opt.home[:2])
        return tr["t"], tr["north"] - float(dn), tr["east"] - float(de)


async def until(cond, timeout: float, what: str) -> float:
    t0 = time.monotonic()
    while not cond():
        assert time.monotonic() - t0 < timeout, f"not within {timeout:g} s: {what}"
        await asyncio.sleep(STEP_S)
    return time.monotonic() - t0


class MissionBytes:
    """Bytes of the MISSION_* frames on the companion's link, both ways."""

    def __init__(self, service: CompanionService) -> None:
        self.total = 0
        self.rx_dec: dict = {}
        self.tx_dec = Decoder()
        recv, send = service._on_datagram, service.link.send

        def on_datagram(data: bytes, addr) -> None:
            self._count(self.rx_dec.setdefault(addr, Decoder()), data)
            recv(data, addr)

        def on_send(data: bytes) -> None:
            self._count(self.tx_dec, data)
            send(data)

        service._on_datagram, service.link.send = on_datagram, on_send

    def _count(self, dec: Decoder, data: bytes) -> None:
        for m in dec.decode(data):
            if m.get_type().startswith("MISSION_"):
                self.total += len(m.get_msgbuf())


def test_firmware_long_engaged_run_keeps_its_mission_and_a_same_count_edit_is_joined(tmp_path):
    asyncio.run(_long_run_and_edit(tmp_path))


async def _long_run_and_edit(tmp: Path) -> None:
    cfg = load_companion()
    async with Rig(tmp) as rig:
        # as `--sitl --firmware --speedup` runs it: on the firmware's clock (a stalled test
        # process is no stale state), the effect check widened by the speed-up
        s = replace(at_speedup(cfg.settings, SPEEDUP), autopilot="ardupilot",
                    link=f"udpin:{LOOPBACK}:{rig.companion_port}", timing="odometry")
        clock = AutopilotClock((s.sysid, s.autopilot_compid))
        service = CompanionService(dataclasses.replace(cfg, settings=s), clock=clock,
                                   observe=clock.observe)
        traffic = MissionBytes(service)
        stop = asyncio.Event()
        task = asyncio.create_task(service.run(stop))
        core = service.core
        try:
            items = demo()
            await rig.upload(items)
            await until(lambda: core.mission_source == "autopilot", BOOT_S, "mirrored")
            await rig.arm_manual()
            await until(lambda: core.engaged, BOOT_S, "engaged")
            t_engaged = core.sample.t
            b0, w0 = traffic.total, core.sample.t  # per firmware second, as on a boat
            await until(lambda: core.sample.t - t_engaged >= STEADY_S, 3 * STEADY_S,
                        "120 s engaged")
            rate = (traffic.total - b0) / (core.sample.t - w0)
            events = list(core.events)
            assert not any("new mission" in e or e.startswith("disengaged") for e in events), events
            assert sum(e.startswith("engaged:") for e in events) == 1, events
            assert rate <= BUDGET_B_S, f"{rate:.0f} B/s of mission traffic while nothing changed"
            assert traffic.total > b0, "no mission check at all while engaged"
            # a same-count edit: the waypoints 20 s of path ahead of the boat and on, 1 m east
            t_before = core.t_traj
            ahead = next(i for i, it in enumerate(items) if it.command == 16 and
                         core.trajectory.seq_times.get(i + 1, 0.0) > t_before + 20.0)
            edited = [replace(it, y=it.y + 10_000) if i >= ahead and it.command == 16 else it
                      for i, it in enumerate(items)]
            before = core.mission
            await rig.upload(edited)
            t_up = core.sample.t
            await until(lambda: core.mission != before, 10 * MIRROR_WITHIN_S, "the edit mirrored")
            took = core.sample.t - t_up  # firmware seconds (the wall bound guards a hang)
            assert took <= MIRROR_WITHIN_S, f"the edit mirrored {took:.1f} s after its upload"
            joined = [e for e in core.events if e.startswith("new path joined at")]
            assert joined, list(core.events)[-5:]
            assert core.engaged and not any(e.startswith("disengaged") for e in core.events)
            assert core.t_traj >= t_before, (core.t_traj, t_before)  # on, not from 0
            off = float(joined[-1].split(", ")[-1].split(" m")[0])
            assert off < 1.0, joined[-1]
            print(f"mission traffic {rate:.0f} B/s; edit mirrored {took:.1f} s after upload")
        finally:
            stop.set()
            await task


def test_firmware_restart_mid_mission_takes_the_boat_on_from_where_it_is(tmp_path):
    asyncio.run(_restart(tmp_path))


async def _companion(cfg_path: Path, state: Path, log: Path) -> asyncio.subprocess.Process:
    with open(log, "ab") as fh:  # its log (events, whole) for the failure report
        return await asyncio.create_subprocess_exec(
            sys.executable, "-m", "usv_companion.cli", "--config", str(cfg_path),
            "--state-dir", str(state), "--autopilot", "ardupilot", "--quiet",
            stdout=asyncio.subprocess.DEVNULL, stderr=fh)


async def _restart(tmp: Path) -> None:
    cfg_path = companion_config(tmp)
    data = yaml.safe_load(cfg_path.read_text())
    state = tmp / "state"
    state.mkdir()
    # The new process's start-up (wall seconds, more on a busy machine) must not race
    # ArduPilot's GCS failsafe (FS_GCS_TIMEOUT 5 s after the last heartbeat, 3 s of it spent
    # down): a restart slower than that ends in the failsafe's mode, where the companion
    # waits for the operator by design; this test is about the resume after a fast one.
    async with Rig(tmp, RESTART_SPEEDUP, {"FS_GCS_TIMEOUT": RESTART_GCS_TIMEOUT_S}) as rig:
        data["companion"]["link"] = f"udpin:{LOOPBACK}:{rig.companion_port}"
        cfg_path.write_text(yaml.safe_dump(data))
        log = tmp / "companion.log"
        proc = await _companion(cfg_path, state, log)
        try:
            items = demo()
            await rig.upload(items)
            await rig.arm_manual()
            progress = state / "progress.yaml"
            await until(progress.exists, BOOT_S, "engaged (progress written)")
            t_engaged = rig.fw_time()
            await until(lambda: rig.fw_time() - t_engaged >= KILL_AT_S,
                        3 * KILL_AT_S, "45 s engaged")
            os.kill(proc.pid, signal.SIGKILL)
            await proc.wait()
            t_kill = rig.fw_time()
            await until(lambda: rig.fw_time() - t_kill >= DOWN_S, 10 * DOWN_S,
                        "down 3 s")
            t_restart = rig.fw_time()
            proc = await _companion(cfg_path, state, log)
            try:
                await until(lambda: any(t.startswith("resumed at")
                                        for t in rig.op.statustexts), BOOT_S, "resumed")
            except AssertionError as exc:
                raise AssertionError(f"{exc}\n{log.read_text()[-3000:]}") from None
            t_resumed = rig.fw_time()  # the new process has the boat again (its start-up
            # took a few wall seconds: SPEEDUP times that on the firmware's clock)
            await until(lambda: rig.fw_time() - t_resumed >= WATCH_S, 10 * WATCH_S,
                        "20 s after the restart")
        finally:
            with contextlib.suppress(ProcessLookupError):
                proc.kill()
            await proc.wait()
        saved = yaml.safe_load(progress.read_text())
        origin = rig.origin
        t, n, e = rig.local_truth()
    m = load_companion().settings.mission
    traj = mission_to_trajectory(
        to_global_items(PROFILE.mission_for_upload(items), origin), origin,
        tuple(saved["start"]), m.default_speed, m.far_threshold_m, skip_home=True,
        max_speed=m.max_speed)

    def off(k: int) -> float:
        return float(traj.distances((n[k], e[k]), 0.02)[1].min())

    def at(t_fw: float) -> int:
        return int(np.searchsorted(t, t_fw))

    before = max(off(k) for k in range(at(t_kill - 10.0), at(t_kill), 20))
    k0 = at(t_resumed)
    off0 = off(k0)
    worst = max(off(k) for k in range(k0, at(t_resumed + WATCH_S), 20))
    resumed = next(x for x in rig.op.statustexts if x.startswith("resumed at"))
    print(f"{resumed}; off the path: at most {before:.2f} m in the 10 s before the kill, "
          f"{off(at(t_restart)):.2f} m at the new start, {off0:.2f} m when it resumed, "
          f"at most {worst:.2f} m in the {WATCH_S:g} s after")
    assert before < OFF_PATH_GAIN_M, "the path rebuilt here is not the one flown"
    # the transient after the resume (docs/design.md "Taking a path on part-way")
    assert worst <= off0 + OFF_PATH_GAIN_M, (
        f"{off0:.2f} m off when it resumed, {worst:.2f} m at most in the {WATCH_S:g} s "
        f"after: more than {OFF_PATH_GAIN_M} m further off ({resumed})")
