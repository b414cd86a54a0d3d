"""The companion against the simulator's ardupilot and px4 personalities (issue 11, must
show): the real `usv-sim serve --autopilot NAME` process over UDP on loopback, loaded
with the shipped parameter files, at each autopilot's real state rates."""

from __future__ import annotations

import asyncio
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import pytest
from companion_harness import demo_items
from pymavlink.dialects.v20 import ardupilotmega as mavlink
from sitl_support import STALL_BOUND_S, VEHICLE, Sitl, overlapping, straight_mission

from usv_companion.config.loader import config_dir
from usv_companion.service.operator import upload_items

PARAMS = {"ardupilot": config_dir() / "autopilots" / "ardupilot-rover.parm",
          "px4": config_dir() / "autopilots" / "px4-boat.params"}
RMS_AFTER_30S_M = 0.1  # issue 11: rms_position_error_after_30s <= 0.1 m on each autopilot
STATE_HZ = {"ardupilot": 40.0, "px4": 30.0}  # what each autopilot really streams
FORCE_ARM = 21196  # ArduPilot: arm without the pre-arm checks
SWITCH = 7  # config/companion.yaml ardupilot.override_switch_channel (RC7_OPTION 46)


def sitl_json(*args: str) -> dict:
    p = subprocess.run([sys.executable, "-m", "usv_companion.cli", "--sitl", "--json",
                        "--quiet", *args], capture_output=True, text=True, timeout=400)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_sitl_lockstep_flies_the_demo_on_each_autopilot(autopilot):
    s = sitl_json("--lockstep", "--autopilot", autopilot)
    assert s["autopilot"] == autopilot and s["completed"] is True
    assert s["output"] == ("rc_override" if autopilot == "ardupilot" else "actuator")
    rms = s["rms_position_error_after_30s"]
    print(f"{autopilot}: rms {rms:.4f} m, saturation {s['saturation_fraction']:.3f}")
    assert rms <= RMS_AFTER_30S_M, s
    assert s["tick_errors"] == 0
    # at that autopilot's real state rate (ArduPilot 40 Hz, PX4 30 Hz), not 100 Hz
    assert abs(s["state_rate_hz"] - STATE_HZ[autopilot]) <= 0.1 * STATE_HZ[autopilot], s


async def _engage(s: Sitl, items, force: bool = False) -> None:
    """As a ground station does: upload (with the home slot), arm, the engage mode."""
    await s.until(lambda: s.core.profile is not None, 10.0, "autopilot")
    p = s.core.profile
    result, text = await upload_items(s.op, p.mission_for_upload(items), VEHICLE, type(p),
                                      30.0, lambda line: None)  # ArduPilot: global items
    assert result == 0, text
    await s.until(lambda: s.core.mission_source == "autopilot", 30.0, "mission mirrored")
    arm = (1.0, float(FORCE_ARM)) if force else (1.0,)
    assert await s.op.command(VEHICLE, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, *arm) == 0
    end = time.monotonic() + 10.0
    while await s.op.command(VEHICLE, mavlink.MAV_CMD_DO_SET_MODE,
                             *p.set_mode_params(p.engage_mode)) != 0:
        assert time.monotonic() < end, "engage mode refused"
        await asyncio.sleep(0.5)  # PX4: OFFBOARD only after a second of setpoints


def _sim_args(autopilot: str, params: Path, *extra: str) -> list[str]:
    # ArduPilot reads the RC Override Enable switch once at boot; SITL's radio has it low
    switch = ["--rc", f"{SWITCH}=1900"] if autopilot == "ardupilot" else []
    return ["--autopilot", autopilot, "--params", str(params), "--realtime",
            "--disturbances", "calm", "--start-paused", *switch, *extra]


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_realtime_state_at_the_autopilots_rate_and_tracking(autopilot):
    async def go():
        async with Sitl(_sim_args(autopilot, PARAMS[autopilot]), timing="realtime") as s:
            await _engage(s, straight_mission(length_m=20.0, speed=0.5))
            await s.until(lambda: s.core.engaged, 10.0, "engaged")
            n0, t0 = len(s.samples), s.core.sample.t  # counted on the autopilot's clock:
            await asyncio.sleep(8.0)  # a loaded machine slows both, not their ratio
            rate = (len(s.samples) - n0) / (s.core.sample.t - t0)
            assert 0.8 * STATE_HZ[autopilot] <= rate <= 1.1 * STATE_HZ[autopilot], rate
            assert s.core.engaged and s.core.effect_fault is None
            assert s.core.last_position_error < 0.3
            kinds = {m.get_type() for _, m in s.thrust_commands()}
            assert kinds == {"RC_CHANNELS_OVERRIDE" if autopilot == "ardupilot"
                             else "COMMAND_LONG"}
    asyncio.run(go())


STATE_PERIOD_S = 0.025  # ArduPilot's LOCAL_POSITION_NED at 40 Hz: the verdict's clock ticks


def test_servo3_function_0_is_detected_within_half_a_second(tmp_path: Path):
    """One wrong parameter: the starboard output has no function (its ESC gets no pulse)."""
    params = tmp_path / "servo3-off.parm"
    params.write_text(PARAMS["ardupilot"].read_text().replace("SERVO3_FUNCTION 74",
                                                              "SERVO3_FUNCTION 0"))

    async def go():
        async with Sitl(_sim_args("ardupilot", params), timing="realtime") as s:
            await _engage(s, demo_items(), force=True)  # pre-arm refuses half a skid steer
            effect = s.core.profile.effect
            verdict_at: list[float] = []  # the autopilot's time of the verdict
            verdict = effect.verdict

            def recording_verdict(now: float):
                v = verdict(now)
                if v is not None and not verdict_at:
                    verdict_at.append(now)
                return v

            effect.verdict = recording_verdict  # type: ignore[method-assign]
            await s.until(lambda: s.core.engaged, 10.0, "engaged")
            t_start = effect.t_start  # the check's start, on the autopilot's clock
            await s.until(lambda: s.core.effect_fault is not None, 10.0, "no-effect verdict")
            timeout = s.core.s.effect_check.timeout_s
            took = verdict_at[0] - t_start  # as the core judges it: the autopilot's clock
            print(f"no effect detected {took * 1e3:.0f} ms after engaging")
            # after 0.5 s, within one state period (or what a stall of this process, which
            # delays the reports the verdict needs, adds: lag monitor)
            stalled = sum(b - a for a, b in overlapping(s.stalls, 0.0, math.inf))
            assert timeout < took <= timeout + STATE_PERIOD_S + min(stalled, STALL_BOUND_S), (
                took, s.stalls)
            # without SERVO3's ThrottleRight there is no skid steering: neither output follows
            assert "SERVO3" in s.core.effect_fault and "74" in s.core.effect_fault
            await s.until(lambda: any("no effect" in t for t in s.op.statustexts), 2.0,
                          "the STATUSTEXT at the ground station")
            texts = [t for t in s.op.statustexts if "no effect" in t]
            assert "SERVO3" in texts[0] and "74" in texts[0], texts
            assert any("SERVO3_FUNCTION = 74" in e for e in s.core.events)
            t_verdict = time.monotonic()
            await asyncio.sleep(2.0)
            after = s.thrust_commands(since=t_verdict + 0.05)
            assert not after, after  # released, no fighting
            assert not s.core.session
    asyncio.run(go())


def test_operator_takes_over_with_the_rc_override_switch():
    async def go():
        args = _sim_args("ardupilot", PARAMS["ardupilot"], "--rc", f"{SWITCH}=1900",
                         "--control-stdin")
        async with Sitl(args, timing="realtime") as s:
            await _engage(s, straight_mission(length_m=30.0, speed=0.5))
            await s.until(lambda: s.core.engaged, 10.0, "engaged")
            await asyncio.sleep(2.0)
            t_flip = time.monotonic()
            s.sim.control(f"rc {SWITCH}=1000")  # the operator's switch, low
            took = await s.until(lambda: not s.core.session, 3.0, "disengaged")
            print(f"disengaged {took * 1e3:.0f} ms after the switch")
            assert any("operator has control" in e for e in s.core.events)
            await s.until(lambda: any("RC override switch" in t for t in s.op.statustexts),
                          2.0, "the STATUSTEXT at the ground station")
            await asyncio.sleep(1.5)
            late = [m for t, m in s.thrust_commands(since=t_flip + took + 0.05)]
            assert not late, late  # released once, then silent
            s.sim.control(f"rc {SWITCH}=1900")  # handed back
            await s.until(lambda: s.core.engaged, 3.0, "re-engaged")
    asyncio.run(go())


def test_px4_mode_switch_disengages_with_neutral():
    async def go():
        async with Sitl(_sim_args("px4", PARAMS["px4"]), timing="realtime") as s:
            await _engage(s, straight_mission(length_m=30.0, speed=0.5))
            await s.until(lambda: s.core.engaged, 10.0, "engaged")
            await asyncio.sleep(2.0)
            p = s.core.profile
            assert await s.op.command(VEHICLE, mavlink.MAV_CMD_DO_SET_MODE,
                                      *p.set_mode_params("POSCTL")) == 0
            await s.until(lambda: not s.core.session, 3.0, "disengaged")
            assert any(e.startswith("disengaged: not in OFFBOARD") for e in s.core.events)
            last = [m for _, m in s.thrust_commands()][-1]
            assert (last.param1, last.param2) == (0.0, 0.0)  # neutral: PX4 holds it
    asyncio.run(go())
