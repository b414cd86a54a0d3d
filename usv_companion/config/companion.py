"""The companion service's settings (`config/companion.yaml`), with the files it names."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

from usv_companion.config.control import CONTROLLER_NAMES, ControlConfig, control_from_mapping
from usv_companion.config.link_url import parse_link_url
from usv_companion.config.loader import (
    ConfigError,
    config_dir,
    load_section,
    load_yaml,
    require_nonnegative,
    require_positive,
)
from usv_companion.config.thrusters import ThrusterConfig, thrusters_from_mapping
from usv_companion.config.vehicle import VehicleParams, load_vehicle
from usv_companion.errors import UsageError

MIN_LOG_BYTES = 4096
AutopilotName = Literal["auto", "ardupilot", "px4", "generic"]
OutputKind = Literal["auto", "rc_override", "servo", "actuator"]
MAX_RC_CHANNEL = 16
MAX_PX4_OUTPUT = 16  # SERVO_OUTPUT_RAW servo1..servo16
StateSource = Literal["odometry", "local_position", "auto"]
Timing = Literal["realtime", "odometry"]


AFTER_RESTART = ("resume", "wait")
"""What a restarted companion does when it finds the autopilot armed in the engage mode
mid-mission: resume from where the boat is on the path, or wait for the operator."""


@dataclass(frozen=True)
class MissionSettings:
    default_speed: float
    max_speed: float
    far_threshold_m: float
    skip_home: bool
    mirror_vehicle: bool
    protocol_timeout_s: float
    mirror_timeout_s: float
    protocol_retries: int
    origin_request_period_s: float
    after_restart: str
    progress_period_s: float
    resume_max_gap_s: float
    join_ramp_s: float  # a path taken on part-way: the reference's speed ramp (retime.py)
    verify_period_s: float
    verify_budget_bytes_s: float
    upload_probe_period_s: float  # 0: off

    def validate(self) -> None:
        for k in ("default_speed", "max_speed", "protocol_timeout_s", "mirror_timeout_s",
                  "origin_request_period_s", "progress_period_s", "resume_max_gap_s",
                  "verify_period_s", "verify_budget_bytes_s"):
            require_positive(k, getattr(self, k))
        if self.after_restart not in AFTER_RESTART:
            raise ConfigError("after_restart", f"must be one of {', '.join(AFTER_RESTART)}")
        if self.default_speed > self.max_speed:
            raise ConfigError("default_speed", "must not exceed max_speed")
        if self.far_threshold_m < 0:
            raise ConfigError("far_threshold_m", "must be >= 0")
        if not 0 <= self.join_ramp_s < math.inf:  # NaN, inf too
            raise ConfigError("join_ramp_s", f"must be finite and >= 0 (0: no ramp), "
                                             f"got {self.join_ramp_s}")
        if self.protocol_retries < 0:
            raise ConfigError("protocol_retries", "must be >= 0")
        require_nonnegative("upload_probe_period_s", self.upload_probe_period_s)


def message_ids(key: str, names: tuple[str, ...]) -> tuple[int, ...]:
    """MAVLink message ids of `names` (ardupilotmega dialect); unknown names name the key."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    ids = []
    for i, name in enumerate(names):
        msg_id = getattr(mavlink, f"MAVLINK_MSG_ID_{name}", None)
        if msg_id is None:
            raise ConfigError(f"{key}[{i}]", f"unknown MAVLink message {name!r}")
        ids.append(msg_id)
    return tuple(ids)


@dataclass(frozen=True)
class LogSettings:
    dir: str
    tlog: bool
    csv: bool
    streams: tuple[str, ...]
    stream_rate_hz: float
    idle_stream_rate_hz: float
    max_bytes: int
    backups: int

    def validate(self) -> None:
        message_ids("streams", self.streams)
        for k in ("stream_rate_hz", "idle_stream_rate_hz"):
            require_positive(k, getattr(self, k))
        if self.max_bytes < MIN_LOG_BYTES:
            raise ConfigError("max_bytes", f"must be >= {MIN_LOG_BYTES}")
        if self.backups < 0:
            raise ConfigError("backups", "must be >= 0")


@dataclass(frozen=True)
class SigningSettings:
    key_file: str
    link_id: int
    accept_unsigned: tuple[str, ...]

    def validate(self) -> None:
        if not 0 <= self.link_id <= 255:
            raise ConfigError("link_id", "must be 0..255")
        message_ids("accept_unsigned", self.accept_unsigned)


def require_controller_name(name: str) -> None:
    """A per-autopilot default controller: "" or a known controller name."""
    if name and name not in CONTROLLER_NAMES:
        known = ", ".join(CONTROLLER_NAMES)
        raise ConfigError("controller", f"unknown controller {name!r} (known: {known}, "
                                        "or \"\" for control.yaml's controller.type)")


@dataclass(frozen=True)
class ArduPilotSettings:
    sched_loop_rate_hz: float
    override_switch_channel: int
    controller: str = ""  # the controller on this autopilot ("" = control.yaml's type)

    def validate(self) -> None:
        require_controller_name(self.controller)
        require_positive("sched_loop_rate_hz", self.sched_loop_rate_hz)
        if not 0 <= self.override_switch_channel <= MAX_RC_CHANNEL:
            raise ConfigError("override_switch_channel", f"must be 0..{MAX_RC_CHANNEL} (0 = none)")


@dataclass(frozen=True)
class Px4Settings:
    state_rate_hz: float
    setpoint_rate_hz: float
    port_output: int
    stbd_output: int
    controller: str = ""  # the controller on this autopilot ("" = control.yaml's type)

    def validate(self) -> None:
        require_controller_name(self.controller)
        for k in ("state_rate_hz", "setpoint_rate_hz"):
            require_positive(k, getattr(self, k))
        for k in ("port_output", "stbd_output"):
            if not 1 <= getattr(self, k) <= MAX_PX4_OUTPUT:
                raise ConfigError(k, f"must be 1..{MAX_PX4_OUTPUT}")
        if self.port_output == self.stbd_output:
            raise ConfigError("stbd_output", "must differ from port_output")


@dataclass(frozen=True)
class EffectSettings:
    enabled: bool
    timeout_s: float
    tolerance_us: float
    lag_s: float
    feedback_rate_hz: float

    def validate(self) -> None:
        for k in ("timeout_s", "tolerance_us", "lag_s", "feedback_rate_hz"):
            require_positive(k, getattr(self, k))


@dataclass(frozen=True)
class CompanionFiles:
    vehicle: str
    control: str
    thrusters: str


@dataclass(frozen=True)
class CompanionSettings:
    link: str
    sysid: int
    compid: int
    autopilot_compid: int
    autopilot: AutopilotName
    engage_mode: str
    output: OutputKind
    state_source: StateSource
    timing: Timing
    control_rate_hz: float
    odometry_timeout_s: float
    heartbeat_timeout_s: float
    max_tick_dt_s: float
    stream_rate_hz: float
    stream_request_period_s: float
    status_period_s: float
    param_blend_s: float
    telemetry_rate_hz: float
    ardupilot: ArduPilotSettings
    px4: Px4Settings
    effect_check: EffectSettings
    mission: MissionSettings
    logs: LogSettings
    signing: SigningSettings
    state_dir: str
    files: CompanionFiles

    def validate(self) -> None:
        try:
            parse_link_url(self.link)
        except UsageError as exc:
            raise ConfigError("link", str(exc)) from None
        for k in ("sysid", "compid", "autopilot_compid"):
            if not 1 <= getattr(self, k) <= 255:
                raise ConfigError(k, f"must be 1..255, got {getattr(self, k)}")
        for k in ("control_rate_hz", "odometry_timeout_s", "heartbeat_timeout_s",
                  "max_tick_dt_s", "stream_rate_hz", "stream_request_period_s",
                  "status_period_s", "param_blend_s"):
            require_positive(k, getattr(self, k))
        if self.telemetry_rate_hz < 0:
            raise ConfigError("telemetry_rate_hz", "must be >= 0")


@dataclass(frozen=True)
class CompanionConfig:
    """Everything the service needs, validated once at start-up."""

    settings: CompanionSettings
    vehicle: VehicleParams
    control: ControlConfig
    thrusters: ThrusterConfig
    source: str
    files: dict[str, Path] = field(default_factory=dict)  # section -> the file it came from


def load_companion(path: str | Path | None = None) -> CompanionConfig:
    p = Path(path) if path is not None else config_dir() / "companion.yaml"
    settings = load_section(CompanionSettings, load_yaml(p), "companion", str(p))
    base = p.parent

    def resolve(name: str) -> Path:
        q = Path(name)
        return q if q.is_absolute() else base / q

    if settings.signing.key_file:  # relative to this file, like the paths under files:
        signing = replace(settings.signing, key_file=str(resolve(settings.signing.key_file)))
        settings = replace(settings, signing=signing)
    vehicle_path = resolve(settings.files.vehicle)
    control_path = resolve(settings.files.control)
    thr_path = resolve(settings.files.thrusters)
    return CompanionConfig(
        settings=settings,
        vehicle=load_vehicle(vehicle_path),
        control=control_from_mapping(load_yaml(control_path), str(control_path)),
        thrusters=thrusters_from_mapping(load_yaml(thr_path), str(thr_path)),
        source=str(p),
        files={"companion": p, "vehicle": vehicle_path, "control": control_path,
               "thrusters": thr_path},
    )
