"""Simulation fidelity presets (`config/fidelity.yaml`): thrusters and sensing.

`ideal` (everything off) is the paper's setting; `field` presets add the thruster
dynamics of `sim_bridge.actuators` and the state-estimate sampling, error and latency of
`sim_bridge.sensing`. Loaded into typed dataclasses and validated once, like the
disturbance presets (`base:` links merge a preset onto another).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from sim_bridge.disturbances import resolve_preset
from usv_companion.config.loader import (
    ConfigError,
    config_dir,
    from_mapping,
    load_yaml,
    require_nonnegative,
    require_positive,
)

DEFAULT_FIDELITY = "ideal"
MAX_LATENCY_S = 1.0  # a longer delay is no longer a state estimate but a stale one


@dataclass(frozen=True)
class ThrusterDynamics:
    """Per-thruster ESC and motor: PWM rounding, dead band, spin-up lag, slew limit."""

    enabled: bool
    quantise_pwm: bool = True
    esc_deadband_us: float = 0.0
    time_constant_s: float = 0.0
    slew_rate_N_per_s: float = 0.0  # 0: no limit

    def validate(self) -> None:
        for k in ("esc_deadband_us", "time_constant_s", "slew_rate_N_per_s"):
            require_nonnegative(k, getattr(self, k))


@dataclass(frozen=True)
class ChannelNoise:
    """Error of one estimate channel: a constant `bias` plus first-order Gauss-Markov
    noise of stationary std `sigma`, on the true value `lag_s` before the sample's
    instant (the estimator's own delay: a gyro filter, a delayed GNSS fix)."""

    sigma: float = 0.0
    correlation_s: float = 0.0  # 0: white (independent per sample)
    bias: float = 0.0
    lag_s: float = 0.0
    onset_lag_s: float | None = None  # the lag over the Sensing's onset_s (None: lag_s)

    @property
    def start_lag_s(self) -> float:
        """The lag over the estimator's start-up (`Sensing.onset_s`)."""
        return self.lag_s if self.onset_lag_s is None else self.onset_lag_s

    def validate(self) -> None:
        require_nonnegative("sigma", self.sigma)
        require_nonnegative("correlation_s", self.correlation_s)
        for key in ("lag_s", "onset_lag_s"):
            value = getattr(self, key)
            if value is None:
                continue
            require_nonnegative(key, value)
            if value > MAX_LATENCY_S:
                raise ConfigError(key, f"must be <= {MAX_LATENCY_S} s, got {value}")
        if not math.isfinite(self.bias):
            raise ConfigError("bias", f"must be finite, got {self.bias}")


@dataclass(frozen=True)
class Sensing:
    """The state estimate the autopilot streams: rate, latency, per-channel errors."""

    enabled: bool
    rate_hz: float = 100.0
    latency_s: float = 0.0
    loop_rate_hz: float = 0.0  # the autopilot's main loop: samples leave on its ticks; 0: any tick
    onset_s: float = 0.0  # from the start of the run: each channel lags onset_lag_s, not lag_s
    position: ChannelNoise = ChannelNoise()
    heading: ChannelNoise = ChannelNoise()
    velocity: ChannelNoise = ChannelNoise()  # body u, and v unless `sway` is given
    sway: ChannelNoise | None = None  # body v when its error differs from u's
    yaw_rate: ChannelNoise = ChannelNoise()

    def validate(self) -> None:
        require_positive("rate_hz", self.rate_hz)
        require_nonnegative("latency_s", self.latency_s)
        require_nonnegative("loop_rate_hz", self.loop_rate_hz)
        require_nonnegative("onset_s", self.onset_s)
        if 0.0 < self.loop_rate_hz < self.rate_hz:
            raise ConfigError("loop_rate_hz", f"must be >= rate_hz ({self.rate_hz:g}) or 0, "
                                              f"got {self.loop_rate_hz:g}")
        if self.latency_s > MAX_LATENCY_S:
            raise ConfigError("latency_s", f"must be <= {MAX_LATENCY_S} s, got {self.latency_s}")


@dataclass(frozen=True)
class FidelityParams:
    """One preset of `config/fidelity.yaml`."""

    thrusters: ThrusterDynamics
    sensing: Sensing

    @property
    def ideal(self) -> bool:
        return not (self.thrusters.enabled or self.sensing.enabled)


def _path(path: str | Path | None) -> Path:
    return Path(path) if path is not None else config_dir() / "fidelity.yaml"


def fidelity_names(path: str | Path | None = None) -> list[str]:
    presets = load_yaml(_path(path)).get("presets", {})
    return sorted(presets) if isinstance(presets, dict) else []


def load_fidelity(name: str = DEFAULT_FIDELITY, path: str | Path | None = None) -> FidelityParams:
    """Resolve preset `name` (following `base:` links) and validate it."""
    p = _path(path)
    raw = resolve_preset(load_yaml(p).get("presets"), name, str(p))
    try:
        return from_mapping(FidelityParams, raw, f"presets.{name}")
    except ConfigError as exc:
        raise exc.in_source(str(p)) from None


IDEAL = FidelityParams(ThrusterDynamics(False), Sensing(False))
