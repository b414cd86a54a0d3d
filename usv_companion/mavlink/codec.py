"""MAVLink 2 framing with pymavlink's generated `ardupilotmega` dialect, without I/O.

`Encoder` packs messages as one (sysid, compid); `Decoder` turns datagrams from one
peer into messages, counting (never raising on) malformed input.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

MAVLink_message = mavlink.MAVLink_message
SIGNING_EPOCH = 1420070400  # 2015-01-01T00:00:00Z, MAVLink 2 signing timestamps count from it
SIGNING_TICKS_PER_S = 100_000  # timestamps are in units of 10 microseconds


@dataclass(frozen=True)
class Signing:
    """MAVLink 2 message signing: the secret key, our link id, and which message ids
    may arrive unsigned (read-only telemetry; never commands, missions or parameters)."""

    key: bytes
    link_id: int = 0
    accept_unsigned: frozenset[int] = frozenset()

    def __repr__(self) -> str:  # never print the key
        return f"Signing(link_id={self.link_id}, accept_unsigned={sorted(self.accept_unsigned)})"


def _now_timestamp() -> int:
    return int((time.time() - SIGNING_EPOCH) * SIGNING_TICKS_PER_S)


def _apply_signing(mav: mavlink.MAVLink, signing: Signing | None, outgoing: bool) -> None:
    if signing is None:
        return
    mav.signing.secret_key = signing.key
    mav.signing.link_id = signing.link_id
    mav.signing.timestamp = _now_timestamp()
    if outgoing:
        mav.signing.sign_outgoing = True
    allowed = signing.accept_unsigned
    mav.signing.allow_unsigned_callback = lambda _mav, msg_id: msg_id in allowed


class Encoder:
    """Packs messages with our identity and a running sequence number (signed if asked)."""

    def __init__(self, sysid: int, compid: int, signing: Signing | None = None) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        _apply_signing(self.mav, signing, outgoing=True)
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
    """Parser state for one peer; `decode` never raises on hostile bytes.

    With `signing`, frames without a valid signature are dropped (counted as bad)
    unless their message id is in `signing.accept_unsigned`."""

    stats: DecodeStats = field(default_factory=DecodeStats)
    signing: Signing | None = None

    def __post_init__(self) -> None:
        self._new_parser()

    def _new_parser(self) -> None:
        self.mav = mavlink.MAVLink(None)
        self.mav.robust_parsing = True
        _apply_signing(self.mav, self.signing, outgoing=False)

    def decode(self, data: bytes) -> list[MAVLink_message]:
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - pymavlink raises many types on bad input
            self.stats.exceptions += 1
            self._new_parser()
            return []
        out = []
        for m in msgs:
            kind = m.get_type()
            # BAD_DATA: CRC/length errors; UNKNOWN_n: ids outside the dialect, whose CRC
            # pymavlink cannot check, so they are as untrustworthy as random bytes.
            if kind == "BAD_DATA" or kind.startswith("UNKNOWN_") or m.get_srcSystem() == 0:
                self.stats.bad_frames += 1
                continue
            out.append(m)
        self.stats.messages += len(out)
        return out


def message_target(msg: MAVLink_message) -> tuple[int, int]:
    """(target_system, target_component) of a message; (0, 0) means broadcast."""
    return int(getattr(msg, "target_system", 0) or 0), int(getattr(msg, "target_component", 0) or 0)
