"""`usv-sim serve --autopilot ardupilot`: one test per ArduPilot Rover rule (issue 11).

Each test starts the real simulator process on loopback and talks MAVLink 2 to it with
pymavlink peers: a ground station (sysid 255) and a companion (sysid 1, compid 191).
The rules and their sources are in docs/autopilots-sim.md.
"""

from __future__ import annotations

import math
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim_bridge.vehicle.harness import COMPANION_COMPID, MavPeer, SimProcess
from usv_companion.mavlink.mission_items import MissionItem
from usv_companion.mavlink.mission_protocol import MissionClient
from usv_companion.trajectory.geodesy import ned_to_geodetic

IGN = 0xFFFF
ORIGIN = (20.24, -103.10)  # config/sim.yaml origin
DENIED = mavlink.MAV_RESULT_DENIED
MANUAL, HOLD, GUIDED = 0, 4, 15
CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
FAILED = mavlink.MAV_RESULT_FAILED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
SET_MODE = mavlink.MAV_CMD_DO_SET_MODE
SET_INTERVAL = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
GET_INTERVAL = mavlink.MAV_CMD_GET_MESSAGE_INTERVAL
REBOOT = mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
TRIM = 1500
FAST_STREAMS = "SR2_RC_CHAN 10\nSR2_POSITION 10\nSR2_EXTRA1 10\n"
"""Streams fast enough for short tests (the simulator's link is SERIAL2)."""
SKID = (
    "FRAME_CLASS 2\nSYSID_MYGCS 1\nSERVO1_FUNCTION 73\nSERVO3_FUNCTION 74\nPILOT_STEER_TYPE 1\n"
    "RC1_DZ 0\nRC3_DZ 0\nMOT_SLEWRATE 0\n"
)
"""The per-thruster path: MANUAL, skid steering on outputs 1/3, overrides from sysid 1."""


@pytest.fixture
def gcs() -> Iterator[MavPeer]:
    peer = MavPeer.gcs()
    yield peer
    peer.close()


def start(tmp_path: Path, gcs: MavPeer, params: str, *args: str) -> SimProcess:
    f = tmp_path / "boat.parm"
    f.write_text(params)
    return SimProcess(
        ["--autopilot", "ardupilot", "--params", str(f), "--gcs", f"127.0.0.1:{gcs.port}",
         "--disturbances", "calm", *args]
    )


def companion(sim: SimProcess) -> MavPeer:
    peer = MavPeer.to(sim.port, 1, COMPANION_COMPID)
    peer.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID,
                            0, 0, 0)
    return peer


def rc(peer: MavPeer, left: int, right: int, **chans: int) -> None:
    values = [IGN] * 8
    values[0], values[2] = left, right
    for k, v in chans.items():
        values[int(k[4:]) - 1] = v
    peer.mav.rc_channels_override_send(1, 1, *values)


def servos(peer: MavPeer, cond: Any = None, timeout: float = 3.0) -> tuple[int, int]:
    m = peer.wait("SERVO_OUTPUT_RAW", cond, timeout=timeout)
    return m.servo1_raw, m.servo3_raw


def arm_manual(peer: MavPeer) -> None:
    assert peer.command(SET_MODE, CUSTOM, MANUAL).result == ACCEPTED
    assert peer.command(ARM, 1).result == ACCEPTED
    peer.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and m.base_mode & ARMED)


def drive_until(peer: MavPeer, sender: MavPeer, pair: tuple[int, int], want: tuple[int, int],
                timeout: float = 3.0) -> bool:
    """Send overrides at 20 Hz until SERVO_OUTPUT_RAW shows `want` (True) or time is up."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        rc(sender, *pair)
        m = peer.conn.recv_match(type="SERVO_OUTPUT_RAW", blocking=True, timeout=0.05)
        if m is not None and (m.servo1_raw, m.servo3_raw) == want:
            return True
    return False


# --------------------------------------------------------------------------- identity


def test_stock_frame_class_is_a_ground_rover(tmp_path: Path, gcs: MavPeer) -> None:
    with start(tmp_path, gcs, FAST_STREAMS):  # FRAME_CLASS 1 (Rover's default)
        hb = gcs.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1)
        assert hb.type == mavlink.MAV_TYPE_GROUND_ROVER


def test_heartbeat_is_rover_boat_and_modes_decode(tmp_path: Path, gcs: MavPeer) -> None:
    with start(tmp_path, gcs, FAST_STREAMS + "FRAME_CLASS 2\n") as sim:
        assert "(ardupilot)" in sim.start_line
        hb = gcs.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1)
        assert (hb.type, hb.autopilot) == (
            mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        )
        assert hb.custom_mode == MANUAL
        assert hb.base_mode & mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        assert gcs.command(SET_MODE, CUSTOM, GUIDED).result == ACCEPTED
        hb = gcs.wait("HEARTBEAT", lambda m: m.custom_mode == GUIDED)
        assert hb.base_mode & mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        assert gcs.command(SET_MODE, CUSTOM, 2).result == FAILED  # 2 is no Rover mode
        assert gcs.command(SET_MODE, CUSTOM, 10).result == FAILED  # AUTO without a mission
        gcs.wait("STATUSTEXT", lambda m: "No Mission" in m.text)
        gcs.drain()
        gcs.mav.set_mode_send(1, CUSTOM, MANUAL)  # the SET_MODE message: not acknowledged
        gcs.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and m.custom_mode == MANUAL)
        assert not [m for m in gcs.drain() if m.get_type() == "COMMAND_ACK"]


# --------------------------------------------------------------------------- RC overrides


def test_overrides_from_a_sysid_other_than_sysid_mygcs_are_ignored(
    tmp_path: Path, gcs: MavPeer
) -> None:
    params = FAST_STREAMS + SKID.replace("SYSID_MYGCS 1\n", "")  # stock SYSID_MYGCS 255
    with start(tmp_path, gcs, params) as sim:
        arm_manual(gcs)
        comp = companion(sim)
        try:
            assert not drive_until(gcs, comp, (1700, 1300), (1700, 1300), timeout=1.5)
            m = gcs.wait("RC_CHANNELS")
            assert (m.chan1_raw, m.chan3_raw) == (TRIM, TRIM)  # the radio, not the override
            assert drive_until(gcs, gcs, (1700, 1300), (1700, 1300))  # from sysid 255: applied
            m = gcs.wait("RC_CHANNELS", lambda m: m.chan1_raw == 1700)
            assert m.chan3_raw == 1300
        finally:
            comp.close()


def test_manual_overrides_drive_the_thrusters_guided_does_not(
    tmp_path: Path, gcs: MavPeer
) -> None:
    with start(tmp_path, gcs, FAST_STREAMS + SKID) as sim:
        comp = companion(sim)
        try:
            arm_manual(comp)
            assert drive_until(gcs, comp, (1700, 1300), (1700, 1300))
            m = gcs.wait("LOCAL_POSITION_NED")
            assert gcs.wait("ATTITUDE").yawspeed > 0.05  # more port thrust: turn to starboard
            assert comp.command(SET_MODE, CUSTOM, GUIDED).result == ACCEPTED
            assert drive_until(gcs, comp, (1700, 1300), (TRIM, TRIM))
            for _ in range(5):  # overrides keep arriving but the motors stay stopped
                rc(comp, 1800, 1800)
                assert servos(gcs) == (TRIM, TRIM)
            assert m.get_type() == "LOCAL_POSITION_NED"
        finally:
            comp.close()


def test_disarmed_outputs_at_trim_or_no_pulse_with_mot_safe_disarm(
    tmp_path: Path, gcs: MavPeer
) -> None:
    with start(tmp_path, gcs, FAST_STREAMS + SKID + "MOT_SAFE_DISARM 1\n") as sim:
        comp = companion(sim)
        try:
            assert not drive_until(gcs, comp, (1700, 1300), (1700, 1300), timeout=1.0)
            assert servos(gcs) == (0, 0)  # disarmed, MOT_SAFE_DISARM: no pulse
            arm_manual(comp)
            assert drive_until(gcs, comp, (1700, 1300), (1700, 1300))
        finally:
            comp.close()


def sim_time_s(peer: MavPeer, seen: list[Any] | None = None) -> float:
    """The simulator's clock when it handles this request (after everything the peer sent
    before): ATTITUDE_QUATERNION is sent only on request, stamped then. Other messages
    received meanwhile are appended to `seen`."""
    peer.ensure_linked()
    peer.mav.command_long_send(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                               mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 0, 0, 0, 0, 0, 0)
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        m = peer.recv(0.05)
        if m is not None and m.get_type() == "ATTITUDE_QUATERNION":
            return m.time_boot_ms / 1000.0
        if m is not None and seen is not None:
            seen.append(m)
    raise AssertionError("no ATTITUDE_QUATERNION for the request within 5 s")


def sim_time_before(peer: MavPeer, text: str, timeout: float = 5.0) -> float:
    """The simulator's clock no later than when it sent STATUSTEXT `text`: the newest
    time_boot_ms received before it (failsafe delays timed on the autopilot's clock: a
    simulator catching up after a stall of this machine runs faster than the wall)."""
    last = None
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = peer.recv(0.05)
        if m is None:
            continue
        if m.get_type() == "STATUSTEXT" and m.text == text:
            assert last is not None, f"no stamped message before {text!r}"
            return last
        if getattr(m, "time_boot_ms", None) is not None:
            last = m.time_boot_ms / 1000.0
    raise AssertionError(f"no STATUSTEXT {text!r} within {timeout} s")


SERVO_REPORT_S = 0.1  # SERVO_OUTPUT_RAW at SR2_RC_CHAN 10 Hz
RADIO_READ_S = 0.02  # Rover's read_radio at 50 Hz, where an override expires


def test_override_expires_after_rc_override_time(tmp_path: Path, gcs: MavPeer) -> None:
    """Timed on the simulator's clock (the autopilot's own), not the wall clock: the last
    override is bracketed by two stamped requests, the outputs' return to the radio by
    SERVO_OUTPUT_RAW.time_usec."""
    with start(tmp_path, gcs, FAST_STREAMS + SKID + "RC_OVERRIDE_TIME 0.5\n") as sim:
        comp = companion(sim)
        try:
            arm_manual(comp)
            assert drive_until(gcs, comp, (1700, 1300), (1700, 1300))
            t_before = sim_time_s(comp)
            rc(comp, 1700, 1300)  # the last override
            t_after = sim_time_s(comp)
            m = gcs.wait("SERVO_OUTPUT_RAW", lambda m: m.servo1_raw == TRIM, timeout=5.0)
            back = m.time_usec / 1e6  # back to the radio
            assert t_before + 0.5 <= back <= t_after + 0.5 + RADIO_READ_S + SERVO_REPORT_S, (
                t_before, t_after, back)
        finally:
            comp.close()


def test_rc_override_enable_switch_low_ignores_overrides(tmp_path: Path, gcs: MavPeer) -> None:
    params = FAST_STREAMS + SKID + "RC7_OPTION 46\nRC_OVERRIDE_TIME -1\n"
    with start(tmp_path, gcs, params, "--rc", "7=2000", "--control-stdin") as sim:
        comp = companion(sim)
        try:
            arm_manual(comp)
            assert drive_until(gcs, comp, (1700, 1300), (1700, 1300))
            sim.control("rc 7=1000")  # the pilot flips the switch: overrides off and cleared
            servos(gcs, lambda m: m.servo1_raw == TRIM, timeout=2.0)
            assert not drive_until(gcs, comp, (1700, 1300), (1700, 1300), timeout=1.0)
            sim.control("rc 7=2000")
            assert drive_until(gcs, comp, (1650, 1350), (1650, 1350))
        finally:
            comp.close()


def test_default_radio_is_sitls_with_the_override_switch_low(tmp_path: Path, gcs: MavPeer) -> None:
    """ArduPilot SITL's radio as the firmware shows it at boot: chan5 1800, chan6 1000,
    chan7 1000, chan8 1800; with RC7_OPTION 46 the overrides are then off."""
    params = FAST_STREAMS + SKID + "RC7_OPTION 46\n"
    with start(tmp_path, gcs, params) as sim:
        m = gcs.wait("RC_CHANNELS")
        assert (m.chan5_raw, m.chan6_raw, m.chan7_raw, m.chan8_raw) == (1800, 1000, 1000, 1800)
        comp = companion(sim)
        try:
            arm_manual(comp)
            assert not drive_until(gcs, comp, (1700, 1300), (1700, 1300), timeout=1.0)
        finally:
            comp.close()


def test_override_switch_without_a_receiver_boots_disabled(tmp_path: Path, gcs: MavPeer) -> None:
    """RC_Channel::init_aux: no valid pulse on the switch channel at boot reads as LOW, so
    a boat without a receiver boots with GCS overrides off (RC7_OPTION 46)."""
    params = FAST_STREAMS + SKID + "RC7_OPTION 46\nRC_OVERRIDE_TIME -1\n"
    with start(tmp_path, gcs, params, "--rc", "none") as sim:
        comp = companion(sim)
        try:
            rc(comp, 1700, 1300)
            time.sleep(0.5)
            gcs.drain()
            m = gcs.wait("RC_CHANNELS")
            assert (m.chan1_raw, m.chan3_raw) == (0, 0)  # nothing took the overrides
        finally:
            comp.close()
    with start(tmp_path, gcs, params.replace("RC7_OPTION 46\n", ""), "--rc", "none") as sim:
        comp = companion(sim)  # the same without the switch: the overrides take
        try:
            rc(comp, 1700, 1300)
            gcs.wait("RC_CHANNELS", lambda m: (m.chan1_raw, m.chan3_raw) == (1700, 1300))
        finally:
            comp.close()


def test_mode_switch_takes_the_boat_back(tmp_path: Path, gcs: MavPeer) -> None:
    """The pilot's mode switch (MODE_CH 8): a new position selects MODE1..6."""
    params = FAST_STREAMS + SKID + "MODE1 4\n"  # switch low: HOLD; 1500 us: MODE4 = MANUAL
    with start(tmp_path, gcs, params, "--control-stdin") as sim:
        comp = companion(sim)
        try:
            arm_manual(comp)
            assert drive_until(gcs, comp, (1700, 1300), (1700, 1300))
            sim.control("rc 8=1100")
            gcs.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and m.custom_mode == HOLD)
            assert drive_until(gcs, comp, (1700, 1300), (TRIM, TRIM))
        finally:
            comp.close()


def test_passthrough_outputs_copy_rc_input_even_disarmed(tmp_path: Path, gcs: MavPeer) -> None:
    params = FAST_STREAMS + SKID + "SERVO5_FUNCTION 51\nRC_OVERRIDE_TIME -1\n"  # RCIN1
    with start(tmp_path, gcs, params, "--rc", "none") as sim:
        comp = companion(sim)
        try:
            rc(comp, 1640, IGN)  # disarmed: the motors stay at trim, the passthrough follows
            m = gcs.wait("SERVO_OUTPUT_RAW", lambda m: m.servo5_raw == 1640)
            assert (m.servo1_raw, m.servo3_raw) == (TRIM, TRIM)
            rc(comp, 0, IGN)  # released, no receiver: the last value is held
            time.sleep(0.3)
            gcs.drain()
            assert gcs.wait("SERVO_OUTPUT_RAW").servo5_raw == 1640
            assert gcs.command(mavlink.MAV_CMD_DO_SET_SERVO, 5, 1210).result == ACCEPTED
            gcs.wait("SERVO_OUTPUT_RAW", lambda m: m.servo5_raw == 1210)
        finally:
            comp.close()


def test_override_field_semantics_per_channel_range(tmp_path: Path, gcs: MavPeer) -> None:
    """chan1-8: 0 releases; chan9-16: 0 and 65535 are ignored, 65534 releases."""
    params = FAST_STREAMS + "SYSID_MYGCS 1\nSERVO5_FUNCTION 51\nSERVO6_FUNCTION 59\n"
    params += "RC_OVERRIDE_TIME -1\n"  # RCIN1 on output 5, RCIN9 on output 6

    def send(chan1: int, chan9: int) -> None:
        comp.mav.rc_channels_override_send(1, 1, chan1, *([IGN] * 7), chan9, *([0] * 9))

    with start(tmp_path, gcs, params, "--rc", "1=1450", "--rc", "9=1450") as sim:
        comp = companion(sim)
        try:
            send(1600, 1600)
            gcs.wait("SERVO_OUTPUT_RAW", lambda m: (m.servo5_raw, m.servo6_raw) == (1600, 1600))
            send(IGN, 0)  # both mean "leave it"
            send(IGN, IGN)
            time.sleep(0.3)
            gcs.drain()
            m = gcs.wait("SERVO_OUTPUT_RAW")
            assert (m.servo5_raw, m.servo6_raw) == (1600, 1600)
            send(0, 0xFFFE)  # both release: back to the radio
            gcs.wait("SERVO_OUTPUT_RAW", lambda m: (m.servo5_raw, m.servo6_raw) == (1450, 1450))
        finally:
            comp.close()


def test_radio_failsafe_when_overrides_stop_without_a_receiver(
    tmp_path: Path, gcs: MavPeer
) -> None:
    params = FAST_STREAMS + SKID + "RC_OVERRIDE_TIME 0.5\nFS_ACTION 2\n"  # FS_THR_ENABLE 1
    with start(tmp_path, gcs, params, "--rc", "none") as sim:
        comp = companion(sim)
        try:
            assert gcs.command(ARM, 1).result == ACCEPTED
            assert drive_until(gcs, comp, (1700, 1300), (1700, 1300))
            t_silent = sim_time_s(gcs)  # overrides stop: no valid RC frame any more
            t_fs = sim_time_before(gcs, "Radio Failsafe")
            assert t_fs - t_silent > (1.0 + 1.5) * 0.8  # RC_FS_TIMEOUT + FS_TIMEOUT
            gcs.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and m.custom_mode == HOLD)
        finally:
            comp.close()


def test_guided_position_target_drives_there_and_auto_flies_the_mission(
    tmp_path: Path, gcs: MavPeer
) -> None:
    """GUIDED: Rover's own controllers drive to a SET_POSITION_TARGET; AUTO: the waypoints."""
    with start(tmp_path, gcs, FAST_STREAMS + SKID, "--speedup", "8"):
        assert gcs.command(ARM, 1).result == ACCEPTED
        assert gcs.command(SET_MODE, CUSTOM, GUIDED).result == ACCEPTED
        pos_only = 0b1101_1111_1000
        gcs.mav.set_position_target_local_ned_send(
            0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, pos_only, 8.0, -6.0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        m = gcs.wait("LOCAL_POSITION_NED", lambda m: math.hypot(m.x - 8.0, m.y + 6.0) < 2.5,
                     timeout=6.0)
        client = MissionClient(255, 190, 1, 1)
        home = MissionItem(0, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_NAV_WAYPOINT)
        lat, lon = ned_to_geodetic(m.x, m.y + 12.0, ORIGIN)  # 12 m east (global: AP_Mission
        wp = MissionItem(1, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,  # refuses local frames)
                         mavlink.MAV_CMD_NAV_WAYPOINT, x=int(lat * 1e7), y=int(lon * 1e7))
        _transfer(gcs, client, client.start_upload([home, wp], time.monotonic()))
        assert gcs.command(SET_MODE, CUSTOM, 10).result == ACCEPTED
        gcs.wait("MISSION_ITEM_REACHED", lambda r: r.seq == 1, timeout=8.0)


# --------------------------------------------------------------------------- commands


def test_do_set_servo_on_a_function_channel_fails_with_statustext(
    tmp_path: Path, gcs: MavPeer
) -> None:
    with start(tmp_path, gcs, FAST_STREAMS + SKID):
        ack = gcs.command(mavlink.MAV_CMD_DO_SET_SERVO, 1, 1700)
        assert ack.result == FAILED
        gcs.wait("STATUSTEXT", lambda m: m.text == "ServoRelayEvent: Channel 1 is already in use")
        assert gcs.command(mavlink.MAV_CMD_DO_SET_SERVO, 5, 1234).result == ACCEPTED  # function 0
        gcs.wait("SERVO_OUTPUT_RAW", lambda m: m.servo5_raw == 1234)
        time.sleep(1.5)  # held with no timeout
        assert gcs.wait("SERVO_OUTPUT_RAW").servo5_raw == 1234


def test_do_set_actuator_is_unsupported(tmp_path: Path, gcs: MavPeer) -> None:
    with start(tmp_path, gcs, FAST_STREAMS + SKID):
        ack = gcs.command(mavlink.MAV_CMD_DO_SET_ACTUATOR, 0.5, 0.5, math.nan, math.nan,
                          math.nan, math.nan, 0)
        assert ack.result == UNSUPPORTED


def test_arming_refused_with_half_a_skid_steering_setup(tmp_path: Path, gcs: MavPeer) -> None:
    with start(tmp_path, gcs, FAST_STREAMS + SKID + "SERVO3_FUNCTION 0\n"):
        assert gcs.command(ARM, 1).result == FAILED
        gcs.wait("STATUSTEXT", lambda m: m.text == "PreArm: check skid steering config")
        assert gcs.command(ARM, 1, 21196).result == ACCEPTED  # forced
        assert servos(gcs)[1] == 0  # SERVO3 has no function: the starboard ESC gets no signal


# --------------------------------------------------------------------------- streams


def test_no_odometry_and_intervals_capped_at_0_8_loop_rate(tmp_path: Path, gcs: MavPeer) -> None:
    with start(tmp_path, gcs, FAST_STREAMS):
        got = gcs.collect(1.5)
        names = {m.get_type() for m in got}
        assert "ODOMETRY" not in names and {"LOCAL_POSITION_NED", "ATTITUDE"} <= names
        origins = [m for m in got if m.get_type() == "GPS_GLOBAL_ORIGIN"]
        assert len(origins) <= 1  # sent when set (at boot) or asked, not streamed
        origin = mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN
        assert gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, origin).result == ACCEPTED
        gcs.wait("GPS_GLOBAL_ORIGIN")
        odo = mavlink.MAVLINK_MSG_ID_ODOMETRY
        assert gcs.command(SET_INTERVAL, odo, 10_000).result == DENIED  # no ap_message
        lpn = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
        assert gcs.command(SET_INTERVAL, lpn, 10_000).result == DENIED  # 100 Hz: too fast
        gcs.wait("STATUSTEXT", lambda m: m.text.startswith("Requested rate for message ID 32"))
        assert gcs.command(GET_INTERVAL, lpn).result == ACCEPTED
        m = gcs.wait("MESSAGE_INTERVAL", lambda m: m.message_id == lpn)
        assert m.interval_us == 100_000  # the old rate kept (SR2_POSITION 10)
        assert gcs.command(SET_INTERVAL, lpn, 25_000).result == ACCEPTED  # 0.8 x 50 Hz
        stamps = [m.time_boot_ms for m in gcs.collect(2.0, "LOCAL_POSITION_NED")]
        rate = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) / 1000.0)
        assert 37 < rate < 41, rate
        gaps = {b - a for a, b in zip(stamps, stamps[1:])}
        assert gaps <= {20, 40}  # sent on 50 Hz main-loop ticks


def test_reboot_parameter_takes_effect_after_reboot(tmp_path: Path, gcs: MavPeer) -> None:
    lpn = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
    with start(tmp_path, gcs, FAST_STREAMS):
        gcs.ensure_linked()
        gcs.mav.param_set_send(1, 1, b"SCHED_LOOP_RATE", 200, mavlink.MAV_PARAM_TYPE_INT16)
        m = gcs.wait("PARAM_VALUE", lambda m: m.param_id == "SCHED_LOOP_RATE")
        assert m.param_value == 200 and m.param_type == mavlink.MAV_PARAM_TYPE_INT16
        assert gcs.command(SET_INTERVAL, lpn, 10_000).result == DENIED  # still the 50 Hz loop
        gcs.command(GET_INTERVAL, lpn)
        assert gcs.wait("MESSAGE_INTERVAL").interval_us == 100_000
        assert gcs.command(REBOOT, 1).result == ACCEPTED
        assert gcs.command(SET_INTERVAL, lpn, 10_000).result == ACCEPTED
        gcs.command(GET_INTERVAL, lpn)
        assert gcs.wait("MESSAGE_INTERVAL").interval_us == 10_000  # 160 Hz allowed now
        gcs.mav.param_request_read_send(1, 1, b"SCHED_LOOP_RATE", -1)
        assert gcs.wait("PARAM_VALUE", lambda m: m.param_id == "SCHED_LOOP_RATE").param_value == 200


STREAM_SAMPLES = 21  # a second of a 20 Hz stream


def test_request_data_stream_and_srn_parameters_set_stream_rates(
    tmp_path: Path, gcs: MavPeer
) -> None:
    """REQUEST_DATA_STREAM (MAVProxy, QGC) sets SRn_ of this link; an SRn_ PARAM_SET too."""
    with start(tmp_path, gcs, ""):
        gcs.ensure_linked()
        gcs.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_POSITION, 20, 1)
        gcs.mav.param_request_read_send(1, 1, b"SR2_POSITION", -1)
        assert gcs.wait("PARAM_VALUE", lambda m: m.param_id == "SR2_POSITION").param_value == 20
        gcs.drain()
        stamps = [gcs.wait("LOCAL_POSITION_NED").time_boot_ms for _ in range(STREAM_SAMPLES)]
        rate = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) / 1000.0)  # autopilot's clock
        assert 17 <= rate <= 22, (rate, stamps)
        gcs.mav.param_set_send(1, 1, b"SR2_POSITION", 0, mavlink.MAV_PARAM_TYPE_INT16)
        gcs.wait("PARAM_VALUE", lambda m: m.param_id == "SR2_POSITION")
        seen: list[Any] = []
        t_off = sim_time_s(gcs)  # the stream is off from here
        while sim_time_s(gcs, seen) < t_off + 1.0:  # one second of the autopilot's time
            seen += gcs.collect(0.1)
        assert not [m for m in seen if m.get_type() == "LOCAL_POSITION_NED"]  # 0: stream off


def test_reboot_refused_while_armed(tmp_path: Path, gcs: MavPeer) -> None:
    with start(tmp_path, gcs, FAST_STREAMS + SKID):
        assert gcs.command(ARM, 1).result == ACCEPTED
        assert gcs.command(REBOOT, 1).result == FAILED


def test_parameters_set_get_and_type(tmp_path: Path, gcs: MavPeer) -> None:
    with start(tmp_path, gcs, FAST_STREAMS):
        gcs.ensure_linked()
        gcs.mav.param_request_read_send(1, 1, b"SYSID_MYGCS", -1)
        m = gcs.wait("PARAM_VALUE", lambda m: m.param_id == "SYSID_MYGCS")
        assert m.param_value == 255 and m.param_type == mavlink.MAV_PARAM_TYPE_INT16
        gcs.mav.param_set_send(1, 1, b"RC_OVERRIDE_TIME", 0.5, mavlink.MAV_PARAM_TYPE_REAL32)
        m = gcs.wait("PARAM_VALUE", lambda m: m.param_id == "RC_OVERRIDE_TIME")
        assert m.param_value == pytest.approx(0.5)
        gcs.mav.param_set_send(1, 1, b"FS_ACTION", 300, mavlink.MAV_PARAM_TYPE_INT8)
        m = gcs.wait("PARAM_VALUE", lambda m: m.param_id == "FS_ACTION")
        assert m.param_value == 127  # AP_Param: clamped to the INT8 range


# --------------------------------------------------------------------------- missions


def test_home_is_mission_slot_0(tmp_path: Path, gcs: MavPeer) -> None:
    with start(tmp_path, gcs, FAST_STREAMS):
        gcs.ensure_linked()
        client = MissionClient(255, 190, 1, 1)
        far = MissionItem(0, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                          mavlink.MAV_CMD_NAV_WAYPOINT, x=10 * 10**7, y=10 * 10**7)
        wp = MissionItem(1, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                         mavlink.MAV_CMD_NAV_WAYPOINT, x=int(20.2401e7), y=int(-103.1e7))
        _transfer(gcs, client, client.start_upload([far, wp], time.monotonic()))
        items = _transfer(gcs, client, client.start_download(time.monotonic()))
        assert len(items) == 2
        assert items[0].command == mavlink.MAV_CMD_NAV_WAYPOINT
        assert (items[0].x, items[0].y) == (int(round(20.24e7)), int(round(-103.10e7)))  # home
        # MissionClient answers ArduPilot's MISSION_REQUEST with a float MISSION_ITEM, so the
        # stored latitude carries float32 rounding (AP_Mission convert_MISSION_ITEM_to_..._INT)
        assert abs(items[1].x - wp.x) <= 20 and items[1].y == wp.y
        assert gcs.command(SET_MODE, CUSTOM, 10).result == ACCEPTED  # AUTO: a mission now


def _transfer(peer: MavPeer, client: MissionClient, first: list) -> list[MissionItem]:
    for m in first:
        peer.mav.send(m)
    deadline = time.monotonic() + 5.0
    while not client.done:
        assert time.monotonic() < deadline, "mission transfer did not finish"
        m = peer.recv(0.05)
        now = time.monotonic()
        for o in (client.handle(m, now) if m is not None else []) + client.poll(now):
            peer.mav.send(o)
    assert client.result == mavlink.MAV_MISSION_ACCEPTED, client.error
    return client.items


# --------------------------------------------------------------------------- failsafes


def test_gcs_failsafe_takes_fs_action(tmp_path: Path, gcs: MavPeer) -> None:
    # FS_THR_ENABLE 0: Rover names a failsafe after the check that notices the timeout
    # elapsed (failsafe_trigger's type_str), and the radio check runs 5x as often.
    params = FAST_STREAMS + SKID + "FS_GCS_ENABLE 1\nFS_GCS_TIMEOUT 2\nFS_ACTION 2\n"
    params += "FS_THR_ENABLE 0\n"
    with start(tmp_path, gcs, params, "--speedup", "4") as sim:
        comp = companion(sim)  # sysid 1 = SYSID_MYGCS: its heartbeat feeds the failsafe
        try:
            arm_manual(comp)
            assert drive_until(gcs, comp, (1700, 1300), (1700, 1300))
            t_silent = sim_time_s(gcs)  # the companion goes silent (the gcs is not sysid 1)
            t_fs = sim_time_before(gcs, "GCS Failsafe")
            assert t_fs - t_silent > (2.0 + 1.5) * 0.8  # FS_GCS_TIMEOUT + FS_TIMEOUT
            gcs.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and m.custom_mode == HOLD)
            assert servos(gcs) == (TRIM, TRIM)
        finally:
            comp.close()


# --------------------------------------------------------------------------- --params


QGC_FILE = (
    "# Onboard parameters for Vehicle 1\n# Vehicle-Id Component-Id Name Value Type\n"
    "1\t1\tSYSID_MYGCS\t1\t4\n1\t1\tRC_OVERRIDE_TIME\t0.75\t9\n1\t190\tOTHER_COMP\t3\t6\n"
)


@pytest.mark.parametrize("text", ["SYSID_MYGCS,1\nRC_OVERRIDE_TIME,0.75\n", QGC_FILE])
def test_params_file_formats(tmp_path: Path, gcs: MavPeer, text: str) -> None:
    with start(tmp_path, gcs, FAST_STREAMS + text):
        gcs.ensure_linked()
        for name, want in ((b"SYSID_MYGCS", 1.0), (b"RC_OVERRIDE_TIME", 0.75)):
            gcs.mav.param_request_read_send(1, 1, name, -1)
            m = gcs.wait("PARAM_VALUE", lambda m, n=name: m.param_id == n.decode())
            assert m.param_value == pytest.approx(want)


def test_bad_params_file_exits_2_naming_the_line(tmp_path: Path) -> None:
    f = tmp_path / "bad.parm"
    f.write_text("SYSID_MYGCS 1\n# fine\nRC_OVERRIDE_TIME abc\n")
    cmd = [sys.executable, "-m", "sim_bridge.cli", "serve", "--listen", "127.0.0.1:0",
           "--autopilot", "ardupilot", "--params", str(f)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=30)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and f"{f}:3" in lines[0] and "abc" in lines[0], r.stderr


# --------------------------------------------------------------------------- lockstep


LONG_GAP_MS = 40  # 40 Hz state on the 50 Hz loop: gaps 20, 20, 20, 40 ms, repeating


def engage_lockstep(comp: MavPeer) -> int:
    """Send the first override and a stamped request in ONE datagram (handled in one go, no
    physics step between them); returns the request's time_boot_ms. Every state message
    stamped up to then left while the simulator free-ran; the first one after it is the
    first the simulator waits at."""
    v = [IGN] * 8
    v[0] = v[2] = TRIM
    msgs = [comp.mav.rc_channels_override_encode(1, 1, *v),
            comp.mav.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                         mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                                         0, 0, 0, 0, 0, 0)]
    data = b""
    for m in msgs:
        data += m.pack(comp.mav)
        comp.mav.seq = (comp.mav.seq + 1) % 256
    comp.conn.write(data)
    return int(comp.wait("ATTITUDE_QUATERNION", timeout=5.0).time_boot_ms)


def test_lockstep_steps_between_state_messages_and_is_deterministic(tmp_path: Path) -> None:
    """Lockstep with 40 Hz state: after each LOCAL_POSITION_NED the simulator waits for the
    override, then runs the physics steps up to the next one; two runs are identical.
    Until its first thruster command the simulator free-runs on the wall clock, so the
    test's companion sends one override, learns the simulation time by which that override
    was handled (a stamped request in the same datagram), and from the first state message
    after that time W (the first one the simulator waits at) answers every state message
    exactly once:
    no override is ever in flight for a state it was not meant for, however late the test
    process runs. It arms at a state message T0 >= W on the same phase of the 40 Hz
    pattern in both runs (the first after a 40 ms gap) and drives a schedule in time since
    T0; before T0 the boat lies disarmed in calm water, so where T0 falls does not matter."""
    from sim_bridge.vehicle.harness import sim_config

    cfg = sim_config(tmp_path, lockstep__step_timeout_s=30.0, lockstep__idle_after_s=30.0)
    params = SKID + "SR2_POSITION 50\nSR2_EXTRA1 50\n"
    t_cmd, t_end = 500, 2500  # ms after T0

    def schedule(t_ms: int) -> tuple[int, int]:
        if t_ms < t_cmd:
            return TRIM, TRIM
        k = (t_ms - t_cmd) // 20
        return 1650 + (k % 25) * 8, 1750 - (k % 15) * 10

    def run(n: int) -> dict[int, tuple[float, float, float]]:
        peer = MavPeer.gcs()
        d = tmp_path / f"run{n}"
        d.mkdir()
        sim = start(d, peer, params, "--lockstep", "--config", str(cfg))
        samples: dict[int, tuple[float, float, float]] = {}
        armed = False
        try:
            with sim:
                comp = companion(sim)
                peer.wait("LOCAL_POSITION_NED")
                engaged_ms = engage_lockstep(comp)
                t0: int | None = None
                prev, gap = -1, 0
                deadline = time.monotonic() + 60.0
                while time.monotonic() < deadline:
                    first = peer.recv(0.5)
                    batch = ([first] if first is not None else []) + peer.drain()
                    latest = None
                    for m in batch:
                        if m.get_type() == "LOCAL_POSITION_NED":
                            latest, gap, prev = m, m.time_boot_ms - prev, m.time_boot_ms
                            if t0 is not None:
                                samples[m.time_boot_ms - t0] = (m.x, m.y, m.vx)
                        elif m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
                            armed = armed or bool(m.base_mode & ARMED)
                    if latest is None:
                        continue
                    t = latest.time_boot_ms
                    if t <= engaged_ms:
                        continue  # sent while free-running: the simulator does not wait here
                    if t0 is None and gap == LONG_GAP_MS:
                        t0 = t  # arm here: handled before this state's answer
                        comp.mav.command_long_send(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0)
                    if t0 is not None and t - t0 >= t_end:
                        break
                    rc(comp, *schedule(0 if t0 is None else t - t0))
                comp.close()
        finally:
            peer.close()
        assert armed, "the simulator did not arm"
        assert "0 lockstep timeouts" in sim.output, sim.output
        return {t: v for t, v in samples.items() if t <= t_end}

    a, b = run(1), run(2)
    assert a == b
    stamps = sorted(a)[1:]  # after the sample at T0
    gaps = {y - x for x, y in zip(stamps, stamps[1:])}
    assert gaps == {20, 40}  # 40 Hz state on the 50 Hz loop: 2 or 4 physics steps each
    assert a[stamps[-1]][2] > 0.3  # it moved
