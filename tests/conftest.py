"""Shared fixtures: the shipped configuration, loaded once."""

from __future__ import annotations

import pytest

from usv_companion.config.control import ControlConfig, load_control
from usv_companion.config.vehicle import VehicleParams, load_vehicle


@pytest.fixture(scope="session")
def vehicle() -> VehicleParams:
    return load_vehicle()


@pytest.fixture(scope="session")
def control() -> ControlConfig:
    return load_control()
