"""Inputs and outputs of the surge/heading controllers (one interface for all of them)."""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol


class Reference(NamedTuple):
    """Desired surge speed and heading with the derivatives eqs (32), (42) need."""

    u_d: Any
    udot_d: Any
    psi_d: Any
    r_d: Any  # psidot_d
    rdot_d: Any  # psiddot_d


class Measurement(NamedTuple):
    """Body velocities nu = (u, v, r) and heading psi."""

    u: Any
    v: Any
    r: Any
    psi: Any


class ControlOutput(NamedTuple):
    tau_u: Any
    tau_r: Any
    e_u: Any
    e_psi: Any
    s_u: Any
    s_psi: Any
    K1_u: Any
    K1_psi: Any


class Controller(Protocol):
    """Surge and heading controller: `reset()` at engagement, `step()` every tick."""

    name: str

    def reset(self) -> None: ...

    def step(self, dt: float, ref: Reference, meas: Measurement) -> ControlOutput: ...
