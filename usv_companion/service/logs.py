"""Flight logs (issue 5 scope 4): a MAVLink .tlog and a per-tick CSV, size-capped, rotated.

The .tlog is the format pymavlink's `mavlogdump.py` and ground stations read: each
record is an 8-byte big-endian UNIX time in microseconds followed by the raw MAVLink
frame. It holds every frame the companion sends and receives, plus one
DEBUG_FLOAT_ARRAY named `TICK_NAME` per engaged control tick (written to the log only,
not to the link) carrying `TICK_FIELDS`, so `usv-companion report` can recompute the
run's metrics from the tlog alone.
"""

from __future__ import annotations

import csv
import io
import os
import struct
import time
from pathlib import Path
from typing import IO

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.mavlink.codec import Encoder
from usv_companion.service.core import TICK_FIELDS

TICK_NAME = "TICK"
TLOG_STAMP = struct.Struct(">Q")
US_PER_S = 1e6
DEBUG_ARRAY_LEN = 58


class RotatingFile:
    """Append-only file that rotates to .1, .2, ... when it would exceed `max_bytes`."""

    def __init__(self, path: Path, max_bytes: int, backups: int, binary: bool) -> None:
        self.path = Path(path)
        self.max_bytes = max_bytes
        self.backups = backups
        self.binary = binary
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.fh: IO = self._open()
        self.size = self.path.stat().st_size
        self.rotations = 0

    def _open(self) -> IO:
        if self.binary:
            return open(self.path, "ab")
        return open(self.path, "a", encoding="utf-8")

    def _rotate(self) -> None:
        self.fh.close()
        for i in range(self.backups - 1, 0, -1):
            src = self.path.with_name(f"{self.path.name}.{i}")
            if src.exists():
                os.replace(src, self.path.with_name(f"{self.path.name}.{i + 1}"))
        if self.backups > 0:
            os.replace(self.path, self.path.with_name(f"{self.path.name}.1"))
        else:
            self.path.unlink(missing_ok=True)
        self.fh = self._open()
        self.size = 0
        self.rotations += 1
        self.on_rotate()

    def on_rotate(self) -> None:
        """Hook: write a header into the fresh file."""

    def write(self, data: bytes | str) -> None:
        n = len(data)
        if self.size and self.size + n > self.max_bytes:
            self._rotate()
        self.fh.write(data)
        self.size += n

    def flush(self) -> None:
        self.fh.flush()

    def close(self) -> None:
        self.fh.close()


class TlogWriter(RotatingFile):
    def __init__(self, path: Path, max_bytes: int, backups: int, sysid: int, compid: int) -> None:
        super().__init__(path, max_bytes, backups, binary=True)
        self.encoder = Encoder(sysid, compid)

    def frame(self, data: bytes, wall: float | None = None) -> None:
        stamp = int((time.time() if wall is None else wall) * US_PER_S)
        self.write(TLOG_STAMP.pack(stamp) + data)

    def tick(self, row: tuple[float, ...]) -> None:
        data = [float(v) for v in row] + [0.0] * (DEBUG_ARRAY_LEN - len(row))
        msg = mavlink.MAVLink_debug_float_array_message(
            int(row[1] * US_PER_S), TICK_NAME.encode(), 0, data
        )
        self.frame(self.encoder.encode(msg))


class TickCsv(RotatingFile):
    def __init__(self, path: Path, max_bytes: int, backups: int) -> None:
        super().__init__(path, max_bytes, backups, binary=False)
        if self.size == 0:
            self.on_rotate()

    def on_rotate(self) -> None:
        self.write(",".join(TICK_FIELDS) + "\n")

    def tick(self, row: tuple[float, ...]) -> None:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow([repr(float(v)) for v in row])
        self.write(buf.getvalue())
