"""Real ArduPilot Rover SITL firmware for tests: a booted `ardurover` with this project's
boat as its physics, on free ports, with a ground-station link and its radio.

Use (the tests that need it skip, with the reason, when there is no binary)::

    from firmware_support import FirmwareRig, firmware_binary, firmware_rig  # noqa: F401

    def test_x(firmware_binary):                 # the fixture skips without a binary
        async def go():
            async with firmware_rig(firmware_binary, speedup=5) as rig:
                await rig.wait_origin()          # the estimator's origin (15-20 s boot)
                ...                              # rig.gcs is an Operator (sysid 255)
        asyncio.run(go())

`firmware_binary` (session fixture): the binary named by $USV_ARDUROVER (`.ci/run` sets
it to ../shared/ardupilot/ardurover when that file exists), else the test is skipped.

`firmware_rig(binary, *, speedup, seed, disturbances, fidelity, switches, params,
companion_link)` starts, on a claimed SITL instance (`-I N`, lock file + probed ports,
never shared with a parallel run): `usv-sim physics` on the instance's JSON port with a
truth log, then `ardurover` (its own temporary folder, `-w`, ArduPilot's SITL
`rover.parm`, then `params` (default: the shipped `ardupilot-rover.parm`)) with SERIAL1
sent to the rig's ground station `rig.gcs` and SERIAL0 sent to `rig.companion_port` (a
free UDP port: run a `CompanionService` with `rig.companion_url` (at a speed-up on the
firmware's clock: `clock = AutopilotClock(VEHICLE)`, `CompanionService(cfg, clock=clock,
observe=clock.observe)` with `timing: odometry`), or listen there yourself;
`companion_link=False` leaves SERIAL0 on TCP `rig.ports.tcp` instead, where the firmware
waits for a client before it starts). The radio `rig.radio` starts before
the firmware (chan7, the RC Override Enable switch, high by default: `switches` sets
others, e.g. {7: 1000}); `rig.radio.set(ch, pwm)` moves a stick or switch.
`rig.truth()` reads the truth log (columns of `sim_bridge.physics.protocol.TRUTH_FIELDS`;
`t` is the firmware's clock, as in its time_boot_ms). Everything is stopped and removed
on exit, and the firmware's output is in `rig.output()` for failure messages.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import shutil
import signal
import subprocess
import sys
import tempfile
from collections.abc import AsyncIterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from usv_companion.config.loader import config_dir
from usv_companion.mavlink.link import LinkUrl
from usv_companion.service.firmware import (
    ENV_BINARY,
    FirmwareLauncher,
    FirmwareMissing,
    FirmwareOptions,
    InstancePorts,
    SitlRadio,
    claim_instance,
    find_firmware,
    free_udp_port,
    stop_process,
)
from usv_companion.service.operator import Operator
from usv_companion.service.sitl import SIM_LISTEN_RE

VEHICLE = (1, 1)
PHYSICS_START_S = 30.0
HEARTBEAT_S = 60.0  # wall seconds for the first HEARTBEAT (a loaded machine boots slowly)
ORIGIN_S = 180.0  # wall seconds for the estimator's origin (15-20 s of firmware time)
SHIPPED_PARM = "autopilots/ardupilot-rover.parm"
FIRMWARE_BINARY = os.environ.get(ENV_BINARY, "")
"""The path $USV_ARDUROVER names ("" when unset)."""
requires_firmware = pytest.mark.skipif(
    not (FIRMWARE_BINARY and Path(FIRMWARE_BINARY).is_file()),
    reason=f"no ArduPilot Rover SITL binary: set {ENV_BINARY}=path/to/ardurover "
           "(.ci/run does when ../shared/ardupilot/ardurover exists)")
"""The mark of a module (or test) that runs the real firmware: skipped, with the reason,
when $USV_ARDUROVER names no file."""


def run_session(cmd: list[str], timeout: float) -> subprocess.CompletedProcess:
    """`subprocess.run(cmd, capture_output=True, text=True)` in a new session: past
    `timeout`, the whole session (the command and the firmware and physics it started) is
    killed, not only the command, so nothing keeps loading the machine; then the
    TimeoutExpired is raised as subprocess.run would."""
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGKILL)
        p.communicate()
        raise
    finally:
        with contextlib.suppress(ProcessLookupError):  # anything it left behind
            os.killpg(p.pid, signal.SIGKILL)
    return subprocess.CompletedProcess(cmd, p.returncode, out, err)


@pytest.fixture(scope="session")
def firmware_binary() -> Path:
    """$USV_ARDUROVER, or skip: these tests need a real ArduPilot Rover SITL binary."""
    if not os.environ.get(ENV_BINARY):
        pytest.skip(f"no ArduPilot SITL binary: set ${ENV_BINARY} to an ardurover build "
                    "(.ci/run sets it to ../shared/ardupilot/ardurover when present)")
    try:
        return find_firmware()
    except FirmwareMissing as exc:
        pytest.skip(str(exc))


@dataclass
class FirmwareRig:
    launcher: FirmwareLauncher
    physics: asyncio.subprocess.Process
    gcs: Operator
    truth_path: Path
    companion_port: int | None
    home: tuple[float, float]
    physics_output: str = ""  # what usv-sim physics printed (set when the rig is closed)

    @property
    def ports(self) -> InstancePorts:
        return self.launcher.ports

    @property
    def radio(self) -> SitlRadio:
        return self.launcher.radio

    @property
    def companion_url(self) -> str:
        assert self.companion_port is not None
        return f"udpin:127.0.0.1:{self.companion_port}"

    def output(self) -> str:
        return self.launcher.output_tail()

    async def wait_heartbeat(self) -> None:
        await self.gcs.wait_heartbeat(VEHICLE, HEARTBEAT_S)

    async def wait_origin(self) -> tuple[float, float]:
        """The estimator's local origin (GPS_GLOBAL_ORIGIN): the firmware is ready for
        missions, arming and LOCAL_POSITION_NED."""
        await self.wait_heartbeat()
        return await self.gcs.local_origin(VEHICLE, ORIGIN_S)

    def truth(self) -> dict[str, object]:
        from usv_companion.service.sitl_firmware import read_truth

        return read_truth(self.truth_path)  # type: ignore[return-value]


@contextlib.asynccontextmanager
async def firmware_rig(binary: Path, *, speedup: float = 5.0, seed: int = 0,
                       disturbances: str = "calm", fidelity: str = "ideal",
                       switches: dict[int, int] | None = None,
                       params: Path | None = None,
                       companion_link: bool = True) -> AsyncIterator[FirmwareRig]:
    claim = claim_instance()
    work = Path(tempfile.mkdtemp(prefix="firmware-rig-"))
    truth = work / "truth.csv"
    gcs = Operator(LinkUrl("udpin", "127.0.0.1", 0))
    await gcs.open()
    address = gcs.link.local_address
    assert address is not None
    companion_port = free_udp_port() if companion_link else None
    opt = FirmwareOptions(binary, serial0=companion_port, serial1=address[1],
                          speedup=speedup,
                          params=(params or config_dir() / SHIPPED_PARM,), switches=switches)
    launcher = FirmwareLauncher(opt, claim)
    physics = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "sim_bridge.cli", "physics", "--port", str(claim.ports.json),
        "--seed", str(seed), "--disturbances", disturbances, "--fidelity", fidelity,
        "--truth-log", str(truth), "--hold-until-thrust",
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT)
    drain: asyncio.Future[bytes] | None = None
    rig: FirmwareRig | None = None
    try:
        assert physics.stdout is not None
        line = await asyncio.wait_for(physics.stdout.readline(), PHYSICS_START_S)
        assert SIM_LISTEN_RE.search(line), f"usv-sim physics did not start: {line!r}"
        drain = asyncio.ensure_future(physics.stdout.read())
        await launcher.start()
        rig = FirmwareRig(launcher, physics, gcs, truth, companion_port, opt.home[:2])
        yield rig
    finally:
        gcs.close()
        await (rig.launcher if rig is not None else launcher).stop()
        await stop_process(physics)
        if drain is not None:
            with contextlib.suppress(Exception):
                text = (await drain).decode(errors="replace")
                if rig is not None:
                    rig.physics_output = text
        claim.release()
        shutil.rmtree(work, ignore_errors=True)
