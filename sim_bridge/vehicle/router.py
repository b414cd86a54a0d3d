"""`Router`: MAVLink routing between UDP peers, as an autopilot does it (issue 3 item 6).

Pure (no sockets, explicit time). It follows ArduPilot's `MAVLink_routing`:

* every message teaches "(sysid, compid) is behind this peer";
* a message from our own (sysid, compid) is a loop and is dropped;
* a message for us alone (our sysid and compid) is processed here and not forwarded;
* a broadcast (target system 0, or no target fields) is processed here and sent to every
  other peer;
* a message for our system with component 0 is processed here and forwarded to the peers
  where our system was seen; for another of our components (e.g. the companion, 191),
  to the peers where that component was seen; for another system, to the peers where that
  system was seen (any component);
* nothing is ever sent back to the peer it came from; the original bytes are forwarded,
  unchanged, so signatures stay valid (the owner does the sending).

Peers are UDP addresses. Static peers (the `--gcs` address) are sent to from the start and
never expire; others appear with their first valid message and expire after
`peer_timeout_s` of silence.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

from usv_companion.mavlink.link import Address

BROADCAST = 0
DEFAULT_PEER_TIMEOUT_S = 10.0
DEFAULT_MAX_PEERS = 16
Ids = tuple[int, int]


class Decision(NamedTuple):
    """What to do with a received message."""

    local: bool
    """Process it here."""
    forward: tuple[Address, ...]
    """Peers to forward the original bytes to."""


DROP = Decision(False, ())


@dataclass
class Peer:
    address: Address
    static: bool
    last_heard: float
    ids: set[Ids] = field(default_factory=set)


@dataclass
class RouterStats:
    loops: int = 0  # messages carrying our own ids
    unroutable: int = 0  # targeted at a system/component seen nowhere
    refused_peers: int = 0  # new peers beyond max_peers
    forwarded: int = 0


class Router:
    """Peer table and forwarding decisions."""

    def __init__(
        self,
        own: Ids,
        static_peers: tuple[Address, ...] = (),
        peer_timeout_s: float = DEFAULT_PEER_TIMEOUT_S,
        max_peers: int = DEFAULT_MAX_PEERS,
        now: float = 0.0,
    ) -> None:
        self.own = own
        self.peer_timeout_s = peer_timeout_s
        self.max_peers = max_peers
        self._peers: dict[Address, Peer] = {
            a: Peer(a, True, now) for a in static_peers
        }
        self._all: tuple[Address, ...] = tuple(self._peers)
        self.stats = RouterStats()

    # ----------------------------------------------------------------- table

    @property
    def peers(self) -> tuple[Address, ...]:
        """Every peer (telemetry goes to all of them)."""
        return self._all

    def seen(self, address: Address) -> set[Ids]:
        p = self._peers.get(address)
        return set(p.ids) if p is not None else set()

    def is_peer(self, address: Address) -> bool:
        return address in self._peers

    def _touch(self, address: Address, ids: Ids, now: float) -> Peer | None:
        p = self._peers.get(address)
        if p is None:
            if len(self._peers) >= self.max_peers:
                self.stats.refused_peers += 1
                return None
            p = Peer(address, False, now)
            self._peers[address] = p
            self._all = tuple(self._peers)
        p.last_heard = now
        p.ids.add(ids)
        return p

    def expire(self, now: float) -> list[Address]:
        """Drop silent non-static peers (their routes go with them); returns them."""
        gone = [
            a for a, p in self._peers.items()
            if not p.static and now - p.last_heard > self.peer_timeout_s
        ]
        for a in gone:
            del self._peers[a]
        if gone:
            self._all = tuple(self._peers)
        return gone

    # ----------------------------------------------------------------- decisions

    def receive(self, address: Address, src: Ids, target: Ids, now: float) -> Decision:
        """Learn `src` behind `address`, then decide for a message addressed to `target`
        ((0, 0) for broadcasts and messages without target fields)."""
        if src == self.own:
            self.stats.loops += 1
            return DROP
        self._touch(address, src, now)
        ts, tc = target
        own_sys, own_comp = self.own
        broadcast_sys = ts == BROADCAST
        broadcast_comp = tc == BROADCAST
        match_sys = broadcast_sys or ts == own_sys
        local = match_sys and (broadcast_comp or tc == own_comp)
        if local and not broadcast_sys and not broadcast_comp:
            return Decision(True, ())
        forward = self._matching(target, match_sys, exclude=address)
        if not local and not forward:
            self.stats.unroutable += 1
        self.stats.forwarded += bool(forward)
        return Decision(local, forward)

    def destinations(self, target: Ids) -> tuple[Address, ...]:
        """Peers for a message we originate: all of them for broadcasts; for a targeted one,
        the peers where the target was seen, or all peers if it was seen nowhere."""
        if target[0] == BROADCAST:
            return self._all
        found = self._matching(target, target[0] == self.own[0], exclude=None)
        return found or self._all

    def _matching(
        self, target: Ids, match_sys: bool, exclude: Address | None
    ) -> tuple[Address, ...]:
        ts, tc = target
        if ts == BROADCAST:
            return tuple(a for a in self._all if a != exclude)
        out = []
        for a, p in self._peers.items():
            if a == exclude:
                continue
            for s, c in p.ids:
                # Another system: any of its components; our own system: that component.
                if s == ts and (tc == BROADCAST or c == tc or not match_sys):
                    out.append(a)
                    break
        return tuple(out)
