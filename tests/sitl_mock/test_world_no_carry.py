"""`rules.ugv_carries_uavs: false`: a UAV docked on a UGV stays where it landed, as in SITL."""

from __future__ import annotations

import pytest

from sitl_mock.world import EventKind
from tests.sitl_mock.test_world import PE_G, docked_world


def test_a_docked_uav_stays_where_it_landed_and_is_left_behind() -> None:
    """It charges on the UGV while the UGV is within the dock radius, without moving with it;
    beyond the radius it is on the ground off-pad, charges nothing and the UGV pays nothing."""
    world = docked_world(1, ugv_carries_uavs=False)
    u, g = world.vehicles["u0"], world.vehicles["ugv1"]
    assert u.docked_on == "ugv1" and u.on_ground
    landed_at = (u.x, u.y)
    world.drain_events()
    world.goto("ugv1", 6000.0, 5000.0, 0.0, 2.0)
    e = u.energy_j
    for _ in range(10):  # 20 m: still within the 30 m dock radius
        world.step(1.0)
    assert (u.x, u.y) == landed_at and g.x == pytest.approx(5020.0)
    assert u.docked_on == "ugv1" and u.charging and u.energy_j > e
    for _ in range(10):  # 40 m: beyond it
        world.step(1.0)
    assert (u.x, u.y) == landed_at and (u.vx, u.vy) == (0.0, 0.0)
    assert u.docked_on is None and u.site is None and not u.charging and u.on_ground
    assert world.pad_holders("ugv:ugv1") == []
    kinds = [ev.kind for ev in world.drain_events() if ev.vehicle_id == "u0"]
    assert EventKind.LEFT_BEHIND in kinds
    e, eg = u.energy_j, g.energy_j
    world.step(10.0)
    assert u.energy_j == e
    assert eg - g.energy_j == pytest.approx(PE_G.power_w(2.0) * 10.0)


def test_by_default_the_ugv_carries_it() -> None:
    """Without the rule the same UAV rides along and keeps charging."""
    world = docked_world(1)
    u, g = world.vehicles["u0"], world.vehicles["ugv1"]
    world.goto("ugv1", 6000.0, 5000.0, 0.0, 2.0)
    for _ in range(20):
        world.step(1.0)
    assert (u.x, u.y) == (g.x, g.y) and u.docked_on == "ugv1" and u.charging
