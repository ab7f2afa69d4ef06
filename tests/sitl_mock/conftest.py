"""Fixtures of the mock's tests; helpers that are not fixtures live in `tests.sitl_mock.helpers`."""

from __future__ import annotations

import pytest

from tests.sitl_mock.helpers import fleet_config
from vehicle_models.fleet import FleetConfig


@pytest.fixture
def one_uav() -> FleetConfig:
    return fleet_config()
