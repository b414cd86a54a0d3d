"""What exists only while the controller is engaged, around the pure pipeline (issue 18).

`Tracker` holds the path being flown and its clock, the control step on each new state
sample (guidance + controller + allocation, `usv_companion.pipeline`, then the bumpless
blend of `retune.py`), the metrics, the latest tick record and output, the controller
telemetry and the status line's numbers. `start()` begins a session's path, `join()`
switches it to an edited mission's path without a gap; a path taken on part-way (a
restart resumed, an edit joined) runs on a ramped clock from the boat's own speed along it
(`trajectory/retime.py`, one implementation for both); `restart()`
is what engaging and leaving a failsafe share (the controller from s = 0, the effect check
afresh). It sends nothing itself: `CompanionCore` commands the thrust it computes.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.autopilots.base import EffectCheck
from usv_companion.config.companion import CompanionConfig, CompanionSettings
from usv_companion.config.control import ControlConfig
from usv_companion.core.xp import FLOAT
from usv_companion.metrics import MetricsAccumulator
from usv_companion.pipeline import BoatState, ControlPipeline, TickOutput
from usv_companion.service.logs import tick_row
from usv_companion.service.resume import MissionKey, join_path
from usv_companion.service.retune import BumplessBlend
from usv_companion.service.state_input import StateSample
from usv_companion.trajectory.base import TrajectoryPoint
from usv_companion.trajectory.from_mission import MissionTrajectory
from usv_companion.trajectory.retime import PathClock, along_path_fraction

Message = mavlink.MAVLink_message
MS_PER_S = 1000.0
TELEMETRY_FIELDS = (
    "e_u", "e_psi", "s_u", "s_psi", "K1_u", "K1_psi", "u_d", "psi_d", "x_e", "y_e",
    "T_port", "T_stbd",
)
"""Controller internals streamed as NAMED_VALUE_FLOAT (names <= 10 characters)."""


@dataclass
class Status:
    """What the console status line and the summary show."""

    engaged: bool
    reason: str  # why not engaged (or "tracking")
    t: float  # trajectory time [s]
    position_error: float
    u: float
    u_d: float
    psi: float
    psi_d: float
    T_port: float
    T_stbd: float
    K1_u: float
    K1_psi: float


@dataclass(frozen=True)
class Step:
    """One control step: path time, the step's dt, the reference, the output, |error|;
    `done`: the path is over (nothing else is set)."""

    t: float
    dt: float = 0.0
    p: TrajectoryPoint | None = None
    o: TickOutput | None = None
    err: float = math.nan
    done: bool = False


class Tracker:
    def __init__(self, cfg: CompanionConfig, now: float) -> None:
        self.cfg = cfg
        self.pipeline = ControlPipeline(cfg.control, cfg.vehicle, FLOAT)
        self.blend = BumplessBlend(cfg.vehicle.thrust_min, cfg.vehicle.thrust_max)
        self.trajectory: MissionTrajectory | None = None
        self.key: MissionKey = (0, "")  # the mission the session flies (its progress file)
        self.start_xy: tuple[float, float] = (0.0, 0.0)  # where its path was built from
        self.clock = PathClock(0.0, 0.0)  # path time from the autopilot's time
        self.t_traj = 0.0
        self.last_tick_t: float | None = None
        self.reached_upto = -1.0
        self.metrics: MetricsAccumulator | None = None
        self.last_out: TickOutput | None = None
        self.last_position_error = math.nan
        self.last_record: tuple[float, ...] | None = None  # the latest TICK_FIELDS row
        self.last_telemetry = -math.inf
        self.t_boot = now

    def retune(self, control: ControlConfig, blend: bool) -> None:
        """A new pipeline with the tuned gains and the running states; `blend`: the
        thrust goes from the old pipeline's to the new one's (`BumplessBlend`)."""
        new = ControlPipeline(control, self.cfg.vehicle, FLOAT)
        new.adopt_state(self.pipeline)
        self.pipeline = new
        if blend:
            self.blend.pending = True

    def start(self, traj: MissionTrajectory, key: MissionKey, start_xy: tuple[float, float],
              sample: StateSample, t_start: float, resumed: bool, effect: EffectCheck,
              ramp_s: float) -> None:
        """A session's path from path time `t_start` (0, or where a restart resumes: on
        the clock ramped over `ramp_s` from the boat's speed along the path)."""
        self.trajectory = traj
        self.key, self.start_xy = key, start_xy
        self.clock = self._clock(traj, sample, t_start, ramp_s if resumed else 0.0)
        self.t_traj = t_start
        self.reached_upto = t_start if resumed else -1.0
        self.metrics = MetricsAccumulator(FLOAT, track_overshoot=False, track_position=True,
                                          thrusters=self.cfg.thrusters, pwm_rounded=True)
        self.restart(sample.t, effect)

    def join(self, build: Callable[[tuple[float, float]], MissionTrajectory], key: MissionKey,
             sample: StateSample, far_m: float, ramp_s: float) -> tuple[float, float]:
        """The session's mission changed: go on along its new path at the point nearest the
        boat (`resume.join_path`), on the clock ramped over `ramp_s` from the boat's speed
        along it, the controller's states kept (no gap in control). (path time, distance
        off); MissionRejected from `build` if it cannot be flown."""
        st = sample.state
        traj, start, t, off = join_path(build, self.start_xy, (st.x, st.y), self.t_traj, far_m)
        self.trajectory, self.key, self.start_xy = traj, key, start
        self.clock = self._clock(traj, sample, t, ramp_s)
        self.t_traj, self.reached_upto = t, t
        return t, off

    @staticmethod
    def _clock(traj: MissionTrajectory, sample: StateSample, t: float,
               ramp_s: float) -> PathClock:
        """The path's clock from path time `t` at the sample's time, ramped over `ramp_s`
        from the boat's speed along the path there (0: the plain clock)."""
        if ramp_s <= 0.0:
            return PathClock(sample.t, t)
        st: BoatState = sample.state
        sigma_0 = along_path_fraction(traj.sample(t), st.psi, st.u, st.v)
        return PathClock(sample.t, t, sigma_0, ramp_s)

    def restart(self, sample_t: float, effect: EffectCheck) -> None:
        """The controller from s = 0 and the effect check afresh (engaging, failsafe end)."""
        self.pipeline.reset()
        self.blend.reset()
        self.last_tick_t = None
        effect.start(sample_t)

    def step(self, sample: StateSample, s: CompanionSettings) -> Step | None:
        """The control step on a new sample; None: no new sample (hold, integrate nothing)."""
        traj = self.trajectory
        assert traj is not None
        st = sample.state
        if self.last_tick_t is not None and sample.t <= self.last_tick_t:
            return None
        # dt is the time between the samples the controller acts on, in both timings: state
        # slower than the tick (ArduPilot 40 Hz, PX4 30 Hz) integrates the time that passed
        if self.last_tick_t is not None:
            dt = min(max(sample.t - self.last_tick_t, 0.0), s.max_tick_dt_s)
        else:
            dt = 1.0 / s.control_rate_hz
        if dt <= 0.0:
            return None
        self.last_tick_t = sample.t
        heading = math.cos(self.last_out.e_psi) if self.last_out is not None else 0.0
        t = self.clock.step(sample.t, heading)
        if t > traj.duration:
            return Step(t, done=True)
        p = self.clock.point(traj, t)
        o = self.pipeline.step_trajectory(dt, p, st)
        o = self.blend.apply(o, self.last_out, sample.t, s.param_blend_s)
        self.last_out = o
        ex, ey = st.x - p.x, st.y - p.y
        err = math.sqrt(ex * ex + ey * ey)
        self.last_position_error = err
        if self.metrics is not None:
            self.metrics.update(t, dt, o.e_u, o.e_psi, st.u, o.u_d, o.saturated, o.T_port,
                                o.T_stbd, err)
        return Step(t, dt, p, o, err)

    def advance(self, step: Step, sample: StateSample) -> list[int]:
        """The step's thrust was sent: record it, move the path clock; the mission items
        reached since the last step."""
        assert self.trajectory is not None and step.p is not None and step.o is not None
        self.last_record = tick_row(step.t, sample, step.dt, step.p, step.o, step.err)
        reached = self.trajectory.reached_between(self.reached_upto, step.t)
        self.reached_upto = step.t
        self.t_traj = step.t
        return reached

    def finish(self) -> list[int]:
        """The path is over: the items not yet reported reached; no path any more."""
        traj = self.trajectory
        assert traj is not None
        self.trajectory = None
        return traj.reached_between(self.reached_upto, math.inf)

    def take_record(self) -> tuple[float, ...] | None:
        """The TICK_FIELDS row of the latest engaged tick, once."""
        row, self.last_record = self.last_record, None
        return row

    def telemetry(self, now: float, rate_hz: float, engaged: bool) -> list[Message]:
        """TELEMETRY_FIELDS as NAMED_VALUE_FLOAT at `rate_hz` while engaged."""
        if rate_hz <= 0 or not engaged or self.last_out is None:
            return []
        if now - self.last_telemetry < 1.0 / rate_hz:
            return []
        self.last_telemetry = now
        ms = int((now - self.t_boot) * MS_PER_S) & 0xFFFFFFFF
        o = self.last_out
        return [
            mavlink.MAVLink_named_value_float_message(ms, k.encode(), float(getattr(o, k)))
            for k in TELEMETRY_FIELDS
        ]

    def status(self, engaged: bool, reason: str, sample: StateSample | None) -> Status:
        o, st = self.last_out, (sample.state if sample else None)
        nan = math.nan
        return Status(
            engaged=engaged,
            reason=reason,
            t=self.t_traj,
            position_error=self.last_position_error,
            u=st.u if st else nan,
            u_d=o.u_d if o else nan,
            psi=FLOAT.wrap(st.psi) if st else nan,
            psi_d=o.psi_d if o else nan,
            T_port=o.T_port if o else nan,
            T_stbd=o.T_stbd if o else nan,
            K1_u=o.K1_u if o else nan,
            K1_psi=o.K1_psi if o else nan,
        )
