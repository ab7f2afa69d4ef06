"""ArduRover's behaviour: AUTO drives the mission, NAV_TAKEOFF/NAV_LAND are skipped."""

from __future__ import annotations

from typing import ClassVar

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock.autopilot import (
    MAV_MODE_FLAG_GUIDED_ENABLED,
    MAV_MODE_FLAG_MANUAL_INPUT_ENABLED,
    MAV_MODE_FLAG_STABILIZE_ENABLED,
    MAV_TYPE_GROUND_ROVER,
    Autopilot,
    Leg,
)
from sitl_mock.copter import CopterAutopilot
from sitl_mock.items import MavCmd, MavResult, MissionItem
from sitl_mock.world import World
from vehicle_models.geo import LocalFrame

__all__ = ["RoverAutopilot", "make_autopilot"]

M = mavlink
# Rover's `Mode::Number`, as ardupilotmega.xml's ROVER_MODE names them.
MANUAL: int = M.ROVER_MODE_MANUAL
HOLD: int = M.ROVER_MODE_HOLD
LOITER: int = M.ROVER_MODE_LOITER
AUTO: int = M.ROVER_MODE_AUTO
RTL: int = M.ROVER_MODE_RTL
GUIDED: int = M.ROVER_MODE_GUIDED


class RoverAutopilot(Autopilot):
    """ArduRover: custom_mode numbers of Rover's `Mode::Number`."""

    mav_type = MAV_TYPE_GROUND_ROVER
    modes: ClassVar[dict[str, int]] = {
        "MANUAL": MANUAL,
        "HOLD": HOLD,
        "LOITER": LOITER,
        "AUTO": AUTO,
        "RTL": RTL,
        "GUIDED": GUIDED,
    }
    armable_modes = frozenset({MANUAL, HOLD, LOITER, AUTO, RTL, GUIDED})
    auto_mode, guided_mode, rtl_mode, hold_mode = AUTO, GUIDED, RTL, HOLD

    def initial_mode(self) -> int:
        return self.modes["HOLD"]

    def base_mode_flags(self) -> int:
        if self.custom_mode == MANUAL:
            return MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        return MAV_MODE_FLAG_STABILIZE_ENABLED | MAV_MODE_FLAG_GUIDED_ENABLED

    def enter_mode(self, custom_mode: int) -> None:
        super().enter_mode(custom_mode)
        if custom_mode == self.auto_mode and self.armed and len(self.mission) > 1:
            self._start_mission()
        elif custom_mode == self.rtl_mode and self.armed:
            hx, hy = self.home_xy
            self.world.goto(self.vehicle_id, hx, hy, 0.0, self.cruise_mps)

    def arm(self, arm: bool, param2: float = 0.0) -> MavResult:
        result = super().arm(arm, param2)
        starts = arm and result == MavResult.ACCEPTED and self.custom_mode == self.auto_mode
        if starts and len(self.mission) > 1 and not self._running:
            self._start_mission()
        return result

    def disarm(self) -> None:
        super().disarm()
        self.world.hold(self.vehicle_id)

    def begin_item(self, item: MissionItem, leg: Leg) -> bool:
        common = self._common_item(item, leg)
        if common is not None:
            return common
        if item.command == MavCmd.NAV_RETURN_TO_LAUNCH:
            hx, hy = self.home_xy
            self.world.goto(self.vehicle_id, hx, hy, 0.0, self.cruise_mps)
            return True
        return False  # NAV_TAKEOFF and NAV_LAND: skipped, as ArduRover does


def make_autopilot(vehicle_id: str, world: World, frame: LocalFrame) -> Autopilot:
    """The autopilot of the vehicle's type: Copter for a UAV, Rover for a UGV."""
    if world.vehicles[vehicle_id].is_uav:
        return CopterAutopilot(vehicle_id, world, frame)
    return RoverAutopilot(vehicle_id, world, frame)
