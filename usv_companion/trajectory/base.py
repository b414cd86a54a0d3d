"""The trajectory interface every reference path implements."""

from __future__ import annotations

from typing import NamedTuple, Protocol


class TrajectoryPoint(NamedTuple):
    """Desired position p_d = (x_d, y_d) in local NED metres and its time derivatives."""

    x: float
    y: float
    xdot: float
    ydot: float
    xddot: float
    yddot: float


class Trajectory(Protocol):
    """A path p_d(t), defined on [0, duration]; `sample` holds the end point after it."""

    @property
    def duration(self) -> float: ...

    def sample(self, t: float) -> TrajectoryPoint: ...
