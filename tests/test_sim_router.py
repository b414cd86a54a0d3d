"""Router: MAVLink routing decisions between UDP peers (issue 3 item 6, ArduPilot rules)."""

from __future__ import annotations

from sim_bridge.vehicle.router import Router

OWN = (1, 1)
COMPANION = (1, 191)
GCS = (255, 190)
A, B, C = ("127.0.0.1", 1001), ("127.0.0.1", 1002), ("127.0.0.1", 1003)
BCAST = (0, 0)


def _router(**kw: object) -> Router:
    r = Router(OWN, **kw)  # type: ignore[arg-type]
    r.receive(A, GCS, BCAST, 0.0)  # a GCS behind A
    r.receive(B, COMPANION, BCAST, 0.0)  # the companion behind B
    r.receive(C, (7, 1), BCAST, 0.0)  # another vehicle behind C
    return r


def test_broadcast_is_local_and_goes_to_every_other_peer() -> None:
    r = _router()
    d = r.receive(A, GCS, BCAST, 1.0)
    assert d.local
    assert set(d.forward) == {B, C}  # never back to the sender


def test_message_for_us_alone_is_not_forwarded() -> None:
    d = _router().receive(A, GCS, OWN, 1.0)
    assert d.local and d.forward == ()


def test_message_for_another_component_of_our_system_goes_only_where_it_was_seen() -> None:
    d = _router().receive(A, GCS, COMPANION, 1.0)
    assert not d.local
    assert d.forward == (B,)


def test_our_system_component_zero_is_local_and_forwarded_to_our_other_components() -> None:
    d = _router().receive(A, GCS, (1, 0), 1.0)
    assert d.local
    assert d.forward == (B,)


def test_message_for_another_system_goes_where_that_system_was_seen() -> None:
    r = _router()
    assert r.receive(B, COMPANION, GCS, 1.0) == (False, (A,))
    # another system: any of its components counts (ArduPilot's rule)
    assert r.receive(B, COMPANION, (7, 55), 1.0) == (False, (C,))


def test_unknown_target_is_dropped_and_counted() -> None:
    r = _router()
    d = r.receive(A, GCS, (42, 1), 1.0)
    assert d == (False, ())
    assert r.stats.unroutable == 1
    d = r.receive(A, GCS, (1, 77), 1.0)  # our system, a component seen nowhere
    assert d == (False, ())
    assert r.stats.unroutable == 2


def test_messages_with_our_own_ids_are_loops_and_dropped() -> None:
    r = _router()
    assert r.receive(A, OWN, BCAST, 1.0) == (False, ())
    assert r.stats.loops == 1
    assert OWN not in r.seen(A)


def test_learns_ids_per_peer_and_static_peer_is_served_from_the_start() -> None:
    gcs_addr = ("127.0.0.1", 14550)
    r = Router(OWN, static_peers=(gcs_addr,))
    assert r.peers == (gcs_addr,)
    assert r.destinations(BCAST) == (gcs_addr,)
    d = r.receive(B, COMPANION, BCAST, 0.0)
    assert d.forward == (gcs_addr,)  # the companion's heartbeat reaches the GCS
    assert r.seen(B) == {COMPANION}


def test_own_targeted_messages_go_where_target_seen_else_everywhere() -> None:
    r = _router()
    assert r.destinations(GCS) == (A,)
    assert r.destinations(COMPANION) == (B,)
    assert set(r.destinations((99, 1))) == {A, B, C}


def test_silent_peers_expire_static_ones_stay() -> None:
    gcs_addr = ("127.0.0.1", 14550)
    r = Router(OWN, static_peers=(gcs_addr,), peer_timeout_s=5.0)
    r.receive(A, GCS, BCAST, 0.0)
    r.receive(B, COMPANION, BCAST, 4.0)
    assert r.expire(6.0) == [A]
    assert set(r.peers) == {gcs_addr, B}
    assert r.expire(100.0) == [B]
    assert r.peers == (gcs_addr,)
    assert r.receive(gcs_addr, GCS, COMPANION, 100.0) == (False, ())  # its routes went too


def test_peer_table_is_bounded() -> None:
    r = Router(OWN, max_peers=2)
    r.receive(A, GCS, BCAST, 0.0)
    r.receive(B, COMPANION, BCAST, 0.0)
    d = r.receive(C, (7, 1), BCAST, 0.0)
    assert d.local  # still processed
    assert not r.is_peer(C)
    assert r.stats.refused_peers == 1
