"""Realtime tick timing of the service over real UDP: samples trigger ticks, at most one
per control period, and the grid keeps ticking when samples stop."""

from __future__ import annotations

import asyncio
import math
import socket
import statistics
import time
from dataclasses import replace

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from usv_companion.config.companion import load_companion
from usv_companion.mavlink.codec import Encoder
from usv_companion.service.runner import GRACE_FRACTION, WINDOW_FRACTION, CompanionService

PERIOD = 0.01
NAN21 = [math.nan] * 21


def _odometry(t: float) -> mavlink.MAVLink_message:
    return mavlink.MAVLink_odometry_message(
        int(t * 1e6), mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD,
        0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, NAN21, NAN21)


def _heartbeat() -> mavlink.MAVLink_message:
    return mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
        mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0, mavlink.MAV_STATE_ACTIVE, 3)


async def _run(pattern: str, seconds: float) -> CompanionService:
    cfg = load_companion()
    cfg = replace(cfg, settings=replace(cfg.settings, link="udpin:127.0.0.1:0",
                                        timing="realtime"))
    svc = CompanionService(cfg)
    stop = asyncio.Event()
    task = asyncio.create_task(svc.run(stop))
    while svc.link.local_address is None:
        await asyncio.sleep(0.005)
    port = svc.link.local_address[1]
    enc = Encoder(1, 1)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setblocking(False)
    dest = ("127.0.0.1", port)
    sock.sendto(enc.encode(_heartbeat()), dest)
    await asyncio.sleep(0.3)  # let the phase lock settle on the first samples
    svc.record_ticks = True
    t0 = time.monotonic()
    k = 0
    while (now := time.monotonic()) - t0 < seconds:
        if pattern == "steady":
            k += 1
            sock.sendto(enc.encode(_odometry(k * PERIOD)), dest)
            await asyncio.sleep(max(0.0, t0 + k * PERIOD - time.monotonic()))
        elif pattern == "flood":  # ten samples per period, in bursts
            for _ in range(10):
                k += 1
                sock.sendto(enc.encode(_odometry(k * PERIOD / 10)), dest)
            await asyncio.sleep(PERIOD)
        else:  # silent
            await asyncio.sleep(0.05)
        if now - t0 > 0.1 and pattern != "silent" and k % 50 == 0:
            sock.sendto(enc.encode(_heartbeat()), dest)
    elapsed = time.monotonic() - t0
    svc.record_ticks = False
    svc.elapsed = elapsed  # type: ignore[attr-defined]
    stop.set()
    await task
    sock.close()
    return svc


def _rate(svc: CompanionService) -> float:
    return len(svc.tick_times) / svc.elapsed  # type: ignore[attr-defined]


def test_samples_trigger_ticks_at_the_control_rate():
    svc = asyncio.run(_run("steady", 2.0))
    assert _rate(svc) == pytest.approx(100.0, rel=0.1)
    # each tick used a fresh sample as it arrived (not at a later grid point)
    assert len(svc.latencies) >= 0.9 * len(svc.tick_times)
    assert statistics.median(svc.latencies) < 0.002
    periods = [b - a for a, b in zip(svc.tick_times, svc.tick_times[1:])]
    assert statistics.median(periods) == pytest.approx(PERIOD, abs=0.001)


def test_a_flood_of_samples_does_not_speed_the_loop_up():
    svc = asyncio.run(_run("flood", 2.0))
    assert len(svc.arrival_times) > 5 * len(svc.tick_times)  # the flood reached the service
    assert _rate(svc) == pytest.approx(100.0, rel=0.15)
    periods = [b - a for a, b in zip(svc.tick_times, svc.tick_times[1:])]
    # never two ticks in one window: they are at least P - WINDOW - GRACE apart
    assert min(periods) > (1.0 - WINDOW_FRACTION - GRACE_FRACTION) * PERIOD - 0.0005


def test_ticks_continue_without_samples():
    svc = asyncio.run(_run("silent", 1.0))
    assert _rate(svc) == pytest.approx(100.0, rel=0.15)
    assert not svc.latencies
