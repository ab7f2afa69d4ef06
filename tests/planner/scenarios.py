"""Small generated scenarios for planner tests."""

from __future__ import annotations

import random

from vehicle_models.fleet import FleetConfig, parse_fleet


def small_fleet(
    seed: int,
    *,
    uavs: int = 2,
    ugvs: int = 1,
    uav_battery_j: float = 287_700.0,
    strict: bool = False,
    max_horizon: int = 30,
    carries: bool = True,
) -> FleetConfig:
    """A random bent road of 4-7 km with depots at both ends and the fleet at one end.

    `strict` adds the ARL landing, take-off and off-pad rules; `carries=False` sets
    `rules.ugv_carries_uavs: false` (no UGV carries a docked UAV).
    """
    rng = random.Random(seed)
    x, y = 2000.0, 2000.0
    pts = [(x, y)]
    heading = rng.uniform(0, 1.5)
    for _ in range(rng.randint(2, 4)):
        heading += rng.uniform(-0.9, 0.9)
        length = rng.uniform(1200, 2200)
        x += length * __import__("math").cos(heading)
        y += length * __import__("math").sin(heading)
        pts.append((round(x, 1), round(y, 1)))
    doc = {
        "scenario": f"gen-{seed}",
        "origin": {"lat": 39.5, "lon": -76.7},
        "map": {"x_min": -20000, "x_max": 30000, "y_min": -20000, "y_max": 30000},
        "roads": [{"id": "R", "points": [list(p) for p in pts]}],
        "depots": [
            {"id": "S", "x": pts[0][0], "y": pts[0][1]},
            {"id": "E", "x": pts[-1][0], "y": pts[-1][1]},
        ],
        "vehicles": [
            {
                "id": f"uav{i + 1}",
                "type": "uav",
                "start": "S",
                "battery_j": uav_battery_j,
                "max_speed_mps": 16,
            }
            for i in range(uavs)
        ]
        + [
            {
                "id": f"ugv{i + 1}",
                "type": "ugv",
                "start": "S",
                "battery_j": 25_010_000,
                "max_speed_mps": 4.5,
                "pads": 2,
            }
            for i in range(ugvs)
        ],
        "planner": {"max_horizon_steps": max_horizon},
    }
    rules: dict[str, object] = {}
    if strict:
        rules |= {
            "off_pad_landing": False,
            "landing_time_s": 30,
            "landing_energy_j": 7200,
            "takeoff_time_s": 6,
            "takeoff_energy_j": 4000,
        }
    if not carries:
        rules["ugv_carries_uavs"] = False
    if rules:
        doc["rules"] = rules
    return parse_fleet(doc, f"gen-{seed}")


def unreachable_doc() -> dict:
    """A lone UAV whose battery cannot reach the far end of its road (no plan exists)."""
    return {
        "scenario": "too-far",
        "origin": {"lat": 39.5, "lon": -76.7},
        "map": {"x_max": 30000, "y_max": 30000},
        "roads": [{"id": "R", "points": [[1000, 1000], [9000, 1000]]}],
        "depots": [{"id": "S", "x": 1000, "y": 1000}],
        "vehicles": [
            {"id": "uav1", "type": "uav", "start": "S", "battery_j": 40000, "max_speed_mps": 16}
        ],
        "planner": {"max_horizon_steps": 8, "road_spacing_m": 4000},
    }
