"""The companion service, sans-I/O: MAVLink messages and time in, messages out (issue 4).

`CompanionCore.handle(msg, now)` digests one message from the link and returns replies;
`tick(now)` runs one control tick (realtime timing: at `control_rate_hz`; odometry
timing: after each new state sample); `periodic(now)` does the housekeeping (heartbeat,
stream requests, failsafes, mission protocol timeouts). `now` is the monotonic clock in
seconds. The math is the core library's (`usv_companion.pipeline`), unchanged.

Autopilot rules (issue 11) are the profile's (`usv_companion/autopilots/`), chosen from
the autopilot's HEARTBEAT or pinned by `companion.autopilot`: modes, engage rule, output
path, state messages and rates, home slot, effect check, proof of life.

Engagement (issue 4 scope 5): the controller drives only while the autopilot is armed,
in the profile's engage mode, the profile has no objection (ArduPilot: the operator's RC
override switch), a mission is loaded and fresh state arrives. Commands that show no
effect for `effect_check.timeout_s` end the session until the operator re-engages.
Stale state or a lost heartbeat is a failsafe: neutral thrust and a warning, resuming
when fresh data returns (the trajectory clock keeps running; the controller restarts
with s = 0). Any other reason ends the session: the outputs are released, and the next
engagement starts the mission's path from the beginning (from where the boat is, if it
is far away). A mission changed under a session is joined from where the boat is,
without a gap (`Tracker.join`). A restart of the process mid-session resumes it or waits
for the operator (`resume.py`).

The pieces (issue 18): the session is one `Phase` with a transition table (`session.py`);
which mission is current, and its protocols, is the `MissionBook` (`mission_book.py`),
whose events this class answers; what exists only while engaged is the `Tracker`
(`tracker.py`); events and the rejection report are `events.py`'s. This class keeps the
wiring, the message dispatch, the blockers and engage / end / failsafe.
"""

from __future__ import annotations

from typing import Any, Generic, TypeVar

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.autopilots.base import AutopilotProfile
from usv_companion.config.companion import CompanionConfig
from usv_companion.mavlink.mission_files import rejection_line
from usv_companion.mavlink.mission_items import MissionItem
from usv_companion.mavlink.mission_protocol import MissionServer
from usv_companion.mavlink.outputs import OutputBackend
from usv_companion.metrics import MetricsAccumulator
from usv_companion.pipeline import ControlPipeline, TickOutput
from usv_companion.service.autopilot_link import AutopilotLink, Note
from usv_companion.service.events import EventLog, RejectionReport
from usv_companion.service.mirror import MissionMirror
from usv_companion.service.mission_book import (
    AUTOPILOT,
    BookEvent,
    MissionBook,
    MissionChanged,
    MissionGone,
)
from usv_companion.service.resume import RestartGuard
from usv_companion.service.retune import Retuning
from usv_companion.service.session import Blocker, BlockKind, Event, Phase, SessionState
from usv_companion.service.state_input import StateInput, StateSample
from usv_companion.service.tracker import Status, Tracker
from usv_companion.service.tunables import TunableState
from usv_companion.trajectory.from_mission import MissionRejected, MissionTrajectory

Message = mavlink.MAVLink_message
WARN = mavlink.MAV_SEVERITY_WARNING
INFO = mavlink.MAV_SEVERITY_INFO
EVENTS_KEPT = 1000
STATE_KINDS = ("ODOMETRY", "LOCAL_POSITION_NED", "ATTITUDE")
FEEDBACK_KINDS = ("RC_CHANNELS", "SERVO_OUTPUT_RAW")

T = TypeVar("T")


class Via(Generic[T]):
    """A read-only view of a collaborator's attribute: `Via("book", "items")`."""

    def __init__(self, owner: str, name: str) -> None:
        self.owner, self.name = owner, name

    def __get__(self, obj: Any, objtype: Any = None) -> T:
        if obj is None:
            return self  # type: ignore[return-value]  # the descriptor itself, on the class
        return getattr(getattr(obj, self.owner), self.name)


class CompanionCore:
    """All of the service's logic; the asyncio shell only moves bytes and calls it."""

    def __init__(self, cfg: CompanionConfig, now: float) -> None:
        s = cfg.settings
        self.cfg = cfg
        self.s = s
        self.autopilot = (s.sysid, s.autopilot_compid)
        self.ap = AutopilotLink(cfg)  # the autopilot's status and its profile's rules
        self.state = SessionState()
        self.tracker = Tracker(cfg, now)
        self.restart = RestartGuard(s.state_dir, s.mission)  # a restart does not start over
        self.book = MissionBook(s, self.ap, self._where, lambda: self.s, self.restart.keep)
        # State
        self.sample: StateSample | None = None
        self.sample_wall: float | None = None
        self._new_sample = False
        self.held = False  # the outputs carry our command (thrust or neutral) until released
        self.reason = "starting"
        self.completed_count = 0
        self.tick_errors = 0  # ticks that raised (the shell reports them: tick_failed)
        self.link_rejected = 0  # malformed or unsigned frames (the shell's count)
        self.last_now = now  # the latest time given to handle/tick/periodic
        # engage/disengage/mission/parameter events: logged whole, kept (bounded: runs
        # for months), sent as STATUSTEXT chunks
        self.event_log = EventLog(EVENTS_KEPT)
        self.events = self.event_log.recent
        self.rejection_report = RejectionReport()
        # Parameters (issue 5), and the bumpless blend across a change
        self.retune = Retuning(cfg, lambda text: self.event_log.record(INFO, text),
                               self._apply_tuning, note=self._note)
        self.tunables, self.params = self.retune.tunables, self.retune.params
        self.retune.restore()

    def _apply_tuning(self, tun: TunableState, blend: bool) -> None:
        """Install the tuned configuration; a running session blends old -> new thrust."""
        self.s = tun.settings
        self.tracker.retune(tun.control, blend and self.state.engaged)

    # ------------------------------------------------------------------ read-only views
    engaged = property(lambda self: self.state.engaged, doc="the controller drives now")
    session = property(lambda self: self.state.in_session, doc="an engagement is under way")
    completed = property(lambda self: self.state.phase is Phase.COMPLETE)
    failsafe = property(lambda self: self.state.about(Phase.FAILSAFE))
    effect_fault = property(lambda self: self.state.about(Phase.NO_EFFECT),
                            doc="why commands had no effect (until the operator re-engages)")
    commanding = property(lambda self: self.held)

    mission: Via[tuple[MissionItem, ...]] = Via("book", "items")
    mission_source: Via[str] = Via("book", "source")
    server: Via[MissionServer] = Via("book", "server")
    mirror: Via[MissionMirror] = Via("book", "mirror")
    trajectory: Via[MissionTrajectory | None] = Via("tracker", "trajectory")
    pipeline: Via[ControlPipeline] = Via("tracker", "pipeline")
    metrics: Via[MetricsAccumulator | None] = Via("tracker", "metrics")
    last_out: Via[TickOutput | None] = Via("tracker", "last_out")
    last_position_error: Via[float] = Via("tracker", "last_position_error")
    t_traj: Via[float] = Via("tracker", "t_traj")
    profile: Via[AutopilotProfile | None] = Via("ap", "profile")
    backend: Via[OutputBackend | None] = Via("ap", "backend")
    state_in: Via[StateInput] = Via("ap", "state_in")

    # ------------------------------------------------------------------ the shell's reports
    def tick_failed(self) -> list[Message]:
        """A tick raised (the shell caught it): count it; neutral thrust to send."""
        self.tick_errors += 1
        return self.backend.neutral() if self.backend is not None else []

    def count_link_rejections(self, n: int) -> None:
        """Malformed or unsigned frames the shell's decoders refused so far."""
        self.link_rejected = n

    def take_new_sample(self) -> bool:
        """True once per new accepted state sample (odometry timing ticks on it)."""
        new, self._new_sample = self._new_sample, False
        return new

    def take_record(self) -> tuple[float, ...] | None:
        """The TICK_FIELDS row of the latest engaged tick, once."""
        return self.tracker.take_record()

    def mission_download_pending(self) -> bool:
        """Our download of the autopilot's mission (or an upload probe, a download's
        first question) is waiting for its replies."""
        return self.mirror.busy or self.mirror.probing

    # ------------------------------------------------------------------ helpers
    def _profile(self) -> AutopilotProfile:
        assert self.ap.profile is not None
        return self.ap.profile

    def _note(self, severity: int, text: str) -> list[Message]:
        return self.event_log.note(severity, text)

    def _notes(self, notes: list[Note]) -> list[Message]:
        return [m for sev, text in notes for m in self._note(sev, text)]

    def _journal(self, text: str) -> None:
        """A line for the service's log only (the STATUSTEXT that goes with it is shorter)."""
        self.event_log.record(WARN, text)

    def _autopilot_time(self) -> float:
        """The autopilot's clock as the latest state sample gave it [s] (effect check)."""
        return self.sample.t if self.sample is not None else 0.0

    def _where(self) -> tuple[float, float] | None:
        """The boat's (x, y) from the latest state sample, if any."""
        return None if self.sample is None else (self.sample.state.x, self.sample.state.y)

    def _from_autopilot(self, msg: Message) -> bool:
        return (msg.get_srcSystem(), msg.get_srcComponent()) == self.autopilot

    def _addressed_to_us(self, msg: Message) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.s.sysid) and tc in (0, self.s.compid)

    # ------------------------------------------------------------------ missions
    def _answer(self, events: list[BookEvent]) -> list[Message]:
        """What the mission book says, in order: notes, a new mission, no mission."""
        out: list[Message] = []
        for ev in events:
            if isinstance(ev, MissionChanged):
                out += self._note(INFO, ev.text)
                out += self._rejoin() if self.state.in_session else []
                if not self.state.in_session:
                    self.state.fire(Event.NEW_MISSION)
            elif isinstance(ev, MissionGone):
                if self.state.in_session:
                    out += self._end_session(ev.why)
            else:
                out += self._note(*ev)
        return out

    def _rejoin(self) -> list[Message]:
        """The mission changed under a running session: on along the new path from where
        the boat is, without a gap in control (`Tracker.join`); unusable: the session ends."""
        assert self.sample is not None
        try:
            t, off = self.tracker.join(
                lambda a: self.book.build(self.mission, a, self.mission_source),
                self.book.key(), self.sample, self.s.mission.far_threshold_m,
                self.s.mission.join_ramp_s)
        except MissionRejected:
            return self._end_session("new mission")
        self.state.fire(Event.JOIN)
        self._write_progress(active=True)
        d = self.tracker.trajectory.duration if self.tracker.trajectory is not None else t
        return self._note(INFO, f"new path joined at {t:.0f} s of {d:.0f} s, {off:.1f} m off")

    def _mirror_events(self) -> list[Message]:
        return self._answer(self.book.mirror_events())

    def _server_events(self) -> list[Message]:
        return self._answer(self.book.server_events())

    # ------------------------------------------------------------------ input
    def handle(self, msg: Message, now: float) -> list[Message]:
        self.last_now = now
        kind = msg.get_type()
        out: list[Message] = []
        if self._from_autopilot(msg):
            if kind == "HEARTBEAT":
                return self._on_heartbeat(msg, now)
            if kind in STATE_KINDS:
                sample = self.state_in.handle(msg)
                if sample is not None:
                    first = self.sample is None
                    self.sample, self.sample_wall, self._new_sample = sample, now, True
                    if first:
                        self.mirror.retry()
                        out += self._mirror_events()
                return out
            if kind in FEEDBACK_KINDS:
                return self._notes(self.ap.feedback(msg, now, self._autopilot_time()))
            if kind == "COMMAND_ACK":
                return self._notes(self.ap.ack(msg))
            if kind == "GPS_GLOBAL_ORIGIN":
                self.ap.gps_origin(msg)
                if self.ap.origin is not None and not self.mirror.origin_known:
                    self.mirror.origin_arrived()
                    out += self._mirror_events()
                return out
            if kind == "MISSION_CURRENT":
                return self.mirror.on_mission_current(msg, now)
            if kind.startswith("MISSION_") and self._addressed_to_us(msg):
                out += self.mirror.handle(msg, now)
                out += self._mirror_events()
            return out
        if not self._addressed_to_us(msg):
            return out
        if kind.startswith("MISSION_"):
            replies = self.server.handle(msg, now)
            out += self._server_events()  # a rejection's reason goes out before its ACK
            return out + replies
        if kind.startswith("PARAM_"):
            return out + self.params.handle(msg)
        if kind == "COMMAND_LONG" and msg.target_component == self.s.compid:
            return out + self._on_command(msg, now)
        return out

    def _in_engage(self) -> bool:
        return self.ap.armed and self.ap.in_engage_mode()

    def _on_heartbeat(self, msg: Message, now: float) -> list[Message]:
        first = self.ap.last_heartbeat is None
        prev_mode = self.ap.custom_mode
        out = self._notes(self.ap.heartbeat(msg, now))
        p = self._profile()
        in_engage = self._in_engage()
        if first:
            out += self.mirror.autopilot_found(now)
            out += self._mirror_events()
            if self.restart.first_heartbeat(in_engage, now):
                self.state.fire(Event.WAIT)
                out += self._wait_note("restarted mid-mission")
        elif prev_mode != self.ap.custom_mode:
            out += self.mirror.mode_changed(p.is_mission_mode(self.ap.custom_mode), now)
        self.restart.heartbeat(in_engage)
        # the operator changed mode or disarmed: may engage again
        if not in_engage and self.state.phase in (Phase.NO_EFFECT, Phase.WAITING):
            self.state.fire(Event.OPERATOR_LEFT)
        return out

    def _on_command(self, msg: Message, now: float) -> list[Message]:
        cmd = msg.command
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        out: list[Message] = []
        if cmd == mavlink.MAV_CMD_MISSION_START:
            result = mavlink.MAV_RESULT_ACCEPTED
            out += self.mirror.mission_start(now)
        else:
            result = mavlink.MAV_RESULT_UNSUPPORTED
        out.append(mavlink.MAVLink_command_ack_message(cmd, result, 0, 0, src[0], src[1]))
        return out

    # ------------------------------------------------------------------ control
    def _blocker(self, now: float) -> Blocker | None:
        """Why the controller must not drive now; None if it may."""
        if self.ap.last_heartbeat is None:
            return Blocker("no autopilot")
        if not self.ap.alive(now, self.s.heartbeat_timeout_s):
            return Blocker("heartbeat lost", BlockKind.DATA_LOST)
        if not self.ap.armed:
            return Blocker("disarmed")
        p = self._profile()
        if not self.ap.in_engage_mode():
            return Blocker("not in " + p.engage_mode)
        if self.state.phase is Phase.NO_EFFECT:
            return Blocker("no effect: re-engage to retry")
        why = p.blocker()
        if why is not None:
            return Blocker(why)
        if self.state.phase is Phase.WAITING:
            return Blocker(f"waiting for the operator to re-enter {p.engage_mode}")
        if not self.mission:
            return Blocker(self.mirror.why_no_mission(), BlockKind.NO_MISSION)
        if self.state.phase is Phase.COMPLETE:
            return Blocker("mission complete")
        if self.sample is None or self.sample_wall is None:
            return Blocker("no state")
        if now - self.sample_wall > self.s.odometry_timeout_s:
            return Blocker("state stale", BlockKind.DATA_LOST)
        return None

    def tick(self, now: float) -> list[Message]:
        """One control tick: engagement logic, then guidance + controller + output."""
        self.last_now = now
        return self._timed(now) + self._tick(now)

    def _tick(self, now: float) -> list[Message]:
        if self.restart.resume is not None and self.profile is not None \
                and self.mirror.first_download_due:
            self.book.restore(self.restart.kept_mission())  # resume on it at once
        block = self._blocker(now)
        if block is not None:
            # armed in the engage mode and nothing to fly: tell the operator why, once
            tell = block.kind is BlockKind.NO_MISSION and block.why != self.reason
            self.reason = block.why
            if block.kind is BlockKind.DATA_LOST and self.state.in_session:
                return self._enter_failsafe(block.why)
            if self.state.in_session or self.held:
                return self._end_session(block.why)
            return self._note(WARN, block.why) if tell else []
        out: list[Message] = []
        if self.state.phase is Phase.IDLE:
            # a session to resume may be on the autopilot's mission: have it first
            resuming = self.restart.resume is not None
            first_look = resuming and self.mirror.first_download_due
            if first_look or (self.mission_source == AUTOPILOT and not resuming
                              and self.mirror.needs_verification(now)):
                self.reason = "checking the autopilot's mission"
                return self.mirror.verify(now)
            out += self._engage()
            if not self.state.engaged:
                return out
        elif self.state.phase is Phase.FAILSAFE:  # data is back: the controller from s = 0
            assert self.sample is not None
            self.state.fire(Event.RECOVER)
            self.tracker.restart(self.sample.t, self._profile().effect)  # judged afresh
            out += self._note(INFO, "failsafe cleared, tracking resumed")
        self.reason = "tracking"
        return out + self._control(now)

    def _engage(self) -> list[Message]:
        assert self.sample is not None
        st = self.sample.state
        resume = self.restart.take(self.book.key())
        if self.restart.waiting:  # the guard's answer: another mission than the interrupted
            self.state.fire(Event.WAIT)
            return self._wait_note("restarted, mission changed")
        start = resume.start if resume is not None else (st.x, st.y)
        try:
            traj = self.book.build(self.mission, start, self.mission_source)
        except MissionRejected as exc:
            self.book.drop()
            return self._note(mavlink.MAV_SEVERITY_ERROR,
                              f"mission unusable: {rejection_line(exc)}")
        t_start = 0.0
        if resume is not None:
            t_start, off = self.restart.locate(resume, traj, (st.x, st.y))
            if off > self.s.mission.far_threshold_m:
                self.restart.wait()
                self.state.fire(Event.WAIT)
                return self._wait_note(f"restarted {off:.0f} m off path")
        self.retune.adopt_default_controller(self._profile().default_controller(),
                                             self._profile().label)
        self.state.fire(Event.ENGAGE)
        self.tracker.start(traj, self.book.key(), start, self.sample, t_start,
                           resume is not None, self._profile().effect,
                           self.s.mission.join_ramp_s)
        self._write_progress(active=True)
        if resume is not None:
            return self._note(INFO, f"resumed at {t_start:.0f} s of {traj.duration:.0f} s path")
        return self._note(INFO, f"engaged: {traj.duration:.0f} s path")

    def _write_progress(self, active: bool) -> None:
        """Persist where the session is on its path (resume.py)."""
        tr = self.tracker
        self.restart.save(tr.key, tr.start_xy, tr.t_traj, active, self.last_now)

    def _wait_note(self, why: str) -> list[Message]:
        """The restart guard waits for the operator to re-enter the engage mode: say so."""
        mode = self.profile.engage_mode if self.profile is not None else self.s.engage_mode
        return self._note(WARN, f"{why}; re-enter {mode}")

    def _control(self, now: float) -> list[Message]:
        sample = self.sample
        assert sample is not None
        step = self.tracker.step(sample, self.s)
        if step is None:
            return []  # no new sample since the last tick: hold the command
        if step.done:
            return self._complete()
        assert step.o is not None
        out = self._thrust((step.o.T_port, step.o.T_stbd))
        verdict = self._profile().effect.verdict(sample.t)
        if verdict is not None:
            return out + self._no_effect(*verdict)
        for seq in self.tracker.advance(step, sample):
            out += self.book.reached(seq)
        return out

    def _thrust(self, thrust: tuple[float, float] | None) -> list[Message]:
        """Command thrust (None: neutral) and tell the effect check what was sent."""
        b = self.backend
        assert b is not None
        out = b.neutral() if thrust is None else b.command(*thrust)
        self.held = True
        self._profile().effect.commanded(self._autopilot_time(), *b.last_pwm)
        return out

    def _no_effect(self, kind: str, sides: tuple[str, ...], heard: bool) -> list[Message]:
        """Commands without effect: stop commanding (no fighting), say why, wait."""
        p = self._profile()
        cause = p.no_effect_cause(kind, sides, heard)
        out = self._note(mavlink.MAV_SEVERITY_ERROR, f"no effect: {cause}")
        wait = self.s.effect_check.timeout_s
        self._journal(
            f"{' and '.join(sides)} thruster commands had no effect for {wait:g} s: "
            f"{p.no_effect_detail(kind, sides, heard)}; released, leave {p.engage_mode} or "
            "disarm to retry"
        )
        return out + self._end_session("no effect", Event.NO_EFFECT, cause)

    def _complete(self) -> list[Message]:
        out = self._thrust(None)
        self._profile().effect.stop()
        for seq in self.tracker.finish():
            out += self.book.reached(seq)
        self.completed_count += 1
        self._write_progress(active=False)
        out += self._note(INFO, "mission complete")
        self.state.fire(Event.COMPLETE)
        self.reason = "mission complete"
        return out

    def _end_session(self, why: str, event: Event = Event.END,
                     detail: str | None = None) -> list[Message]:
        """Release the outputs, stop the effect check; a session ends with a note."""
        out: list[Message] = []
        if self.held and self.backend is not None:
            out += self.backend.release()
            self.held = False
        if self.profile is not None:
            self.profile.effect.stop()
        if self.state.in_session:
            out += self._note(mavlink.MAV_SEVERITY_NOTICE, f"disengaged: {why}")
            self._write_progress(active=False)
        self.state.fire(event, detail)
        self.tracker.trajectory = None
        return out

    def _enter_failsafe(self, why: str) -> list[Message]:
        self._profile().effect.stop()  # no verdict on a link that is not talking
        out = self._thrust(None)
        if self.failsafe != why:
            out += self._note(WARN, f"failsafe: {why}, neutral thrust")
        self.state.fire(Event.FAIL, why)
        return out

    # ------------------------------------------------------------------ housekeeping
    def periodic(self, now: float) -> list[Message]:
        self.last_now = now
        out = self._timed(now)
        out += self.tracker.telemetry(now, self.s.telemetry_rate_hz, self.state.engaged)
        out += self._rejection_report(now)
        out += self.ap.requests(now, self._fresh(now))
        out += self.server.poll(now)
        out += self._server_events()
        watching = self.state.in_session and self.mission_source == AUTOPILOT
        out += self.mirror.poll(now, watching=watching)
        out += self._mirror_events()
        if self.state.in_session and self.restart.due(self.t_traj):
            self._write_progress(active=True)
        # In odometry timing nothing ticks while the state is stale: failsafe from here.
        if self.s.timing == "odometry" and self.state.in_session:
            if self._blocker(now) is not None:
                out += self._tick(now)
        if self.state.phase is Phase.COMPLETE and not self._in_engage():
            self.state.fire(Event.OPERATOR_LEFT)  # a new engagement may run the mission again
        return out

    def rejections(self) -> dict[str, int]:
        """Every kind of refused input, counted since start (STATUSTEXT summary, logs)."""
        out = {"frames": self.link_rejected, "params": self.params.refused}
        out.update({f"state_{k}": v for k, v in self.state_in.rejected.items()})
        return out

    def _rejection_report(self, now: float) -> list[Message]:
        text = self.rejection_report.due(now, self.rejections())
        return self._note(WARN, text) if text is not None else []

    def _timed(self, now: float) -> list[Message]:
        t_ap = self.sample.t if self.sample is not None else None
        return self.ap.timed(now, t_ap, lambda: self.state.in_session or self._ready(now))

    def _fresh(self, now: float) -> bool:
        return self.sample_wall is not None and now - self.sample_wall < self.s.odometry_timeout_s

    def _ready(self, now: float) -> bool:
        """Everything but arming and the mode is in place: the operator may hand over."""
        p = self.profile
        alive = self.ap.alive(now, self.s.heartbeat_timeout_s)
        return (self._fresh(now) and alive and bool(self.mission)
                and self.state.phase not in (Phase.COMPLETE, Phase.NO_EFFECT)
                and p is not None and p.blocker() is None)

    def shutdown(self) -> list[Message]:
        """Neutral thrust, then release: what to send before the process exits."""
        if self.backend is None:
            return []
        out = self.backend.neutral()
        if self.held or self.state.in_session:
            out += self.backend.release()
        self.held = False
        self.state.fire(Event.SHUTDOWN)
        return out

    def status(self) -> Status:
        why = self.failsafe
        reason = self.reason if why is None else f"failsafe: {why}"
        return self.tracker.status(self.state.engaged, reason, self.sample)
