"""Parametric uncertainty for Monte Carlo campaigns (issue 7).

`--param-uncertainty f` multiplies each plant coefficient (mass, inertia, added mass,
damping coefficients; SPEC 2) by an independent factor drawn uniformly from
[1 - f, 1 + f] for every run. The controllers keep the nominal model (SPEC 5.1: the
mismatch is part of Delta). The factors come from their own generator, derived from
the run's seed with a spawn key no disturbance stream uses, so the disturbance
realisation of a seed is the same with and without parametric uncertainty.

Left nominal: the hull geometry behind the speed-dependent linear sway/yaw damping
(SPEC 2 formulas, not identified coefficients), thruster geometry and limits, wind
geometry and the surge-damping switch speed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from usv_companion.config.vehicle import VehicleParams

MAX_UNCERTAINTY = 0.9
"""Largest accepted fraction: every coefficient keeps its sign."""

VEHICLE_FIELDS = (
    "m", "I_z", "X_udot", "Y_vdot", "Y_rdot", "N_vdot", "N_rdot",
    "Y_vv", "Y_vr", "Y_rv", "Y_rr", "N_vv", "N_vr", "N_rv", "N_rr",
)
SURGE_DAMPING_FIELDS = ("X_u_low", "X_uu_low", "X_u_high", "X_uu_high")
N_FACTORS = len(VEHICLE_FIELDS) + len(SURGE_DAMPING_FIELDS)

PARAM_STREAM_KEY = 0x5041524D
"""Spawn key ("PARM") of the parameter stream; disturbance streams use keys 0..4."""

MAX_REDRAWS = 1000
"""A draw whose mass matrix is not positive definite is redrawn (large fractions only)."""


def _mass_matrix_ok(vp: VehicleParams) -> bool:
    """M of eq (3) physical: m11 > 0 and the symmetric part of the sway-yaw block > 0."""
    off = 0.5 * (vp.m23 + vp.m32)
    return bool(vp.m11 > 0.0 and vp.m22 > 0.0 and vp.m22 * vp.m33 - off * off > 0.0)


def _apply(vp: VehicleParams, factors: Sequence[Any]) -> VehicleParams:
    nv = len(VEHICLE_FIELDS)
    changes = {k: getattr(vp, k) * f for k, f in zip(VEHICLE_FIELDS, factors[:nv])}
    sd = vp.surge_damping
    sd_changes = {k: getattr(sd, k) * f for k, f in zip(SURGE_DAMPING_FIELDS, factors[nv:])}
    return replace(vp, surge_damping=replace(sd, **sd_changes), **changes)


def draw_factors(seed: int, fraction: float, nominal: VehicleParams) -> np.ndarray:
    """The N_FACTORS multipliers of one run, in the order VEHICLE_FIELDS + SURGE_DAMPING_FIELDS.

    Reproducible: a function of (seed, fraction) only. Each factor is 1 + fraction * w
    with w uniform in [-1, 1]; a draw that would make M non-physical is redrawn.
    """
    if not 0.0 <= fraction <= MAX_UNCERTAINTY:
        raise ValueError(f"fraction must be in [0, {MAX_UNCERTAINTY}], got {fraction}")
    if fraction == 0.0:
        return np.ones(N_FACTORS)
    ss = np.random.SeedSequence(int(seed), spawn_key=(PARAM_STREAM_KEY,))
    rng = np.random.Generator(np.random.PCG64(ss))
    for _ in range(MAX_REDRAWS):
        factors = 1.0 + fraction * rng.uniform(-1.0, 1.0, N_FACTORS)
        if _mass_matrix_ok(_apply(nominal, [float(f) for f in factors])):
            return factors
    raise ValueError(f"no physical mass matrix in {MAX_REDRAWS} draws at fraction {fraction}")


def perturbed_params(
    nominal: VehicleParams, seeds: int | Sequence[int], fraction: float
) -> VehicleParams:
    """Plant parameters for one run (int seed: float fields) or a batch ((N,) array fields)."""
    if fraction == 0.0:
        return nominal
    if isinstance(seeds, int):
        return _apply(nominal, [float(f) for f in draw_factors(seeds, fraction, nominal)])
    table = np.stack([draw_factors(s, fraction, nominal) for s in seeds])  # (N, N_FACTORS)
    return _apply(nominal, [table[:, j].copy() for j in range(N_FACTORS)])
