"""systemd integration (issue 5 scope 1): notify protocol, watchdog, unit file."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
UNIT = ROOT / "systemd" / "usv-companion.service"
WATCHDOG_USEC = 200_000  # pings expected every 0.1 s


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_ready_then_watchdog_and_no_ping_while_stalled(tmp_path):
    sock_path = str(tmp_path / "notify.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(sock_path)
    sock.settimeout(0.2)
    env = dict(os.environ, NOTIFY_SOCKET=sock_path, WATCHDOG_USEC=str(WATCHDOG_USEC))
    stall_at, stall_for = 1.5, 2.0
    proc = subprocess.Popen(
        [sys.executable, "-m", "usv_companion.cli", "--quiet",
         "--link", f"udpout:127.0.0.1:{_free_udp_port()}",
         "--inject-fault", f"stall@{stall_at}:{stall_for}"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )
    got: list[tuple[float, str]] = []
    t0 = time.monotonic()  # times below are from READY=1 (start-up time varies with load)
    t_ready = None
    try:
        while time.monotonic() - (t_ready or t0) < 6.0 and time.monotonic() - t0 < 30.0:
            try:
                data = sock.recv(4096)
            except TimeoutError:
                continue
            if t_ready is None and data == b"READY=1":
                t_ready = time.monotonic()
            got.append((time.monotonic() - (t_ready or t0), data.decode()))
        proc.send_signal(signal.SIGTERM)
        proc.wait(10)
        while True:
            try:
                got.append((time.monotonic() - (t_ready or t0), sock.recv(4096).decode()))
            except (TimeoutError, BlockingIOError):
                break
    finally:
        if proc.poll() is None:
            proc.kill()
        sock.close()
    assert proc.returncode == 0, proc.stderr.read().decode()
    msgs = [m for _, m in got]
    assert msgs[0] == "READY=1"
    pings = [t for t, m in got if m == "WATCHDOG=1"]
    assert len(pings) > 20
    gaps = [b - a for a, b in zip(pings, pings[1:])]
    interval = WATCHDOG_USEC / 1e6 / 2
    normal = sorted(gaps)[len(gaps) // 2]
    assert abs(normal - interval) < 0.03, normal  # pinged at half WATCHDOG_USEC
    stall_gaps = [g for g in gaps if g > 1.0]
    assert len(stall_gaps) == 1 and stall_gaps[0] >= stall_for - 0.1  # silent while stalled
    assert max(pings) > stall_at + stall_for + 1.0  # and pinging again afterwards
    assert "STOPPING=1" in msgs


def test_unit_file_verifies():
    analyze = shutil.which("systemd-analyze")
    if analyze is None:
        pytest.skip("systemd-analyze not installed (Debian package 'systemd')")
    exe = shutil.which("usv-companion") or str(Path(sys.executable).with_name("usv-companion"))
    if not Path(exe).exists():
        pytest.skip("the usv-companion console script is not installed")
    text = UNIT.read_text().replace("/opt/usv-companion/.venv/bin/usv-companion", exe)
    unit = Path("/tmp") / f"usv-companion-verify-{os.getpid()}.service"
    unit.write_text(text)
    try:
        p = subprocess.run([analyze, "verify", str(unit)], capture_output=True, text=True,
                           timeout=60)
    finally:
        unit.unlink()
    problems = [ln for ln in (p.stdout + p.stderr).splitlines()
                if "usv-companion" in ln and ln.strip()]
    assert p.returncode == 0 and not problems, p.stdout + p.stderr


def test_unit_has_required_settings():
    text = UNIT.read_text()
    for needle in ("Type=notify", "WatchdogSec=", "Restart=on-failure", "NoNewPrivileges=yes",
                   "ProtectSystem=strict", "ProtectHome=yes", "PrivateTmp=yes",
                   "ReadWritePaths=", "SupplementaryGroups=dialout"):
        assert needle in text
