"""`usv-sim physics`: ArduPilot's JSON physics protocol, sans I/O (no firmware needed).

The packets are built as SIM_JSON.cpp sends them (`uint16 magic, uint16 frame_rate,
uint32 frame_count, uint16 pwm[16]`); the answers are read back as SITL reads them
(compact JSON, newline framed; its clock advances by the truncated timestamp step).
"""

from __future__ import annotations

import json
import math
import struct

import pytest

from sim_bridge.disturbances import load_disturbances
from sim_bridge.physics.boat import Boat
from sim_bridge.physics.protocol import (
    GRAVITY,
    HOLD_RELEASE_S,
    MAGIC_16,
    MAGIC_32,
    JsonPhysics,
    parse_frame,
)
from usv_companion.config.thrusters import load_thrusters
from usv_companion.model.thrust_table import ThrustMap

RATE = 400
NEUTRAL = 1500


def packet(count: int, port: int = NEUTRAL, stbd: int = NEUTRAL, rate: int = RATE,
           channels: int = 16, magic: int = MAGIC_16, other: int = NEUTRAL) -> bytes:
    pwm = [other] * channels
    pwm[0], pwm[2] = port, stbd  # SERVO1 = port ESC, SERVO3 = starboard ESC (sim.yaml)
    return struct.pack(f"<HHI{channels}H", magic, rate, count, *pwm)


@pytest.fixture(scope="module")
def thrusters():
    return load_thrusters()


def make(vehicle, thrusters, preset: str = "calm", hold: bool = False, seed: int = 0):
    dist = load_disturbances(preset)
    return JsonPhysics(lambda: Boat(vehicle, dist, thrusters, seed), 1, 3, NEUTRAL, hold)


def reply(raw: bytes | None) -> dict:
    assert raw is not None
    text = raw.decode("ascii")
    assert text.startswith("\n") and text.endswith("\n"), "newline framed"
    assert " " not in text, "SITL's parser refuses spaces"
    return json.loads(text)


def test_frames_parsed_and_bad_packets_named() -> None:
    f = parse_frame(packet(7, 1600, 1400))
    assert not isinstance(f, str)
    assert (f.frame_rate, f.frame_count, f.pwm[0], f.pwm[2]) == (RATE, 7, 1600, 1400)
    f32 = parse_frame(packet(3, channels=32, magic=MAGIC_32))
    assert not isinstance(f32, str) and len(f32.pwm) == 32
    assert parse_frame(b"\x1a\x48") == "short"
    assert parse_frame(packet(1, magic=1234)) == "magic"
    assert parse_frame(packet(1)[:-2]) == "size"
    assert parse_frame(packet(1, channels=32, magic=MAGIC_16)) == "size"
    assert parse_frame(packet(1, rate=0)) == "frame_rate"


def test_reply_carries_every_field_sitl_needs(vehicle, thrusters) -> None:
    ph = make(vehicle, thrusters)
    d = reply(ph.handle(packet(0)))
    assert set(d) == {"timestamp", "imu", "position", "velocity", "attitude"}
    assert set(d["imu"]) == {"gyro", "accel_body"}
    # a level boat at rest: the accelerometer reads -g on its z (down) axis
    assert d["imu"]["accel_body"] == [0.0, 0.0, pytest.approx(-GRAVITY, abs=1e-6)]
    assert d["position"] == [0, 0, 0] and d["velocity"] == [0, 0, 0]


def test_new_frames_step_the_boat_through_the_thrust_table(vehicle, thrusters) -> None:
    ph = make(vehicle, thrusters)
    table = ThrustMap(thrusters)
    for k in range(RATE):  # 1 s ahead at full ahead on both
        d = reply(ph.handle(packet(k, 1700, 1700)))
    assert ph.boat.T == (pytest.approx(table.pwm_to_thrust(1700)),) * 2
    assert ph.steps == RATE
    assert d["velocity"][0] > 0.1 and abs(d["velocity"][1]) < 1e-6  # heading north
    assert d["position"][0] > 0.0
    assert d["imu"]["accel_body"][0] > 0.0  # speeding up
    # turning: port ahead, starboard astern gives a positive (clockwise) yaw rate
    for k in range(RATE, 2 * RATE):
        d = reply(ph.handle(packet(k, 1700, 1300)))
    assert d["imu"]["gyro"][2] > 0.05 and d["attitude"][2] > 0.0


def test_only_the_wired_outputs_drive_the_thrusters(vehicle, thrusters) -> None:
    ph = make(vehicle, thrusters)
    for k in range(50):
        d = reply(ph.handle(packet(k, other=1900)))  # every other output at full
    assert ph.boat.T == (0.0, 0.0)
    assert d["velocity"] == [0, 0, 0]


def test_resent_frame_answered_unchanged_without_a_step(vehicle, thrusters) -> None:
    ph = make(vehicle, thrusters)
    for k in range(20):
        first = ph.handle(packet(k, 1800, 1600))
    z = ph.boat.state()
    again = ph.handle(packet(19, 1100, 1100))  # SITL resends the same frame_count
    assert again == first
    assert ph.boat.state() == z and ph.steps == 20 and ph.resent == 1


def test_sitl_restart_detected_and_the_boat_starts_again(vehicle, thrusters) -> None:
    ph = make(vehicle, thrusters)
    fresh = reply(ph.handle(packet(0, 1800, 1800)))
    for k in range(1, 200):
        moved = reply(ph.handle(packet(k, 1800, 1800)))
    assert moved["position"][0] > 0.0
    restarted = reply(ph.handle(packet(0, 1800, 1800)))  # frame_count back: a new SITL
    assert ph.restarts == 1
    assert restarted == fresh  # same seed, same first step, clock from 0 again


def test_bad_packets_ignored_state_kept(vehicle, thrusters) -> None:
    ph = make(vehicle, thrusters)
    for k in range(10):
        ph.handle(packet(k, 1700, 1700))
    z, t = ph.boat.state(), ph.t
    for bad in (b"", b"junk", packet(10, magic=999), packet(10)[:30], packet(10, rate=0)):
        assert ph.handle(bad) is None
    assert sum(ph.ignored.values()) == 5
    assert ph.boat.state() == z and ph.t == t
    assert ph.handle(packet(10, 1700, 1700)) is not None  # and the stream goes on


@pytest.mark.parametrize("rate", [1200, 400, 333, 50])
def test_firmware_clock_advances_by_whole_frames(vehicle, thrusters, rate) -> None:
    """SITL's clock: += (timestamp - last) * 1e6, truncated to microseconds
    (SIM_JSON.cpp recv_fdm). Ours lands on whole frames of 1/frame_rate, and the truth
    log's time is that clock."""
    ph = make(vehicle, thrusters)
    fw_us, last = 0, 0.0
    step_us = round(1e6 / rate)
    for k in range(3 * rate):
        stamp = reply(ph.handle(packet(k, rate=rate)))["timestamp"]
        fw_us += int((stamp - last) * 1e6)
        last = stamp
        assert fw_us == (k + 1) * step_us
    assert ph.t_us == fw_us and ph.truth is not None and ph.truth[1] == fw_us / 1e6


def test_hold_until_thrust_ignores_boot_glitches(vehicle, thrusters) -> None:
    ph = make(vehicle, thrusters, preset="paper-5.2", hold=True)
    k = 0
    for _ in range(RATE):  # a second at neutral: current and wind do not move it
        d = reply(ph.handle(packet(k)))
        k += 1
    # the outputs' 1000 us while the firmware loads its parameters (20 ms measured; here
    # ten times the release time): below the thrust table, not a command
    for _ in range(int(10 * HOLD_RELEASE_S * RATE)):
        ph.handle(packet(k, 1000, 1000))
        k += 1
    for _ in range(int(0.5 * HOLD_RELEASE_S * RATE)):  # an in-range pulse shorter than it
        ph.handle(packet(k, 1700, 1700))
        k += 1
    d = reply(ph.handle(packet(k)))
    k += 1
    assert ph.held and d["position"] == [0, 0, 0] and ph.boat.t == 0.0
    for n in range(int(2 * HOLD_RELEASE_S * RATE)):
        d = reply(ph.handle(packet(k, 1700, 1700)))
        k += 1
        if n < int(HOLD_RELEASE_S * RATE) - 1:
            assert ph.held, n
    assert not ph.held and ph.boat.t > 0.0
    for _ in range(RATE // 10):
        d = reply(ph.handle(packet(k, 1700, 1700)))
        k += 1
    assert d["position"][0] > 0.0


def test_same_seed_same_sea(vehicle, thrusters) -> None:
    runs = []
    for _ in range(2):
        ph = make(vehicle, thrusters, preset="paper-5.2", seed=4)
        for k in range(2 * RATE):
            out = ph.handle(packet(k, 1650, 1550))
        runs.append(out)
    assert runs[0] == runs[1]
    other = make(vehicle, thrusters, preset="paper-5.2", seed=5)
    for k in range(2 * RATE):
        out = other.handle(packet(k, 1650, 1550))
    assert out != runs[0]
    assert all(math.isfinite(v) for v in reply(out)["position"])
