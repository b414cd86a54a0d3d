"""ArduPilot's JSON physics protocol, sans I/O: one servo packet in, one JSON state out.

ArduPilot SITL (`--model JSON:HOST`, libraries/SITL/SIM_JSON.cpp) sends every physics
frame a binary packet `uint16 magic, uint16 frame_rate, uint32 frame_count,
uint16 pwm[16]` (magic 18458; 32 outputs with magic 29569) and waits for the state:
`timestamp` [s], `imu.gyro` [rad/s] and `imu.accel_body` [m/s^2] in the body frame (the
specific force an accelerometer measures, gravity included: a level boat at rest reads
(0, 0, -g)), `position` and `velocity` NED [m, m/s] and `attitude` (roll, pitch, yaw)
[rad]. Rules (ArduPilot's JSON interface description):

* one physics step of dt = 1 / frame_rate per new frame_count;
* a frame sent again (the same frame_count: SITL resends after 10 s without an answer)
  gets the same answer, the boat does not move;
* frame_count going back means SITL restarted: the boat starts again from its initial
  state (same seed);
* a packet of another size or magic, or frame_rate 0, is ignored (counted);
* the answer is compact JSON (SITL's parser refuses spaces) framed by newlines.

The boat is `sim_bridge.physics.boat.Boat`; the PWM of the two wired outputs (the
simulator's `wiring` for ArduPilot) drives its ESCs. With `hold_until_thrust` the boat
and its disturbances stay at t = 0 until a wired output first leaves neutral (as
`usv-sim serve --start-paused` holds it until armed). What counts is a pulse inside
the boat's thrust table (its first to last PWM) for HOLD_RELEASE_S: the 1000 us the
outputs give for 20 ms while the firmware loads its parameters is below the table and
does not count; the companion's first command starts the boat within one control tick,
as the headless scenario starts it at once. So a run on the firmware meets the
same sea as the headless scenario of the same seed while the firmware boots and its
estimator settles.
"""

from __future__ import annotations

import math
import struct
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

from sim_bridge.physics.boat import NO_PULSE, Boat, Kinematics

MAGIC_16 = 18458
MAGIC_32 = 29569
HEADER = struct.Struct("<HHI")
PACKETS = {MAGIC_16: struct.Struct("<HHI16H"), MAGIC_32: struct.Struct("<HHI32H")}
GRAVITY = 9.80665  # m/s^2, ArduPilot's GRAVITY_MSS
HOLD_RELEASE_S = 0.01  # a command this long (physics time) ends the hold: one control tick
STAMP_FORMAT = "{:.9f}"
US_PER_S = 1_000_000
STAMP_MARGIN_US = 0.5  # each timestamp step exceeds the whole microseconds meant by this
TRUTH_FIELDS = (
    "frame", "t", "t_boat", "north", "east", "psi", "u", "v", "r", "v_north", "v_east",
    "pwm_port", "pwm_stbd", "T_port", "T_stbd",
)
"""One truth-log row per new frame: `t` is the physics time sent to the firmware (its
clock, exactly: its microseconds since boot), `t_boat` the time the boat has moved (0
while held)."""


@dataclass(frozen=True)
class ServoFrame:
    frame_rate: int
    frame_count: int
    pwm: tuple[int, ...]


def parse_frame(packet: bytes) -> ServoFrame | str:
    """The frame, or why the packet is not one."""
    if len(packet) < HEADER.size:
        return "short"
    magic = HEADER.unpack_from(packet)[0]
    fmt = PACKETS.get(magic)
    if fmt is None:
        return "magic"
    if len(packet) != fmt.size:
        return "size"
    _, rate, count, *pwm = fmt.unpack(packet)
    if rate == 0:
        return "frame_rate"
    return ServoFrame(rate, count, tuple(pwm))


STATE_JSON = (
    '\n{"timestamp":%s,"imu":{"gyro":[0,0,%.6f],"accel_body":[%.6f,%.6f,%.6f]},'
    '"position":[%.6f,%.6f,0],"velocity":[%.6f,%.6f,0],"attitude":[0,0,%.6f]}\n'
)
"""Compact, fixed point (no exponents, no spaces), a level boat: roll = pitch = 0."""


def state_json(stamp: str, k: Kinematics) -> bytes:
    """SITL's JSON input for the boat's true state at timestamp `stamp`."""
    return (STATE_JSON % (stamp, k.r, k.a_x, k.a_y, -GRAVITY, k.north, k.east, k.v_north,
                          k.v_east, math.remainder(k.psi, math.tau))).encode("ascii")


class FirmwareClock:
    """The firmware's clock as SITL derives it from our timestamps, to the microsecond.

    SIM_JSON.cpp adds `(timestamp - last_timestamp) * 1e6` to its uint64 microsecond
    clock each frame (truncated; its first `last_timestamp` is 0) and the HAL's time is
    that clock (AP_HAL_SITL SITL_State: stop_clock(timestamp_us)). Each timestamp here
    is chosen so that the truncated step is exactly the whole microseconds meant: its
    step is STAMP_MARGIN_US more, and the arithmetic is SITL's own on the same doubles
    (both parse the decimal text correctly rounded)."""

    def __init__(self) -> None:
        self.us = 0  # the firmware's micros64()
        self.sent = 0.0  # the last timestamp as the firmware parsed it

    def advance(self, step_us: int) -> str:
        """The timestamp text that moves the firmware's clock by step_us."""
        text = STAMP_FORMAT.format(self.sent + (step_us + STAMP_MARGIN_US) / US_PER_S)
        parsed = float(text)
        self.us += int((parsed - self.sent) * US_PER_S)
        self.sent = parsed
        return text


class JsonPhysics:
    """`handle(packet) -> reply | None`; `truth` is the row of the latest new frame."""

    def __init__(self, new_boat: Callable[[], Boat], port_output: int, stbd_output: int,
                 neutral_pwm: int, hold_until_thrust: bool = False) -> None:
        self.new_boat = new_boat
        self.outputs = (port_output - 1, stbd_output - 1)
        self.neutral = neutral_pwm
        self.hold_until_thrust = hold_until_thrust
        self.ignored: Counter[str] = Counter()
        self.restarts = 0
        self.resent = 0
        self.lost = 0  # frame_count jumps forward by more than one
        self.steps = 0
        self._reset()

    def _reset(self) -> None:
        self.boat = self.new_boat()
        self.clock = FirmwareClock()
        self.t_us = 0
        self.held = self.hold_until_thrust
        self.thrust_for = 0.0  # physics time a wired output has been off neutral (held)
        self.last_count: int | None = None
        self.last_reply = b""
        self.truth: tuple[float, ...] | None = None

    @property
    def t(self) -> float:
        """The firmware's time [s] (its time_boot of the latest frame)."""
        return self.t_us / US_PER_S

    def handle(self, packet: bytes) -> bytes | None:
        f = parse_frame(packet)
        if isinstance(f, str):
            self.ignored[f] += 1
            return None
        last = self.last_count
        if last is not None and f.frame_count == last:
            self.resent += 1
            return self.last_reply
        if last is not None and f.frame_count < last:
            self.restarts += 1
            self._reset()
        elif last is not None and f.frame_count > last + 1:
            self.lost += f.frame_count - last - 1
        p, s = self.outputs
        if max(p, s) >= len(f.pwm):
            self.ignored["outputs"] += 1
            return None
        pwm = (f.pwm[p], f.pwm[s])
        stamp = self.clock.advance(round(US_PER_S / f.frame_rate))
        dt = (self.clock.us - self.t_us) / US_PER_S
        self.t_us = self.clock.us
        if self.held:
            off = any(self._command(v) for v in pwm)
            self.thrust_for = self.thrust_for + dt if off else 0.0
            self.held = self.thrust_for < HOLD_RELEASE_S
        if not self.held:
            self.boat.step(dt, *pwm)
        self.steps += 1
        self.last_count = f.frame_count
        k = self.boat.kinematics()
        self.last_reply = state_json(stamp, k)
        T = self.boat.T
        self.truth = (
            f.frame_count, self.t, self.boat.t, k.north, k.east, k.psi, k.u, k.v, k.r,
            k.v_north, k.v_east, pwm[0], pwm[1], T[0], T[1],
        )
        return self.last_reply

    def _command(self, pwm: int) -> bool:
        """A pulse that asks for thrust: off neutral, inside the boat's thrust table."""
        table = self.boat.thrusters.table.pwm
        return pwm not in (NO_PULSE, self.neutral) and table[0] <= pwm <= table[-1]
