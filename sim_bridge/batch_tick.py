"""The control tick of a batch (pipeline + metrics), traced into one C loop.

`control_tick` is the loop body that `sim_bridge.scenario.run_scenario` runs between
plant steps: guidance, controller, allocation (`ControlPipeline`) and the metric sums.
For a batch, `CompiledTick` traces that same function once (`usv_companion.core.trace`)
with every `STATE` attribute of the pipeline and the metrics as a per-vehicle input, and
from then on advances all N vehicles with one C call per tick, keeping the state in
one (k, N) block. `store()` writes the state back into the Python objects. The first
tick (engagement, SPEC 5.1) always runs on numpy, so the kernel only ever sees the
steady-state branch of each Python `if`.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from sim_bridge import kernels
from usv_companion.core.trace import Graph, TraceError, TraceNamespace, emit_c
from usv_companion.core.xp import Namespace
from usv_companion.metrics import MetricsAccumulator
from usv_companion.pipeline import BoatState, ControlPipeline, TickOutput


def control_tick(
    pipe: ControlPipeline,
    acc: MetricsAccumulator,
    s: BoatState,
    ref: Any,
    tracking: bool,
    dt: Any,
    xp: Namespace,
    in_window: bool,
) -> tuple[TickOutput, Any, Any]:
    """One tick: `ref` is a TrajectoryPoint (tracking) or a Reference (paper 5.1).

    Returns the tick output and the thrust (tau_u, tau_r) the plant receives (eq 6).
    """
    if tracking:
        out = pipe.step_trajectory(dt, ref, s)
        ex, ey = s.x - ref.x, s.y - ref.y
        pos_err = xp.sqrt(ex * ex + ey * ey)
    else:
        out = pipe.step_reference(dt, ref, s)
        pos_err = None
    tau_u, tau_r = pipe.forces(out)
    acc.accumulate(dt, in_window, out.e_u, out.e_psi, s.u, out.u_d, out.saturated,
                   out.T_port, out.T_stbd, pos_err)
    return out, tau_u, tau_r


def _is_value(v: Any) -> bool:
    return isinstance(v, np.ndarray | float | np.floating)


class CompiledTick:
    """`control_tick` for N vehicles in C, built from a pipeline after its first tick.

    `build` returns None where the C backend is unavailable (the caller stays on numpy).
    """

    NAME = "control_tick"

    def __init__(self, pipe: ControlPipeline, acc: MetricsAccumulator, ref: NamedTuple,
                 tracking: bool, n: int) -> None:
        self.pipe, self.acc, self.n, self.tracking = pipe, acc, n, tracking
        self.holders = (*pipe.state_holders(), acc)
        self.slots = [(h, a) for h in self.holders for a in h.STATE if _is_value(getattr(h, a))]
        self.state = np.empty((len(self.slots), n))
        for j, (h, a) in enumerate(self.slots):
            self.state[j] = getattr(h, a)
        self.thrust = np.empty((2, n))
        self.ref_type = type(ref)
        self.variants: dict[bool, kernels.BoundKernel] = {}

    @classmethod
    def build(cls, pipe: ControlPipeline, acc: MetricsAccumulator, ref: NamedTuple,
              tracking: bool, n: int) -> CompiledTick | None:
        if kernels.backend() == "numpy":
            return None
        tick = cls(pipe, acc, ref, tracking, n)
        windows = (False, True) if tracking and acc.track_position else (False,)
        for in_window in windows:
            bound = tick._trace(in_window)
            if bound is None:
                return None
            tick.variants[in_window] = bound
        return tick

    def _source(self, in_window: bool) -> tuple[Graph, str]:
        """Trace `control_tick` in its steady state; the C source of one variant."""
        T = TraceNamespace()
        g = T.graph
        pipe = ControlPipeline(self.pipe.cfg, self.pipe.vp, T)
        acc = MetricsAccumulator(T, self.acc.track_overshoot, self.acc.track_position,
                                 self.acc.position_after_s)
        for real, traced in zip(self.holders, (*pipe.state_holders(), acc)):
            for a in real.STATE:  # engagement flags and other Python values: as they are
                if not _is_value(getattr(real, a)):
                    setattr(traced, a, getattr(real, a))
        acc.has_last = self.acc.has_last
        s = BoatState(*[g.input(f) for f in BoatState._fields])
        traced_holders = dict(zip(map(id, self.holders), (*pipe.state_holders(), acc)))
        for h, a in self.slots:
            setattr(traced_holders[id(h)], a, g.input(f"{type(h).__name__}.{a}"))
        dt = g.scalar("dt")
        ref = self.ref_type(*[g.scalar(f) for f in self.ref_type._fields])
        _, tau_u, tau_r = control_tick(pipe, acc, s, ref, self.tracking, dt, T, in_window)
        outputs = [tau_u, tau_r, *[getattr(traced_holders[id(h)], a) for h, a in self.slots]]
        return g, emit_c(g, outputs, self.NAME)

    def _trace(self, in_window: bool) -> kernels.BoundKernel | None:
        try:
            g, source = self._source(in_window)
        except TraceError as exc:
            kernels.unavailable(f"cannot trace the control tick: {exc}")
            return None
        bound = kernels.bind_graph(g, source, self.NAME, self.n, 2 + len(self.slots))
        if bound is None:
            return None
        bound.bind_inputs(len(BoatState._fields), self.state)
        bound.bind_outputs(0, self.thrust)
        bound.bind_outputs(2, self.state)  # in place: each vehicle reads before it writes
        return bound

    def step(self, z: np.ndarray, ref: NamedTuple, dt: float, in_window: bool
             ) -> tuple[np.ndarray, np.ndarray]:
        """Advance every vehicle one tick from plant state z (13, N); returns the thrust."""
        kern = self.variants[in_window]
        kern.bind_inputs(0, z[: len(BoatState._fields)])
        sc = kern.scalars
        sc[0] = dt
        sc[1:] = ref
        kern()
        return self.thrust[0], self.thrust[1]

    def store(self) -> None:
        """Write the state block back into the pipeline and metrics objects."""
        for j, (h, a) in enumerate(self.slots):
            setattr(h, a, self.state[j].copy())
