"""The mirror on ArduPilot's mission rules (issue 16): MISSION_CURRENT.total without home,
home (slot 0) following the position estimate until arming, no mission id; a same-count
edit while engaged is seen within 10 s and joined from where the boat is, without a gap
in control; the link spent on verifying stays within budget.

The core over the in-memory harness, with the ArduPilot profile and an autopilot store that
reports its mission as ArduPilot does (`ArduPilotStore`, from GCS_Common.cpp
send_mission_current and AP_Mission's home slot). The same checks against the real
firmware: test_firmware_mirror.py."""

from __future__ import annotations

from dataclasses import replace

import pytest
from companion_harness import Harness, demo_items
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.autopilots import make_profile
from usv_companion.config.companion import load_companion
from usv_companion.mavlink.codec import Encoder
from usv_companion.mavlink.mission_items import MissionItem
from usv_companion.mavlink.mission_protocol import MissionServer
from usv_companion.service.mirror import MissionMirror

MANUAL = 0
SWITCH, HIGH = 7, 1900
HOME = MissionItem(0, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_NAV_WAYPOINT)
BUDGET_B_S = 2000.0  # issue 16: at most 2 kB/s of mission traffic while nothing changes
MIRROR_WITHIN_S = 10.0  # issue 16: a same-count edit while engaged is mirrored within this


class ArduPilotStore(MissionServer):
    """A mission store that reports as ArduPilot's: slot 0 is home, whatever was uploaded
    there, and it moves with `move_home`; MISSION_CURRENT.total leaves it out (num_commands
    - 1); no mission id. Counts the bytes of every MISSION_* message it sends."""

    def __init__(self) -> None:
        super().__init__(1, 1, ids_in_current=False, ids_in_transfers=False)
        self.home = (0, 0)  # degE7, as ArduPilot downloads it
        self.enc = Encoder(1, 1)
        self.bytes_out = 0

    def _install(self, items: tuple[MissionItem, ...]) -> None:
        if items:
            items = (replace(HOME, x=self.home[0], y=self.home[1]), *items[1:])
        super()._install(items)

    def move_home(self, lat: int, lon: int) -> None:
        self.home = (lat, lon)
        self._install(self.items)

    def mission_current_message(self):
        m = super().mission_current_message()
        if self.items:
            m.total = len(self.items) - 1
        self.bytes_out += len(self.enc.encode(m))
        return m

    def handle(self, msg, now):
        out = super().handle(msg, now)
        self.bytes_out += sum(len(self.enc.encode(m)) for m in out)
        return out


def ardupilot_harness(items: list[MissionItem]) -> tuple[Harness, ArduPilotStore]:
    """ArduPilot profile, LOCAL_POSITION_NED + ATTITUDE at 40 Hz, RC7 high, `items`
    uploaded to the autopilot as a ground station does (home in slot 0)."""
    h = Harness(preset="calm", autopilot="ardupilot", output="auto")
    h.state_kind, h.state_rate_hz, h.feedback_rate_hz = "local_position", 40.0, 10.0
    h.rc_extra = {SWITCH: HIGH}
    store = ArduPilotStore()
    h.vehicle_missions = store
    h.run(1.0)
    assert h.upload_to_vehicle(h.core.profile.mission_for_upload(items)) == 0
    h.run(3.0)
    assert h.core.mission_source == "autopilot"
    return h, store


def mission_bytes_sent(h: Harness, since: int) -> int:
    enc = Encoder(1, 191)
    return sum(len(enc.encode(m)) for m in h.sent[since:] if m.get_type().startswith("MISSION_"))


def arm_manual(h: Harness) -> None:
    h.armed, h.mode = True, MANUAL
    for _ in range(500):
        h.step()
        if h.core.engaged:
            return
    raise AssertionError(f"did not engage: {list(h.core.events)[-4:]}")


def watch_overrides(h: Harness) -> tuple[list[float], list[float]]:
    """From now on, the times of the core's RC_CHANNELS_OVERRIDE commands, and of those
    that release the thrusters."""
    times: list[float] = []
    released: list[float] = []
    wire = h._through_wire
    port = h.cfg.thrusters.port.rc_channel

    def through(msgs: list) -> list:
        back = wire(msgs)
        for m in back:
            if m.get_type() == "RC_CHANNELS_OVERRIDE":
                times.append(h.now)
                if getattr(m, f"chan{port}_raw") == 0:
                    released.append(h.now)
        return back

    h._through_wire = through
    return times, released


def downloads(h: Harness, since: int = 0) -> int:
    """Reads of the whole mission (each asks for item 0 first; an upload probe asks for the
    count only)."""
    return sum(1 for m in h.sent[since:]
               if m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and m.seq == 0)


# ----------------------------------------------------------------------- the profile's rules
@pytest.mark.parametrize(("name", "items", "total"), [
    ("ardupilot", 102, 101), ("ardupilot", 1, 0), ("ardupilot", 0, 0),
    ("px4", 101, 101), ("generic", 4, 4)])
def test_mission_current_total_as_each_autopilot_means_it(name, items, total):
    cfg = load_companion()
    assert make_profile(name, cfg.settings, cfg.thrusters).mission_current_total(items) == total


def test_ardupilot_home_position_is_no_part_of_the_mission():
    cfg = load_companion()
    p = make_profile("ardupilot", cfg.settings, cfg.thrusters)
    items = p.mission_for_upload(demo_items())
    moved = [replace(items[0], x=202_400_000, y=-1_031_000_000, z=1.5), *items[1:]]
    assert p.mission_content(items) == p.mission_content(moved)
    edited = [*items[:5], replace(items[5], y=items[5].y + 1), *items[6:]]
    assert p.mission_content(items) != p.mission_content(edited)
    px4 = make_profile("px4", cfg.settings, cfg.thrusters)  # no home slot: item 0 counts
    assert px4.mission_content(items) != px4.mission_content(moved)


def test_watching_reads_are_paced_by_the_bytes_they_take():
    """The pause after a watching read is the read's bytes over the budget, and never
    shorter than verify_period_s."""
    cfg = load_companion()
    m = cfg.settings.mission
    mirror = MissionMirror((1, 191), (1, 1), m, lambda items: None, enabled=True)
    mirror.read_bytes = int(3 * m.verify_budget_bytes_s * m.verify_period_s)
    client = type("Done", (), {"done": True, "result": 0, "unchanged": True, "busy": False})()
    mirror.client = client
    mirror._check_done(0.0)
    assert mirror.watch_pause_s == pytest.approx(3 * m.verify_period_s)
    mirror.read_bytes, mirror.client = 10, client
    mirror._check_done(1.0)
    assert mirror.watch_pause_s == m.verify_period_s


def test_an_upload_seen_by_a_probe_is_read_when_it_ends():
    """Between watching reads a lone MISSION_REQUEST_LIST probes: DENIED (a ground station
    uploading, MissionItemProtocol.cpp) and then a MISSION_COUNT of the same count start a
    read at once; a same count without a refusal starts none; another count does."""
    m = load_companion().settings.mission
    mirror = MissionMirror((1, 191), (1, 1), m, lambda items: None, enabled=True)
    mirror.assume(tuple(MissionItem(k, 0, 16) for k in range(5)))
    mirror.read_started = 0.0  # a read just started: the next is verify_period_s away
    t = 0.0
    ack = mavlink.MAVLink_mission_ack_message(1, 191, mavlink.MAV_MISSION_DENIED, 0)

    def probe(at: float) -> None:
        out = mirror.poll(at, watching=True)
        assert [x.get_type() for x in out] == ["MISSION_REQUEST_LIST"], out
        assert not mirror.busy

    def count(n: int, at: float) -> list:
        return mirror.handle(mavlink.MAVLink_mission_count_message(1, 191, n, 0), at)

    probe(t)
    assert mirror.poll(t + 0.5 * m.upload_probe_period_s, watching=True) == []  # not yet
    assert count(5, t) == [] and not mirror.busy  # nothing changed
    t += m.upload_probe_period_s
    probe(t)
    assert mirror.handle(ack, t) == [] and not mirror.busy  # uploading: wait for its end
    t += m.upload_probe_period_s
    probe(t)
    assert [x.get_type() for x in count(5, t)] == ["MISSION_REQUEST_LIST"]
    assert mirror.busy  # the read of the edited mission, same count
    assert t < m.verify_period_s  # sooner than the next watching read
    mirror.client = None
    t += m.upload_probe_period_s
    probe(t)
    assert [x.get_type() for x in count(6, t)] == ["MISSION_REQUEST_LIST"]  # another count


# ----------------------------------------------------------------------- the core, harness
def test_total_without_home_and_a_moving_home_download_nothing_again():
    """Before arming home moves every second: no new mission, no download after the first
    (and the one before engaging); the total without home is the mirrored mission's."""
    h, store = ardupilot_harness(demo_items())
    n_events = len(h.core.events)
    before = downloads(h)
    for k in range(20):  # 20 s of home following the position estimate
        store.move_home(202_400_000 + 7 * k, -1_031_000_000 - 5 * k)
        h.run(1.0)
    assert downloads(h) == before, "re-downloaded while only home moved"
    assert not any(e.startswith("mission from") for e in list(h.core.events)[n_events:])
    arm_manual(h)
    store.move_home(202_400_999, -1_031_000_999)  # set at arming
    h.run(10.0)
    assert h.core.engaged
    assert not any("new mission" in e for e in h.core.events), list(h.core.events)


def test_long_engaged_run_keeps_the_mission_and_the_mission_traffic_within_budget():
    h, store = ardupilot_harness(demo_items())  # 102 waypoints and their speeds: 199 items
    assert len(store.items) >= 100
    arm_manual(h)
    since, bytes0, t0, n_events = len(h.sent), store.bytes_out, h.now, len(h.core.events)
    h.run(120.0)
    assert h.core.engaged, list(h.core.events)[-3:]
    later = list(h.core.events)[n_events:]
    assert not any(e.startswith(("disengaged", "mission from")) for e in later), later
    rate = (mission_bytes_sent(h, since) + store.bytes_out - bytes0) / (h.now - t0)
    assert rate <= BUDGET_B_S, f"{rate:.0f} B/s of mission traffic"
    reads = downloads(h, since)
    assert reads >= 120.0 / (2 * MIRROR_WITHIN_S), f"only {reads} reads: edits would be missed"


def test_same_count_edit_while_engaged_is_joined_from_where_the_boat_is():
    h, store = ardupilot_harness(demo_items())
    arm_manual(h)
    h.run(40.0)
    t_before = h.core.t_traj
    items = list(store.items)
    edited = [*items[:60], *(replace(it, y=it.y + 10_000) for it in items[60:])]  # 1 m east
    assert len(edited) == len(items)
    edit_at = h.now
    overrides, released = watch_overrides(h)
    assert h.upload_to_vehicle(h.core.profile.mission_for_upload(
        [replace(it, seq=it.seq - 1) for it in edited[1:]])) == 0
    for _ in range(int(MIRROR_WITHIN_S / 0.01)):
        h.step()
        if h.core.mission[60:] == h.core.profile.mission_content(store.items)[60:]:
            break
    else:
        raise AssertionError("the edit was not mirrored within 10 s")
    mirrored_after = h.now - edit_at
    joined = [e for e in h.core.events if e.startswith("new path joined at")]
    assert joined, list(h.core.events)[-4:]
    assert h.core.engaged and not any(e.startswith("disengaged") for e in h.core.events)
    assert h.core.t_traj >= t_before + mirrored_after - 1.0  # on from where it was, not 0
    assert h.core.last_position_error < 0.5
    # no gap in control: thrust at the state rate through the switch, never released
    gaps = [b - a for a, b in zip(overrides, overrides[1:]) if edit_at <= a]
    assert gaps and max(gaps) <= 2.0 / h.state_rate_hz + 1e-6, max(gaps)
    assert not released, "the outputs were released at the switch"
    h.run(20.0)  # the boat now follows the moved part of the path
    assert h.core.engaged and h.core.last_position_error < 0.5
