"""Against the real ArduPilot Rover firmware (SITL build, $USV_ARDUROVER; `.ci/run` sets it):
the JSON physics bridge on the firmware, the shipped missions uploaded to it, the 5.2 demo
flown on it with the errors on the true position. Skipped, with the reason, without a
binary; the message a user gets then is tested here without one.

Every firmware runs at a speed-up on its own claimed SITL instance (`firmware_support`):
its clock is the physics' (the firmware waits for every physics frame), so a loaded
machine slows it down but changes nothing it computes; the bounds are wall-clock ceilings.
"""

from __future__ import annotations

import asyncio
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from firmware_support import VEHICLE, firmware_rig, run_session

from usv_companion.config.loader import config_dir
from usv_companion.service.firmware import ENV_BINARY, FirmwareLauncher

SPEEDUP = 4.0
DEMO_WALL_LIMIT_S = 900.0  # 206 s of path plus boot at SPEEDUP; a ceiling against a hang
# only: a saturated machine (load 6 on 2 cores) ran the firmware at ~0.4x, over 600 s
UPLOAD_WALL_LIMIT_S = 120.0
MISSIONS = ("missions/paper-5.2.waypoints", "missions/paper-5.2.plan")


def companion_cmd() -> list[str]:
    return [sys.executable, "-m", "usv_companion.cli"]


def test_missing_binary_says_how_to_build_one(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k != ENV_BINARY}
    for extra in ([str(tmp_path / "ardurover")], []):
        r = subprocess.run([*companion_cmd(), "--sitl", "--firmware", *extra], env=env,
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1, r.stderr
        assert "./waf configure --board sitl && ./waf rover" in lines[0]
        assert r.stdout == ""


def test_bridge_holds_the_boat_and_follows_a_firmware_restart(firmware_binary: Path) -> None:
    async def go() -> tuple[dict, tuple[float, float], tuple[float, float], str]:
        async with firmware_rig(firmware_binary, speedup=SPEEDUP,
                                disturbances="paper-5.2") as rig:
            origin = await rig.wait_origin()
            truth = rig.truth()
            # a restart: a new firmware on the same instance and physics (frame_count 0)
            old = rig.launcher
            await old.stop()
            rig.launcher = FirmwareLauncher(old.opt, old.claim)
            rig.gcs.heartbeats.clear()
            await rig.launcher.start()
            await rig.wait_heartbeat()
            home = rig.home
        return truth, origin, home, rig.physics_output

    truth, origin, home, physics_out = asyncio.run(go())
    t, frames = truth["t"], truth["frame"]
    assert len(t) > 1000
    assert (frames[1:] - frames[:-1] == 1).all(), "every frame answered, none lost"
    assert (t[1:] > t[:-1]).all(), "the firmware's clock always moves on"
    # disarmed at trim: the boat held at the origin of the physics despite paper-5.2
    assert abs(truth["north"]).max() == 0.0 and abs(truth["east"]).max() == 0.0
    # the firmware's estimator put its origin where the physics' (0, 0) is: home
    from usv_companion.trajectory.geodesy import geodetic_to_ned

    n, e = geodetic_to_ned(origin[0], origin[1], home)
    assert abs(n) < 1.0 and abs(e) < 1.0
    assert "1 restarts" in physics_out, physics_out


def test_shipped_missions_upload_to_the_firmware(firmware_binary: Path) -> None:
    async def go() -> list[tuple[int, str, str]]:
        out = []
        async with firmware_rig(firmware_binary, speedup=SPEEDUP) as rig:
            await rig.wait_origin()
            for name in MISSIONS:
                p = await asyncio.create_subprocess_exec(
                    *companion_cmd(), "upload", str(config_dir() / name), "--link",
                    rig.companion_url, "--timeout", "60",
                    stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
                so, se = await asyncio.wait_for(p.communicate(), UPLOAD_WALL_LIMIT_S)
                out.append((p.returncode, so.decode(), se.decode()))
        return out

    for (rc, so, se), name in zip(asyncio.run(go()), MISSIONS):
        assert rc == 0, f"{name}: {se}"
        assert "refuses local-frame mission items" in so, so
        assert "uploaded" in so and f"{VEHICLE[0]}/{VEHICLE[1]}" in so


async def _download(gcs, timeout: float) -> list:
    """The firmware's mission, downloaded over the ground-station link."""
    import time

    from usv_companion.mavlink.mission_protocol import MissionClient

    client = MissionClient(gcs.sysid, gcs.compid, *VEHICLE)
    gcs.send(client.start_download(time.monotonic()))
    end = time.monotonic() + timeout
    while not client.done and time.monotonic() < end:
        await asyncio.sleep(0.02)
        while not gcs.inbox.empty():
            m = gcs.inbox.get_nowait()
            if (m.get_srcSystem(), m.get_srcComponent()) == VEHICLE:
                gcs.send(client.handle(m, time.monotonic()))
        gcs.send(client.poll(time.monotonic()))
    assert client.done and client.result == 0, client.error
    return list(client.items)


def test_uploaded_global_items_reach_the_firmware_exactly(firmware_binary: Path) -> None:
    """ArduPilot asks each item with the legacy MISSION_REQUEST; answered with the float
    MISSION_ITEM, its longitudes came back quantised by float32 (-1030999808 for every
    item of the demo: up to 0.5 m off the file's path). Every waypoint must arrive to
    the degE7 (item 0 is the firmware's home)."""
    from usv_companion.service.operator import read_mission_file
    from usv_companion.trajectory.from_mission import to_global_items

    async def go() -> tuple[list, list]:
        async with firmware_rig(firmware_binary, speedup=SPEEDUP) as rig:
            origin = await rig.wait_origin()
            sent = to_global_items(read_mission_file(config_dir() / MISSIONS[0]), origin)
            result, text = await rig.gcs.upload(sent, VEHICLE, UPLOAD_WALL_LIMIT_S)
            assert result == 0, text
            return sent, await _download(rig.gcs, UPLOAD_WALL_LIMIT_S)

    sent, got = asyncio.run(go())
    assert len(got) == len(sent)
    diffs = [(a.seq, a.x - b.x, a.y - b.y) for a, b in zip(sent[1:], got[1:], strict=True)
             if (a.x, a.y) != (b.x, b.y)]
    assert not diffs, diffs[:5]


@pytest.fixture(scope="module")
def demo(firmware_binary: Path) -> tuple[dict, str]:
    """`usv-companion --sitl --firmware BIN --speedup 4 --json`: the summary and stderr."""
    r = run_session(
        [*companion_cmd(), "--sitl", "--firmware", str(firmware_binary), "--speedup",
         str(SPEEDUP), "--json", "--quiet"], DEMO_WALL_LIMIT_S)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout), r.stderr


def test_demo_on_the_firmware_flies_and_is_measured_on_the_truth(demo) -> None:
    s, err = demo
    assert s["completed"] and s["autopilot"] == "ardupilot" and s["timing"] == "odometry"
    assert s["position_error_measured_on"].startswith("true position")
    assert s["true_position_samples"] > 4000  # 40 Hz over 170 s of the path
    assert s["tick_errors"] == 0 and s["state_rejected"] == 0
    # the true and the estimated errors: two meters of the same run, apart by the
    # estimate's own error (a few cm here)
    assert abs(s["rms_position_error_after_30s"]
               - s["estimated_rms_position_error_after_30s"]) < 0.05, s
    assert "refuses local-frame mission items" in err
    assert "failsafe" not in err  # on the autopilot's clock a busy machine trips none


def test_demo_on_the_firmware_within_the_paper_bound(demo) -> None:
    """The issue's bound: rms_position_error_after_30s <= 0.10 m on the TRUE position (the
    default aitsmc-gentle; before its along-track integral 0.157 m: the boat ran 0.14 m
    ahead of its reference on the EKF's low speed, docs/benchmarks.md)."""
    s, _ = demo
    assert s["rms_position_error_after_30s"] <= 0.10, s


@pytest.mark.parametrize("flag", ["--lockstep"])
def test_firmware_refuses_lockstep(flag: str, tmp_path: Path) -> None:
    exe = tmp_path / "ardurover"
    exe.write_text("#!/bin/sh\nexit 1\n")
    exe.chmod(0o755)
    r = subprocess.run([*companion_cmd(), "--sitl", "--firmware", str(exe), flag],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--speedup" in r.stderr
