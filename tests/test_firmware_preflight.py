"""`usv-companion preflight --link tcp:...` against the real ArduPilot Rover firmware's own
TCP port (issue 16): with no --serial0 the firmware waits for a connection on TCP
5760 + 10 N. Its radio (SITL's RC input) holds chan7 low, then high: preflight exits 1
naming the RC Override Enable switch, then 0 (READY).

Runs when USV_ARDUROVER names an `ardurover` SITL binary (`.ci/run` sets it); skips with
the reason otherwise. ArduPilot's own boat physics (`--model motorboat-skid`): preflight
reads parameters and RC state only, nothing moves."""

from __future__ import annotations

import asyncio
import subprocess
import sys
import tempfile
from pathlib import Path

from firmware_support import FIRMWARE_BINARY, requires_firmware

from usv_companion.config.loader import config_dir
from usv_companion.service.firmware import (
    LOOPBACK,
    SitlRadio,
    claim_instance,
    default_params_dir,
    stop_process,
)

BINARY = FIRMWARE_BINARY
pytestmark = requires_firmware
SWITCH, LOW, HIGH = 7, 1000, 1900
PREFLIGHT_TIMEOUT_S = 60  # the firmware boots in a few seconds; preflight waits this long
SKID_DEFAULTS = ("rover.parm", "motorboat.parm", "rover-skid.parm")


def preflight(port: int) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "usv_companion.cli", "preflight", "--link",
         f"tcp:{LOOPBACK}:{port}", "--timeout", str(PREFLIGHT_TIMEOUT_S)],
        capture_output=True, text=True, timeout=2 * PREFLIGHT_TIMEOUT_S)


async def _run(workdir: Path) -> tuple[subprocess.CompletedProcess, subprocess.CompletedProcess]:
    binary = Path(BINARY)
    params = default_params_dir(binary)
    assert params is not None, f"no params/ beside {binary}"
    defaults = [params / f for f in SKID_DEFAULTS]
    defaults.append(config_dir() / "autopilots" / "ardupilot-rover.parm")
    with claim_instance() as claim:
        radio = SitlRadio(claim.ports.rc_in, {SWITCH: LOW})
        radio.start()
        proc = await asyncio.create_subprocess_exec(
            str(binary), "-w", "--model", "motorboat-skid", "-I", str(claim.instance),
            "--defaults", ",".join(str(p) for p in defaults),
            "--rc-in-port", str(claim.ports.rc_in), cwd=workdir,
            stdin=asyncio.subprocess.DEVNULL, stdout=asyncio.subprocess.DEVNULL,
            stderr=asyncio.subprocess.DEVNULL)
        try:
            low = await asyncio.to_thread(preflight, claim.ports.tcp)
            radio.set(SWITCH, HIGH)
            await asyncio.sleep(0.5)  # a few radio packets: ArduPilot reads RC at 50 Hz
            high = await asyncio.to_thread(preflight, claim.ports.tcp)
        finally:
            radio.close()
            await stop_process(proc)
    return low, high


def test_preflight_over_the_firmwares_tcp_port_names_the_switch_low_then_is_ready():
    with tempfile.TemporaryDirectory(prefix="usv-preflight-fw-") as d:
        low, high = asyncio.run(_run(Path(d)))
    assert low.returncode == 1, low.stdout + low.stderr
    assert "parameters read" in low.stdout  # the verdict, not a failure to connect
    wrong = [ln for ln in low.stdout.splitlines() if ln.startswith("WRONG")]
    assert len(wrong) == 1 and "chan7" in wrong[0] and "RC7_OPTION 46" in wrong[0], low.stdout
    assert "is low (1000 us)" in wrong[0]
    assert "NOT READY" in low.stdout
    assert high.returncode == 0, high.stdout + high.stderr
    assert "READY: all" in high.stdout and "is high" in high.stdout, high.stdout
