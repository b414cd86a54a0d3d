"""systemd's notify protocol (sd_notify(3)) over $NOTIFY_SOCKET, no dependency.

`READY=1` once the link is up, `WATCHDOG=1` from the control loop itself, so a stalled
loop stops the pings and systemd restarts the service (`WatchdogSec=`).
"""

from __future__ import annotations

import os
import socket

US_PER_S = 1e6


class Notifier:
    """Sends datagrams to $NOTIFY_SOCKET; silently does nothing outside systemd."""

    def __init__(self, env: dict[str, str] | None = None) -> None:
        e = os.environ if env is None else env
        path = e.get("NOTIFY_SOCKET", "")
        self.address: str | None = None
        if path:
            self.address = "\0" + path[1:] if path.startswith("@") else path
        self.sock: socket.socket | None = None
        if self.address is not None:
            self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
            self.sock.setblocking(False)
        usec = e.get("WATCHDOG_USEC", "")
        pid = e.get("WATCHDOG_PID", "")
        self.watchdog_s: float | None = None
        if usec.isdigit() and (not pid or pid == str(os.getpid())):
            self.watchdog_s = int(usec) / US_PER_S

    @property
    def enabled(self) -> bool:
        return self.sock is not None

    def notify(self, text: str) -> bool:
        if self.sock is None or self.address is None:
            return False
        try:
            self.sock.sendto(text.encode(), self.address)
        except OSError:
            return False
        return True

    def ready(self) -> bool:
        return self.notify("READY=1")

    def watchdog(self) -> bool:
        return self.notify("WATCHDOG=1")

    def stopping(self) -> bool:
        return self.notify("STOPPING=1")

    def status(self, text: str) -> bool:
        return self.notify(f"STATUS={text}")

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None
