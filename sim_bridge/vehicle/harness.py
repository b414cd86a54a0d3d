"""Run `usv-sim serve` as a subprocess and talk to it with pymavlink (tests and tools).

`SimProcess` starts the real command on free ports (`--listen 127.0.0.1:0`, the bound port
is read from its start line), and always stops it (SIGTERM, then SIGKILL). `MavPeer` wraps
a pymavlink UDP connection with bounded waits. Nothing here is used by the simulator.
"""

from __future__ import annotations

import math
import os
import re
import select
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import yaml

from sim_bridge.vehicle.config import default_sim_config_path

os.environ.setdefault("MAVLINK20", "1")  # pymavlink's mavutil picks the v2 dialect from this
from pymavlink import mavutil  # noqa: E402

DIALECT = "ardupilotmega"
START_TIMEOUT_S = 60.0  # a ceiling against a hang: at load 7 on 2 cores a start took over 15 s
STOP_TIMEOUT_S = 5.0
LISTEN_RE = re.compile(r"listening on udp (?P<host>[^\s:]+):(?P<port>\d+)")
GCS_IDS = (255, 190)  # MAVLink GCS convention: sysid 255, MAV_COMP_ID_MISSIONPLANNER
COMPANION_COMPID = 191  # MAV_COMP_ID_ONBOARD_COMPUTER (SPEC 9)
POLL_S = 0.05
INT32_MAX = 0x7FFFFFFF


def sim_config(directory: Path, **changes: Any) -> Path:
    """A copy of the shipped config/sim.yaml in `directory` with dotted-key changes
    (`lockstep__step_timeout_s=30.0` sets sim.lockstep.step_timeout_s); returns its path."""
    data = yaml.safe_load(default_sim_config_path().read_text())
    for dotted, value in changes.items():
        node = data["sim"]
        *path, last = dotted.split("__")
        for k in path:
            node = node[k]
        node[last] = value
    p = directory / "sim.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


class SimProcess:
    """`usv-sim serve ARGS...` in a subprocess; a context manager that always cleans up."""

    def __init__(self, args: Sequence[str] = (), cwd: str | Path | None = None) -> None:
        self.args = list(args)
        self.cwd = cwd
        self.proc: subprocess.Popen[str] | None = None
        self.start_line = ""
        self.port = 0
        self.returncode: int | None = None
        self.output = ""

    def start(self) -> SimProcess:
        listen = ["--listen", "127.0.0.1:0"]
        cmd = [sys.executable, "-m", "sim_bridge.cli", "serve", *listen, *self.args]
        self.proc = subprocess.Popen(
            cmd, cwd=self.cwd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            stderr=subprocess.PIPE, text=True,
        )
        assert self.proc.stdout is not None
        ready, _, _ = select.select([self.proc.stdout], [], [], START_TIMEOUT_S)
        line = self.proc.stdout.readline() if ready else ""
        m = LISTEN_RE.search(line)
        if m is None:
            self.stop()
            raise RuntimeError(f"usv-sim serve did not start: {line!r} {self.output!r}")
        self.start_line = line.strip()
        self.port = int(m.group("port"))
        return self

    def control(self, line: str, timeout: float = START_TIMEOUT_S) -> None:
        """Send a `--control-stdin` line and wait for its answer; AssertionError if refused."""
        p = self.proc
        assert p is not None and p.stdin is not None and p.stdout is not None
        p.stdin.write(line + "\n")
        p.stdin.flush()
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            ready, _, _ = select.select([p.stdout], [], [], deadline - time.monotonic())
            if not ready:
                break
            answer = p.stdout.readline()
            if "control:" in answer:
                assert answer.strip().endswith("control: ok"), answer
                return
        raise AssertionError(f"no answer to control line {line!r}")

    @property
    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self, sig: int = signal.SIGTERM) -> int | None:
        """Signal it, wait, kill if needed; returns the exit code."""
        p = self.proc
        if p is None:
            return self.returncode
        if p.poll() is None:
            p.send_signal(sig)
            try:
                out, err = p.communicate(timeout=STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                p.kill()
                out, err = p.communicate()
        else:
            out, err = p.communicate()
        self.output = (out or "") + (err or "")
        self.returncode = p.returncode
        self.proc = None
        return self.returncode

    def __enter__(self) -> SimProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


class MavPeer:
    """A pymavlink UDP peer with bounded waits."""

    def __init__(self, url: str, sysid: int, compid: int) -> None:
        self.conn: Any = mavutil.mavlink_connection(
            url, source_system=sysid, source_component=compid, dialect=DIALECT
        )
        self.mav: Any = self.conn.mav

    @classmethod
    def gcs(cls) -> MavPeer:
        """A ground station listening on a free port (pass `port` as `--gcs`)."""
        return cls("udpin:127.0.0.1:0", *GCS_IDS)

    @classmethod
    def to(cls, port: int, sysid: int, compid: int) -> MavPeer:
        """A peer that sends to the simulator's listen port first (udpout)."""
        return cls(f"udpout:127.0.0.1:{port}", sysid, compid)

    @property
    def port(self) -> int:
        return int(self.conn.port.getsockname()[1])

    def ensure_linked(self, timeout: float = 3.0) -> None:
        """A udpin peer can only send once it has heard from the simulator: wait for that."""
        if getattr(self.conn, "udp_server", False) and not self.conn.clients:
            self.wait("HEARTBEAT", timeout=timeout)

    def recv(self, timeout: float) -> Any:
        return self.conn.recv_match(blocking=True, timeout=timeout)

    def wait(
        self,
        types: str | Sequence[str],
        cond: Callable[[Any], bool] | None = None,
        timeout: float = 3.0,
    ) -> Any:
        """The next message of `types` satisfying `cond`; AssertionError on timeout."""
        wanted = {types} if isinstance(types, str) else set(types)
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise AssertionError(f"no {sorted(wanted)} within {timeout} s")
            m = self.conn.recv_match(type=list(wanted), blocking=True, timeout=min(left, POLL_S))
            if m is not None and (cond is None or cond(m)):
                return m

    def collect(self, duration: float, types: str | Sequence[str] | None = None) -> list[Any]:
        """Everything (of `types`) received during `duration` seconds."""
        wanted = None if types is None else ({types} if isinstance(types, str) else set(types))
        out = []
        deadline = time.monotonic() + duration
        while (left := deadline - time.monotonic()) > 0:
            m = self.conn.recv_match(blocking=True, timeout=min(left, POLL_S))
            if m is not None and m.get_type() != "BAD_DATA":
                if wanted is None or m.get_type() in wanted:
                    out.append(m)
        return out

    def drain(self) -> list[Any]:
        """Messages already buffered, without waiting."""
        out = []
        while (m := self.conn.recv_match(blocking=False)) is not None:
            out.append(m)
        return out

    def command(
        self,
        command: int,
        *params: float,
        target: tuple[int, int] = (1, 1),
        timeout: float = 3.0,
        as_int: bool = False,
    ) -> Any:
        """Send COMMAND_LONG (or COMMAND_INT) and return its COMMAND_ACK."""
        self.ensure_linked(timeout)
        p = [*params, *([0.0] * (7 - len(params)))]
        if as_int:  # NaN in param5/6 is INT32_MAX ("unset") in COMMAND_INT's integer fields
            x, y = (int(q) if math.isfinite(q) else INT32_MAX for q in p[4:6])
            self.mav.command_int_send(*target, 0, command, 0, 0, p[0], p[1], p[2], p[3], x, y, p[6])
        else:
            self.mav.command_long_send(*target, command, 0, *p)
        return self.wait("COMMAND_ACK", lambda m: m.command == command, timeout)

    def close(self) -> None:
        self.conn.close()
