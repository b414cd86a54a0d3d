"""The state estimate a real autopilot streams (field fidelity): rate, error, latency.

The autopilot samples its estimate on the control grid at `rate_hz` (ticks k where a
new sampling period starts: floor(k dt f) > floor((k - 1) dt f)); with `loop_rate_hz`
L > 0 a sample leaves only on a tick of the autopilot's main loop (j = floor(k dt L)
increments) and on the loop ticks where the stream's period starts
(floor(j f / L) increments): ArduPilot at 40 Hz on its 50 Hz loop sends 4 samples
of 5 loop ticks, 20-20-20-40 ms apart. Channel c of a sample taken at tick k is the
true value `lag_s` (whole ticks) before it (`onset_lag_s` on the ticks of the run's first
`onset_s`: the estimator's start-up, measured on ArduPilot's EKF3), plus a constant
`bias`, plus the channel's error, and the companion receives the sample `latency_s`
later (whole ticks). The error of each channel (x, y, psi, u, v, r) is a first-order
Gauss-Markov sequence over the samples,
    e_0 = sigma w_0,   e_j = a e_(j-1) + sigma sqrt(1 - a^2) w_j,   a = exp(-T_s / T_c),
stationary with standard deviation sigma (T_c = 0: white, a = 0), w_j standard normal,
T_s = 1 / rate_hz.
Each vehicle's seed spawns one PCG64 stream for these draws (SeedSequence child
`SENSING_STREAM`, after the disturbance signals' five), so sensing never changes the
disturbance realisation. The error update is written on `xp`; the draws, the sampling
schedule and the lag's history (the same for every vehicle) stay outside any traced
kernel.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from sim_bridge.disturbances import NOISE_SIGNALS
from sim_bridge.fidelity import ChannelNoise, Sensing
from usv_companion.core.xp import FLOAT, Namespace
from usv_companion.pipeline import BoatState

CHANNELS = BoatState._fields  # x, y, psi, u, v, r
SENSING_STREAM = len(NOISE_SIGNALS)  # SeedSequence spawn key of the sensing stream
DRAW_CHUNK = 64  # samples drawn per refill (the values do not depend on it); small enough
# that a batch's chunk stays in the CPU cache while it is transposed
_TICK_EPS = 1e-9  # k dt f computed in floating point: keep exact multiples on their tick


def _starts_period(k: int, step: float) -> bool:
    """floor(k step) > floor((k - 1) step) (k = 0 always starts one)."""
    return k == 0 or (math.floor(k * step + _TICK_EPS) > math.floor((k - 1) * step + _TICK_EPS))


def takes_sample(k: int, rate_hz: float, dt: float, loop_rate_hz: float = 0.0) -> bool:
    """Tick k starts a new sampling period at `rate_hz` (tick 0 always does); with a main
    loop of `loop_rate_hz` > 0, only on its ticks (module docstring)."""
    if loop_rate_hz <= 0.0:
        return _starts_period(k, dt * rate_hz)
    if not _starts_period(k, dt * loop_rate_hz):
        return False
    j = math.floor(k * dt * loop_rate_hz + _TICK_EPS)
    return _starts_period(j, rate_hz / loop_rate_hz)


def sample_ticks(rate_hz: float, dt: float, n_ticks: int,
                 loop_rate_hz: float = 0.0) -> list[bool]:
    """`takes_sample` for ticks 0 .. n_ticks - 1."""
    return [takes_sample(k, rate_hz, dt, loop_rate_hz) for k in range(n_ticks)]


class SensorDraws:
    """Standard normal draws, 6 per sample per vehicle, from each vehicle's own stream."""

    def __init__(self, seeds: int | Sequence[int], batch: bool) -> None:
        seed_list = [int(s) for s in np.atleast_1d(np.asarray(seeds, dtype=np.int64))]
        self.batch = batch
        self._gens = [
            np.random.Generator(
                np.random.PCG64(np.random.SeedSequence(s, spawn_key=(SENSING_STREAM,)))
            )
            for s in seed_list
        ]
        self._raw = np.empty((len(seed_list), DRAW_CHUNK, len(CHANNELS)))  # per vehicle
        self._buf = np.empty((DRAW_CHUNK, len(CHANNELS), len(seed_list)))  # a sample: (6, N)
        self._pos = DRAW_CHUNK

    def next(self) -> Any:
        """The 6 draws of the next sample: a (6, N) block for a batch, 6 floats for one run."""
        if self._pos >= DRAW_CHUNK:
            for v, g in enumerate(self._gens):
                g.standard_normal(out=self._raw[v])
            self._buf[...] = self._raw.transpose(1, 2, 0)
            self._pos = 0
        block = self._buf[self._pos]  # (6, N), valid until the next call
        self._pos += 1
        return block if self.batch else tuple(float(x) for x in block[:, 0])


class GaussMarkov:
    """The channels' error sequences over samples T_s apart (module docstring).

    `a`, `b`, `sigma` per channel: tuples for one run, (6, 1) columns for a batch, so
    `step` is one expression on the whole (6, N) block.
    """

    def __init__(self, noises: Sequence[ChannelNoise], period_s: float, batch: bool) -> None:
        a = [math.exp(-period_s / n.correlation_s) if n.correlation_s > 0.0 else 0.0
             for n in noises]
        b = [n.sigma * math.sqrt(1.0 - ai * ai) for n, ai in zip(noises, a)]
        sigma = [n.sigma for n in noises]
        self.batch = batch
        if batch:
            self.a, self.b, self.sigma = (np.asarray(c, dtype=float)[:, None]
                                          for c in (a, b, sigma))
        else:
            self.a, self.b, self.sigma = tuple(a), tuple(b), tuple(sigma)

    def first(self, w: Any) -> Any:
        if self.batch:
            return self.sigma * w
        return tuple([s * wi for s, wi in zip(self.sigma, w)])

    def step(self, e: Any, w: Any) -> Any:
        if self.batch:
            return self.a * e + self.b * w
        return tuple([a * ei + b * wi for a, b, ei, wi in zip(self.a, self.b, e, w)])


class StateEstimate:
    """Samples, errors and delays the true state; `step(k, z)` once per control tick.

    After `step` returns True (a sample was delivered this tick), `state` is the
    measured `BoatState` (for a batch also `block`, the same as one (6, N) array) and
    `sample_k` the tick it was taken at; between deliveries they keep their values
    (the companion holds its command).
    """

    def __init__(self, params: Sensing, seeds: int | Sequence[int], batch: bool, dt: float,
                 xp: Namespace) -> None:
        self.params = params
        self.xp = xp
        self.dt = dt
        self.enabled = params.enabled
        self.delay_ticks = int(round(params.latency_s / dt)) if self.enabled else 0
        rate = params.rate_hz if self.enabled else 1.0 / dt
        self.rate_hz = rate
        self.loop_rate_hz = params.loop_rate_hz if self.enabled else 0.0
        sway = params.velocity if params.sway is None else params.sway
        noises = (params.position, params.position, params.heading, params.velocity, sway,
                  params.yaw_rate)
        self.errors = GaussMarkov(noises, 1.0 / rate, batch)
        self.batch = batch
        self.noisy = self.enabled and any(n.sigma > 0.0 for n in noises)
        self.draws = SensorDraws(seeds, batch) if self.noisy else None
        on = self.enabled
        self.lag_ticks = tuple(int(round(n.lag_s / dt)) if on else 0 for n in noises)
        self.onset_lag_ticks = tuple(int(round(n.start_lag_s / dt)) if on else 0
                                     for n in noises)
        self.onset_ticks = int(round(params.onset_s / dt)) if on else 0
        bias = [n.bias if on else 0.0 for n in noises]
        self.bias: Any = (np.asarray(bias, dtype=float)[:, None] if batch else tuple(bias))
        self.biased = any(b != 0.0 for b in bias)
        self._history: deque[Any] = deque(
            maxlen=max(*self.lag_ticks, *self.onset_lag_ticks) + 1)
        self.error: Any = None
        self._queue: deque[tuple[int, BoatState, Any]] = deque()
        self.state: BoatState | None = None
        self.block: np.ndarray | None = None  # a batch's measured state as one (6, N) block
        self.sample_k = -1
        self.delivered = 0

    def _lags(self, k: int) -> tuple[int, ...]:
        """Each channel's lag in ticks at tick k (the start-up's until `onset_s`)."""
        return self.onset_lag_ticks if k < self.onset_ticks else self.lag_ticks

    def _lagged(self, lags: tuple[int, ...]) -> Any:
        """The true channels, each `lags` ticks before now: (6, N) for a batch, else a
        tuple (the oldest state kept stands in before the history is that long)."""
        h = self._history
        rows = [h[max(len(h) - 1 - lag, 0)][i] for i, lag in enumerate(lags)]
        return np.stack(rows) if self.batch else tuple(rows)

    def _measure(self, k: int, z: Any) -> tuple[BoatState, Any]:
        """The measured state at tick k, and for a batch the same as one (6, N) block
        (else None)."""
        n = len(CHANNELS)
        lags = self._lags(k)
        lagged = any(lags)
        if self.draws is None and not (lagged or self.biased):
            if self.batch:  # rows of the plant's (13, N) state, which changes in place
                block = z[:n].copy() if self.delay_ticks else z[:n]
                return BoatState(*block), block
            return BoatState(*[z[i] for i in range(n)]), None
        zt = self._lagged(lags) if lagged else (z[:n] if self.batch else tuple(z[:n]))
        if self.draws is not None:
            w = self.draws.next()
            self.error = (self.errors.first(w) if self.error is None
                          else self.errors.step(self.error, w))
        err = self.error
        if self.batch:
            block = zt + self.bias + (0.0 if err is None else err)
            return BoatState(*block), block
        if err is None:
            err = (0.0,) * n
        return BoatState(*[zt[i] + b + e for i, (b, e) in enumerate(zip(self.bias, err))]), None

    def step(self, k: int, z: Sequence[Any]) -> bool:
        """Tick k with true plant state z: sample if due, deliver if one is due."""
        if self._history.maxlen > 1:  # type: ignore[operator]
            self._history.append(z[: len(CHANNELS)].copy() if self.batch
                                 else tuple(z[: len(CHANNELS)]))
        if takes_sample(k, self.rate_hz, self.dt, self.loop_rate_hz):
            self._queue.append((k, *self._measure(k, z)))
        if self._queue and self._queue[0][0] + self.delay_ticks <= k:
            self.sample_k, self.state, self.block = self._queue.popleft()
            self.delivered += 1
            return True
        return False


class EstimateStream:
    """The state a simulated autopilot streams (`usv-sim serve --fidelity`): one vehicle.

    `update(z)` after each physics step (the constructor takes the initial state); `z`
    is then the 13-component state whose pose and velocities are the estimate (the rest
    is the plant's), for the telemetry builders in place of the plant's `z`. The estimate
    has the preset's errors and latency but is updated every physics step: how often it
    is sent is the simulated autopilot's stream rate (its personality), not `rate_hz`.
    The start-up lag (`onset_s`) runs from the simulator's start, not from an engagement.
    """

    def __init__(self, params: Sensing, seed: int, dt: float, z0: Sequence[float]) -> None:
        self.estimate = StateEstimate(replace(params, rate_hz=1.0 / dt, loop_rate_hz=0.0),
                                      seed, False, dt, FLOAT)
        self.z: tuple[float, ...] = tuple(z0)
        self.k = 0
        self.update(tuple(z0))

    def update(self, z: Sequence[float]) -> None:
        """The next physics step's true state (the first call: the initial state)."""
        if self.estimate.step(self.k, z):
            self.z = (*self.estimate.state, *z[len(CHANNELS):])  # type: ignore[misc]
        else:
            self.z = (*self.z[: len(CHANNELS)], *z[len(CHANNELS):])
        self.k += 1
