"""The asyncio shell around `CompanionCore`: bytes in and out, clocks, nothing else.

Realtime timing: ticks on a fixed-rate grid on the monotonic clock, triggered by the
samples. Tick k may happen in the window [deadline_k - WINDOW, deadline_k + GRACE]: a
fresh odometry sample inside it is used at once (odometry-to-command latency = compute
time), and if none arrives the tick happens at the window's end with the last sample
(the core's staleness failsafe then commands neutral). A slow phase-locked loop pulls
the grid so that samples land `LEAD` before the deadline, in the middle of the window,
so the tick period follows the autopilot's stream without ever running faster than
the control rate: at most one tick per window, whatever a flood of samples does, and
a sample between windows waits for the next one to open. The loop never blocks or
spins waiting for a deadline. Odometry timing: one tick per accepted sample, timed by
the samples' own timestamps (lockstep SITL, speed-up).
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from pathlib import Path

from usv_companion.config.companion import CompanionConfig
from usv_companion.mavlink.codec import Decoder, Encoder, MAVLink_message
from usv_companion.mavlink.link import Address, Link, parse_link_url
from usv_companion.mavlink.signing_keys import signing_from_settings
from usv_companion.service.core import CompanionCore
from usv_companion.service.logs import TickCsv, TlogWriter
from usv_companion.service.sdnotify import Notifier

log = logging.getLogger("usv_companion")

HOUSEKEEPING_HZ = 20.0
PLL_GAIN = 0.05  # fraction of the phase error corrected per sample
PLL_MAX_SLEW_S = 0.0002  # at most this much phase correction per sample
# Tick window, as fractions of the control period: opens WINDOW before the deadline,
# closes GRACE after it; samples are steered to land LEAD before the deadline.
WINDOW_FRACTION = 0.5
GRACE_FRACTION = 0.2
LEAD_FRACTION = 0.25
SHUTDOWN_FLUSH_S = 0.05


class CompanionService:
    """Run `CompanionCore` on a MAVLink link until `stop` is set."""

    def __init__(
        self,
        cfg: CompanionConfig,
        on_status: Callable[[CompanionCore], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.cfg = cfg
        s = cfg.settings
        self.clock = clock
        self.link = Link(parse_link_url(s.link))
        sg = s.signing
        self.signing = signing_from_settings(sg.key_file, sg.link_id, sg.accept_unsigned)
        self.encoder = Encoder(s.sysid, s.compid, self.signing)
        self.decoders: dict[Address, Decoder] = {}
        self.core = CompanionCore(cfg, clock())
        self.on_status = on_status
        self.period = 1.0 / s.control_rate_hz
        self.deadline = 0.0
        self._timer: asyncio.TimerHandle | None = None
        self.tick_times: list[float] = []  # wall time of each realtime tick (bench/tests)
        self.record_ticks = False
        self.arrival_times: list[float] = []  # odometry arrivals (realtime, when recording)
        self.latencies: list[float] = []  # sample arrival -> command sent, odometry timing
        self.window_s = WINDOW_FRACTION * self.period
        self.grace_s = GRACE_FRACTION * self.period
        self.lead_s = LEAD_FRACTION * self.period
        self._arrival = 0.0
        self._fresh = False
        self.sent_messages = 0
        self.notifier = Notifier()
        self._next_watchdog = 0.0
        self.tlog: TlogWriter | None = None
        self.csv: TickCsv | None = None
        self.faults: list[tuple[str, float, float]] = []  # (kind, at, seconds): testing aid
        self.stopping = False

    def _open_logs(self) -> None:
        lg = self.cfg.settings.logs
        if not lg.dir:
            return
        folder = Path(lg.dir)
        s = self.cfg.settings
        if lg.tlog:
            self.tlog = TlogWriter(folder / "usv-companion.tlog", lg.max_bytes, lg.backups,
                                   s.sysid, s.compid)
        if lg.csv:
            self.csv = TickCsv(folder / "ticks.csv", lg.max_bytes, lg.backups)

    def _close_logs(self) -> None:
        for f in (self.tlog, self.csv):
            if f is not None:
                f.close()

    def _watchdog(self, now: float) -> None:
        """WATCHDOG=1 at half the configured interval, from the control loop only."""
        w = self.notifier.watchdog_s
        if w is not None and now >= self._next_watchdog:
            self._next_watchdog = now + 0.5 * w
            self.notifier.watchdog()

    # ------------------------------------------------------------------ output
    def send(self, msgs: list[MAVLink_message]) -> None:
        for m in msgs:
            try:
                data = self.encoder.encode(m)
            except Exception:  # noqa: BLE001 - a message we built wrong must not stop the loop
                log.exception("cannot encode %s", m.get_type())
                continue
            self.link.send(data)
            self.sent_messages += 1
            if self.tlog is not None:
                self.tlog.frame(data)

    # ------------------------------------------------------------------ input
    def _on_datagram(self, data: bytes, addr: Address) -> None:
        if self.stopping:
            return
        dec = self.decoders.get(addr)
        if dec is None:
            dec = self.decoders[addr] = Decoder(signing=self.signing)
        now = self.clock()
        for msg in dec.decode(data):
            if self.tlog is not None:
                self.tlog.frame(bytes(msg.get_msgbuf()))
            try:
                self.send(self.core.handle(msg, now))
            except Exception:  # noqa: BLE001 - hostile input must not kill the service
                log.exception("error handling %s", msg.get_type())
            if self.core.take_new_sample():
                self._on_sample(now)

    def _on_sample(self, now: float) -> None:
        if self.cfg.settings.timing == "odometry":
            self._safe_tick(now)
            if self.record_ticks:
                self.latencies.append(self.clock() - now)
            return
        if self.record_ticks:
            self.arrival_times.append(now)
        if not self._fresh:  # the first sample since the last tick steers the grid
            # Pull the tick grid so that arrivals land `lead_s` before a deadline.
            P = self.period
            err = (now + self.lead_s) - self.deadline
            err = (err + 0.5 * P) % P - 0.5 * P
            self.deadline += max(-PLL_MAX_SLEW_S, min(PLL_MAX_SLEW_S, PLL_GAIN * err))
        self._arrival, self._fresh = now, True
        if now >= self.deadline - self.window_s:  # the window is open: use it now
            self._tick_now()

    # ------------------------------------------------------------------ ticks
    def _safe_tick(self, now: float) -> None:
        fault = self._due_fault(now)
        try:
            if fault == "raise":
                raise RuntimeError("fault injection: exception inside a control tick")
            out = self.core.tick(now)
        except Exception:  # noqa: BLE001 - a bug in one tick gives neutral thrust, not a crash
            self.core.tick_errors += 1
            log.exception("control tick failed; commanding neutral thrust")
            out = self.core.backend.neutral()
        self.send(out)
        self._watchdog(self.clock())
        row = self.core.take_record()
        if row is not None:
            if self.tlog is not None:
                self.tlog.tick(row)
            if self.csv is not None:
                self.csv.tick(row)

    def _due_fault(self, now: float) -> str | None:
        for f in self.faults:
            kind, at, seconds = f
            if now >= at:
                self.faults.remove(f)
                if kind == "stall":
                    log.warning("fault injection: stalling the control loop for %.1f s", seconds)
                    time.sleep(seconds)  # deliberately blocks the event loop
                return kind
        return None

    def _cancel_timer(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None

    def _window_opens(self) -> None:
        """Timer at deadline - WINDOW: a sample held since the last window is used now."""
        self._cancel_timer()
        if self.stopping:
            return
        if self._fresh:
            self._tick_now()
            return
        loop = asyncio.get_running_loop()
        self._timer = loop.call_at(self.deadline + self.grace_s, self._window_closes)

    def _window_closes(self) -> None:
        """Timer at deadline + GRACE: no sample came, tick with what the core has."""
        self._cancel_timer()
        if not self.stopping:
            self._tick_now()

    def _tick_now(self) -> None:
        self._cancel_timer()
        now = self.clock()
        if self.record_ticks:
            self.tick_times.append(now)
        self._safe_tick(now)
        if self._fresh:
            if self.record_ticks:
                self.latencies.append(self.clock() - self._arrival)
            self._fresh = False
        self.deadline += self.period
        if self.deadline + self.grace_s < now:  # we fell behind (loop stalled): no burst
            self.deadline = now + self.period
        self._schedule()

    def _schedule(self) -> None:
        loop = asyncio.get_running_loop()
        # call_at uses the loop clock (time.monotonic), the same as self.clock by default
        self._timer = loop.call_at(self.deadline - self.window_s, self._window_opens)

    # ------------------------------------------------------------------ main
    async def run(self, stop: asyncio.Event) -> int:
        self._open_logs()
        await self.link.open(self._on_datagram)
        log.info("link %s open", self.link.url)
        self.notifier.ready()
        self.send(self.core.periodic(self.clock()))
        if self.cfg.settings.timing == "realtime":
            self.deadline = self.clock() + self.period
            self._schedule()
        housekeeping = asyncio.create_task(self._housekeeping(stop))
        try:
            await stop.wait()
        finally:
            self.stopping = True  # no more ticks: nothing may follow the neutral command
            housekeeping.cancel()
            if self._timer is not None:
                self._timer.cancel()
            self.notifier.stopping()
            self.send(self.core.shutdown())
            await asyncio.sleep(SHUTDOWN_FLUSH_S)
            self.link.close()
            self._close_logs()
            self.notifier.close()
        return 0

    async def _housekeeping(self, stop: asyncio.Event) -> None:
        period = 1.0 / HOUSEKEEPING_HZ
        status_period = self.cfg.settings.status_period_s
        next_status = self.clock() + status_period
        while not stop.is_set():
            await asyncio.sleep(period)
            now = self.clock()
            self.core.link_rejected = sum(d.stats.rejected for d in self.decoders.values())
            try:
                self.send(self.core.periodic(now))
            except Exception:  # noqa: BLE001
                log.exception("housekeeping failed")
            if self.cfg.settings.timing == "odometry":
                self._watchdog(now)  # no timer ticks in this timing; the loop still runs
            for f in (self.tlog, self.csv):
                if f is not None:
                    f.flush()
            if self.on_status is not None and now >= next_status:
                next_status = now + status_period
                self.on_status(self.core)
