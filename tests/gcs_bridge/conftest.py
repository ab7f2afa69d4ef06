"""Fixtures shared by the bridge's tests: the fleet file the MAVLink tests fly.

Helpers that are not fixtures live in modules the tests import (e.g.
`tests.gcs_bridge.mavlink.helpers` for the scripted fake vehicle).
"""

from __future__ import annotations

import pytest

from tests.paths import CONFIGS
from vehicle_models.fleet import FleetConfig, load_fleet

FLEET_FILE = CONFIGS / "fleet.yaml"


@pytest.fixture(scope="session")
def mavlink_fleet() -> FleetConfig:
    """configs/fleet.yaml: uav1, uav2 (ArduCopter, system 1, 2), ugv1 (ArduRover, system 3)."""
    return load_fleet(FLEET_FILE)
