"""A restart mid-mission (crash, watchdog, kill -9) does not send the boat back to the start:
the companion resumes from where the boat is on the path (the progress persisted in the
state folder), or, with `after_restart: wait` or without saved progress, waits for the
operator to enter the engage mode again.

The first test kills the real companion process with SIGKILL mid-mission against the real
simulator process (lockstep, so it is short); the others drive the core over the harness."""

from __future__ import annotations

import asyncio
import json
import math
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest
import yaml
from companion_harness import Harness, demo_items
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_support import VEHICLE, straight_mission
from test_mirror import ARDUPILOT, engage_mode_params
from test_mirror_ardupilot import HIGH, SWITCH, ArduPilotStore, arm_manual

from sim_bridge.vehicle.harness import SimProcess
from usv_companion.autopilots import make_profile
from usv_companion.autopilots.ardupilot import MODES as ROVER_MODES
from usv_companion.config.companion import load_companion
from usv_companion.config.loader import config_dir
from usv_companion.mavlink.codec import Decoder
from usv_companion.mavlink.link import LinkUrl
from usv_companion.mavlink.mission_items import MissionItem
from usv_companion.service.core import CompanionCore
from usv_companion.service.operator import Operator, upload_items
from usv_companion.service.resume import join_path, nearest_point
from usv_companion.trajectory.from_mission import MissionTrajectory, mission_to_trajectory

GUIDED, MANUAL = ROVER_MODES["GUIDED"], ROVER_MODES["MANUAL"]
LOCAL_NED_FRAME = mavlink.MAV_FRAME_LOCAL_NED
COMPANION = (1, 191)
KILL_AT_S = 45.0  # path time at which the companion is killed (as in the report)
WATCH_S = 15.0  # simulated seconds watched after the restart


class TrackingDecoder(Decoder):
    """Records the simulator's LOCAL_POSITION_NED: (sim time s, north, east)."""

    def __init__(self) -> None:
        super().__init__()
        self.track: list[tuple[float, float, float]] = []

    def decode(self, data: bytes) -> list:
        msgs = super().decode(data)
        self.track += [(m.time_boot_ms / 1000.0, m.x, m.y) for m in msgs
                       if m.get_type() == "LOCAL_POSITION_NED" and m.get_srcComponent() == 1]
        return msgs


def companion_config(tmp: Path) -> Path:
    """The shipped companion.yaml with odometry timing (lockstep), files made absolute."""
    data = yaml.safe_load((config_dir() / "companion.yaml").read_text())
    c = data["companion"]
    c["timing"] = "odometry"
    c["files"] = {k: str(config_dir() / v) for k, v in c["files"].items()}
    p = tmp / "companion.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def test_kill_9_mid_mission_resumes_where_the_boat_is(tmp_path):
    cfg = companion_config(tmp_path)
    state = tmp_path / "state"
    sim = SimProcess(ARDUPILOT + ["--gcs", "none", "--lockstep"]).start()

    def companion() -> subprocess.Popen:
        return subprocess.Popen(
            [sys.executable, "-m", "usv_companion.cli", "--quiet", "--config", str(cfg),
             "--link", f"udpout:127.0.0.1:{sim.port}", "--state-dir", str(state)],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)

    procs = [companion()]

    async def wait_for(cond, timeout: float, what: str) -> None:
        end = time.monotonic() + timeout
        while not cond():
            if time.monotonic() > end:
                raise AssertionError(f"timed out waiting for {what}: {op.statustexts[-6:]}")
            await asyncio.sleep(0.02)

    async def go() -> None:
        global op
        op = Operator(LinkUrl("udpout", "127.0.0.1", sim.port))
        dec = TrackingDecoder()
        op.decoders[("127.0.0.1", sim.port)] = dec
        await op.open()
        try:
            await op.wait_heartbeat(VEHICLE, 10.0)
            cfg = load_companion()  # as a ground station uploads to ArduPilot: home in slot
            # 0, latitude/longitude (it refuses local frames)
            profile = make_profile("ardupilot", cfg.settings, cfg.thrusters)
            items = profile.mission_for_upload(demo_items())
            result = await upload_items(op, items, VEHICLE, type(profile), 30.0, lambda s: None)
            assert result[0] == 0, result
            await op.wait_heartbeat(COMPANION, 20.0)
            await wait_for(lambda: any("mission from autopilot" in t for t in op.statustexts),
                           30.0, "mission mirrored")
            mode = await engage_mode_params(op)
            assert await op.arm(VEHICLE, True) == 0
            assert await op.command(VEHICLE, mavlink.MAV_CMD_DO_SET_MODE, *mode) == 0
            await wait_for(lambda: any(t.startswith("engaged") for t in op.statustexts), 30.0,
                           "engagement")
            n_texts = len(op.statustexts)
            await wait_for(lambda: dec.track, 10.0, "position")
            t_engaged, *start = dec.track[-1]  # the path starts here (a lead-in from the boat)
            await wait_for(lambda: dec.track[-1][0] >= t_engaged + KILL_AT_S, 240.0,
                           "45 s into the mission")
            procs[0].send_signal(signal.SIGKILL)
            procs[0].wait(5)
            t_kill, x, y = dec.track[-1]
            d_kill = math.hypot(x - start[0], y - start[1])
            assert d_kill > 10.0  # well away from the start
            procs.append(companion())
            await wait_for(lambda: any(t.startswith(("resumed", "engaged"))
                                       for t in op.statustexts[n_texts:]), 60.0, "re-engagement")
            again = [t for t in op.statustexts[n_texts:] if t.startswith(("resumed", "engaged"))]
            assert again[0].startswith("resumed at"), again
            t_resumed = float(again[0].split()[2])
            assert KILL_AT_S - 5.0 <= t_resumed <= KILL_AT_S + 30.0, again
            t_restart = dec.track[-1][0]
            await wait_for(lambda: dec.track[-1][0] >= t_restart + WATCH_S, 120.0, "watching")
            after = [(t, math.hypot(px - start[0], py - start[1])) for t, px, py in dec.track
                     if t >= t_restart]
            # The path runs away from the start here: the boat never heads back to it.
            assert min(d for _, d in after) > d_kill - 2.0, (d_kill, after[:: 10])
            assert after[-1][1] > d_kill + 3.0, (d_kill, after[-1])
            assert not any(t.startswith("engaged") for t in op.statustexts[n_texts:])
        finally:
            op.close()

    try:
        asyncio.run(go())
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait(5)
        sim.stop()


# ----------------------------------------------------------------------- the core, harness
def engaged(tmp_path: Path, after_restart: str = "resume") -> Harness:
    h = Harness(preset="calm", state_dir=str(tmp_path))
    m = replace(h.cfg.settings.mission, after_restart=after_restart)
    h.cfg = replace(h.cfg, settings=replace(h.cfg.settings, mission=m))
    h.core = CompanionCore(h.cfg, h.now)
    h.run(1.0)
    assert h.upload_to_vehicle(straight_mission(30.0)) == 0
    h.run(3.0)
    h.armed, h.mode = True, GUIDED
    h.run(3.0)
    assert h.core.engaged
    h.run(25.0)  # about 22 s along the 50 s path
    return h


def restart(h: Harness, down_s: float = 2.0) -> None:
    """The process dies (nothing more sent or saved), the autopilot's override timeout sets
    the thrusters neutral and the boat drifts; a new process on the same state folder hears
    nothing for `down_s`, then the links come back."""
    h.inputs.reset()
    h.core = CompanionCore(h.cfg, h.now)
    h.odometry_on, h.heartbeat_on = False, False
    h.run(down_s)
    h.odometry_on, h.heartbeat_on = True, True


def test_restart_resumes_on_the_path_without_a_lead_in(tmp_path):
    h = engaged(tmp_path)
    x_before = h.core.sample.state.x
    restart(h)
    h.run(5.0)
    assert h.core.engaged
    assert any(e.startswith("resumed at") for e in h.core.events)
    assert not h.core.trajectory.lead_in and h.core.t_traj > 20.0
    h.run(5.0)
    assert h.core.sample.state.x > x_before + 2.0  # on along the path, not back to 0


def test_restart_with_after_restart_wait_waits_for_the_operator(tmp_path):
    h = engaged(tmp_path, after_restart="wait")
    restart(h)
    h.run(5.0)
    assert not h.core.engaged and not h.core.commanding
    assert h.core.status().reason == "waiting for the operator to re-enter GUIDED"
    h.mode = MANUAL
    h.run(2.0)
    h.mode = GUIDED
    h.run(3.0)
    assert h.core.engaged and h.core.events[-1].startswith("engaged:")  # a new start


def test_progress_older_than_the_gap_is_not_resumed_but_waits(tmp_path):
    h = engaged(tmp_path)
    progress = tmp_path / "progress.yaml"
    data = yaml.safe_load(progress.read_text())
    data["stamp"] -= h.cfg.settings.mission.resume_max_gap_s + 1.0  # down for too long
    progress.write_text(yaml.safe_dump(data))
    restart(h)
    h.run(5.0)
    assert not h.core.engaged and not h.core.commanding
    assert h.core.status().reason == "waiting for the operator to re-enter GUIDED"
    assert not yaml.safe_load(progress.read_text())["active"]


def test_no_saved_progress_engages_as_a_fresh_start(tmp_path):
    h = engaged(tmp_path)
    (tmp_path / "progress.yaml").unlink()
    restart(h)
    h.run(5.0)
    assert h.core.engaged and h.core.events[-1].startswith("engaged:")


def test_progress_ends_with_the_session(tmp_path):
    h = engaged(tmp_path)
    h.mode = MANUAL  # the operator ends the session
    h.run(1.0)
    data = yaml.safe_load((tmp_path / "progress.yaml").read_text())
    assert data["active"] is False and data["t"] > 20.0


def test_operator_changed_mode_while_down_gives_a_fresh_start(tmp_path):
    h = engaged(tmp_path)
    h.mode = MANUAL  # while the companion is down: its last progress still says active
    restart(h)
    h.run(2.0)
    assert not yaml.safe_load((tmp_path / "progress.yaml").read_text())["active"]
    h.mode = GUIDED
    h.run(3.0)
    assert h.core.engaged and h.core.events[-1].startswith("engaged:")


def test_a_corrupt_progress_file_is_ignored(tmp_path):
    h = engaged(tmp_path)
    (tmp_path / "progress.yaml").write_text("t: [unclosed\n")
    restart(h)
    h.run(5.0)
    assert h.core.engaged and h.core.events[-1].startswith("engaged:")


def test_resume_waits_for_the_autopilot_mission_over_a_stored_companion_one(tmp_path):
    """A mission once uploaded to the companion is stored and loaded at start; the session
    that was interrupted flew the autopilot's (newer) mission: resume that one."""
    h = Harness(preset="calm", state_dir=str(tmp_path))
    h.run(1.0)
    assert h.upload_to_companion(straight_mission(12.0, east=-8.0)) == 0
    assert h.upload_to_vehicle(straight_mission(30.0)) == 0
    h.run(3.0)
    assert h.core.mission_source == "autopilot"
    h.armed, h.mode = True, GUIDED
    h.run(25.0)
    assert h.core.engaged
    restart(h)
    assert h.core.mission_source == "companion"  # what the new process loaded from disk
    serve, quiet_until = h.vehicle_missions.handle, h.now + 1.0

    def slow(msg, now):  # the autopilot is slow to answer the first download (busy link)
        return [] if now < quiet_until else serve(msg, now)

    h.vehicle_missions.handle = slow
    h.run(5.0)
    assert h.core.engaged and h.core.mission_source == "autopilot"
    assert any(e.startswith("resumed at") for e in h.core.events)


LAG_S = 12.0  # path time by which the saved progress is ahead of the boat
OFF_PATH_GAIN_M = 0.5  # issue 16: no more than this further off the path after a restart


def off_path(traj, xy: tuple[float, float]) -> float:
    """Distance from `xy` to the nearest point of the whole path."""
    return float(traj.distances(xy, 0.02)[1].min())


def test_restart_resumes_where_the_boat_is_not_where_its_saved_progress_says(tmp_path):
    """The boat is 12 s of path behind its last saved progress (it lagged its reference,
    or drifted back while the companion was down): the restarted companion takes it on
    from the path point nearest it, and it gets no more than 0.5 m further off the path."""
    h = engaged(tmp_path)
    traj = h.core.trajectory
    progress = tmp_path / "progress.yaml"
    data = yaml.safe_load(progress.read_text())
    data["t"] += LAG_S
    progress.write_text(yaml.safe_dump(data))
    restart(h)
    st = h.core.sample
    off0 = off_path(traj, (h.plant.z[0], h.plant.z[1]))
    t_boat = traj.distances((h.plant.z[0], h.plant.z[1]), 0.02)
    t_boat = float(t_boat[0][t_boat[1].argmin()])
    worst = 0.0
    for _ in range(int(15.0 / 0.01)):
        h.step()
        worst = max(worst, off_path(traj, (h.plant.z[0], h.plant.z[1])))
        if st is None and h.core.engaged:
            st = h.core.sample
            assert abs(h.core.t_traj - t_boat) < 1.0, (h.core.t_traj, t_boat)
    assert any(e.startswith("resumed at") for e in h.core.events)
    assert worst <= off0 + OFF_PATH_GAIN_M, (worst, off0)


def loop_twice() -> MissionTrajectory:
    """A 10 m square flown twice: every point of it is on the path twice, 80 s apart."""
    corners = [(0, 0), (10, 0), (10, 10), (0, 10)] * 2 + [(0, 0)]
    items = [MissionItem(i, LOCAL_NED_FRAME, mavlink.MAV_CMD_NAV_WAYPOINT,
                         x=int(n * 1e4), y=int(e * 1e4)) for i, (n, e) in enumerate(corners)]
    return mission_to_trajectory(items, default_speed=0.5)


def test_nearest_point_takes_the_lap_of_the_hint_on_a_path_that_repeats():
    """Near the corner (10, 0), reached at 20 s and again at 100 s: the lap of the hint."""
    traj = loop_twice()
    corner = traj.seq_times[1], traj.seq_times[5]
    for hint, want in ((corner[0] - 3.0, corner[0]), (corner[1] - 3.0, corner[1])):
        t, d = nearest_point(traj, (10.2, 0.1), hint)
        assert d < 0.3 and abs(t - want) < 1.0, (hint, t, d)
    t, _ = nearest_point(traj, (5.0, 0.0), corner[1])  # far from the hint: the nearest
    assert t < corner[1] - 5.0


def test_a_changed_mission_far_from_the_boat_is_joined_by_a_lead_in():
    moved = [MissionItem(0, LOCAL_NED_FRAME, mavlink.MAV_CMD_NAV_WAYPOINT, x=500_000),
             MissionItem(1, LOCAL_NED_FRAME, mavlink.MAV_CMD_NAV_WAYPOINT, x=900_000)]

    def build(start):
        return mission_to_trajectory(moved, start_xy=start, default_speed=0.5)

    boat = (10.0, 10.0)  # 10 m beside the new path's lead-in from the session's start
    new, start, t, off = join_path(build, (0.0, 0.0), boat, 30.0, 5.0)
    assert start == boat and new.lead_in and t == 0.0 and off < 1e-6
    near, start, t, off = join_path(build, (0.0, 0.0), (52.0, 0.5), 30.0, 5.0)
    assert start == (0.0, 0.0) and off == pytest.approx(0.5, abs=0.05) and t > 0.0


def test_restart_resumes_on_the_kept_mission_before_the_download_confirms_it(tmp_path):
    """The autopilot takes 4 s to give its mission (199 items on ArduPilot): the restarted
    companion resumes at once on the session's mission kept in the state folder; the
    download then finds the same mission (no change, no new path)."""
    h = engaged(tmp_path)
    assert (tmp_path / "session-mission.json").is_file()
    restart(h)
    serve, quiet_until = h.vehicle_missions.handle, h.now + 4.0
    h.vehicle_missions.handle = lambda msg, now: [] if now < quiet_until else serve(msg, now)
    for _ in range(200):
        h.step()
        if h.core.engaged:
            break
    assert h.core.engaged and h.now < quiet_until - 1.0, h.core.status().reason
    assert h.core.mirror.verified_at == -math.inf  # nothing downloaded yet
    assert any(e.startswith("resumed at") for e in h.core.events)
    h.run(6.0)
    assert h.core.mirror.verified_at > quiet_until  # the download came, and changed nothing
    assert h.core.engaged and not any(e.startswith(("new path joined", "disengaged"))
                                      for e in h.core.events)


def test_a_kept_mission_of_another_id_is_not_resumed_on(tmp_path):
    h = engaged(tmp_path)
    kept = tmp_path / "session-mission.json"
    data = json.loads(kept.read_text())
    data["items"][-1]["x"] += 10_000  # not the mission the progress names
    kept.write_text(json.dumps(data))
    restart(h)
    assert h.core.restart.kept_mission() is None
    h.run(5.0)
    assert h.core.engaged and any(e.startswith("resumed at") for e in h.core.events)


# ------------------------------------------------ the transient after a resume (issue 16)
DRIFT_S = 4.0  # the companion away: 3 s as on the firmware test, plus its start-up
WATCH_AFTER_S = 20.0  # simulated seconds watched after the resume, as on the firmware


def drifted_restart(tmp_path: Path, seed: int = 0, down_s: float = DRIFT_S,
                    join_ramp_s: float | None = None) -> tuple[Harness, MissionTrajectory]:
    """ArduPilot's rules (LOCAL_POSITION_NED + ATTITUDE at 40 Hz, aitsmc-gentle), the 5.2
    demo mission in its disturbances (`seed`); the companion dies 45 s into it, the
    thrusters go neutral, the boat drifts `down_s`, a new process on the same state folder
    comes up (`join_ramp_s`: instead of the shipped one; bench/restart_transient.py)."""
    h = Harness(seed=seed, preset="paper-5.2", autopilot="ardupilot", output="auto",
                state_dir=str(tmp_path))
    if join_ramp_s is not None:
        m = replace(h.cfg.settings.mission, join_ramp_s=join_ramp_s)
        h.cfg = replace(h.cfg, settings=replace(h.cfg.settings, mission=m))
        h.core = CompanionCore(h.cfg, h.now)
    h.state_kind, h.state_rate_hz, h.feedback_rate_hz = "local_position", 40.0, 10.0
    h.rc_extra = {SWITCH: HIGH}
    h.vehicle_missions = ArduPilotStore()
    h.run(1.0)
    assert h.upload_to_vehicle(h.core.profile.mission_for_upload(demo_items())) == 0
    h.run(3.0)
    arm_manual(h)
    traj = h.core.trajectory
    h.run(KILL_AT_S)
    restart(h, down_s)
    return h, traj


def test_a_boat_taken_on_after_drifting_gets_no_more_than_half_a_metre_further_off(tmp_path):
    """Seconds without thrust leave the boat slow and weathervaned, pointing more than
    90 deg away from its desired heading. Taken on at the nearest path point, it must not
    run off: at most 0.5 m further off the path than when it resumed (issue 16). On the
    plain clock the reference ran away at the path's speed, eq (46) asked u_max and the
    boat went 1.5 m further off along its wrong heading (docs/design.md "Taking a path on
    part-way")."""
    h, traj = drifted_restart(tmp_path)
    for _ in range(500):
        h.step()
        if h.core.engaged:
            break
    assert any(e.startswith("resumed at") for e in h.core.events), list(h.core.events)[-3:]
    t_resumed, off0 = h.now, off_path(traj, (h.plant.z[0], h.plant.z[1]))
    h.step()  # the first tick's heading error
    assert math.cos(h.core.last_out.e_psi) < 0.0, h.core.last_out  # the case in point
    worst = off0
    while h.now < t_resumed + WATCH_AFTER_S:
        h.run(0.1)
        worst = max(worst, off_path(traj, (h.plant.z[0], h.plant.z[1])))
    assert worst <= off0 + OFF_PATH_GAIN_M, (
        f"{off0:.2f} m off when it resumed, {worst:.2f} m at most in the "
        f"{WATCH_AFTER_S:g} s after")
    assert h.core.engaged and h.core.tracker.clock.sigma == 1.0  # at the path's speed
