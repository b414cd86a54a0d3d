"""MAVLink 2 framing with pymavlink's generated `ardupilotmega` dialect, without I/O.

`Encoder` packs messages as one (sysid, compid); `Decoder` turns datagrams from one
peer into messages, counting (never raising on) malformed input.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

MAVLink_message = mavlink.MAVLink_message


class Encoder:
    """Packs messages with our identity and a running sequence number."""

    def __init__(self, sysid: int, compid: int) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.sysid, self.compid = sysid, compid

    def encode(self, msg: MAVLink_message) -> bytes:
        return msg.pack(self.mav)


@dataclass
class DecodeStats:
    messages: int = 0
    bad_frames: int = 0  # CRC errors, unknown ids, truncated or corrupted frames
    exceptions: int = 0  # anything pymavlink raised while parsing

    @property
    def rejected(self) -> int:
        return self.bad_frames + self.exceptions


@dataclass
class Decoder:
    """Parser state for one peer; `decode` never raises on hostile bytes."""

    stats: DecodeStats = field(default_factory=DecodeStats)

    def __post_init__(self) -> None:
        self.mav = mavlink.MAVLink(None)
        self.mav.robust_parsing = True

    def decode(self, data: bytes) -> list[MAVLink_message]:
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - pymavlink raises many types on bad input
            self.stats.exceptions += 1
            self.mav = mavlink.MAVLink(None)
            self.mav.robust_parsing = True
            return []
        out = []
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.stats.bad_frames += 1
                continue
            out.append(m)
        self.stats.messages += len(out)
        return out


def message_target(msg: MAVLink_message) -> tuple[int, int]:
    """(target_system, target_component) of a message; (0, 0) means broadcast."""
    return int(getattr(msg, "target_system", 0) or 0), int(getattr(msg, "target_component", 0) or 0)
