"""ArduCopter's behaviour: GUIDED take-off, MISSION_START into AUTO, LAND/RTL, auto-disarm."""

from __future__ import annotations

from typing import ClassVar

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock.autopilot import (
    MAV_MODE_FLAG_GUIDED_ENABLED,
    MAV_MODE_FLAG_STABILIZE_ENABLED,
    MAV_TYPE_QUADROTOR,
    RTL_MIN_ALT_M,
    Autopilot,
    Leg,
)
from sitl_mock.items import NAV_COMMANDS, MavCmd, MavResult, MissionItem
from sitl_mock.world import World
from vehicle_models.geo import LocalFrame

__all__ = ["CopterAutopilot"]

M = mavlink
# Copter's `Mode::Number`, as ardupilotmega.xml's COPTER_MODE names them.
STABILIZE: int = M.COPTER_MODE_STABILIZE
ALT_HOLD: int = M.COPTER_MODE_ALT_HOLD
AUTO: int = M.COPTER_MODE_AUTO
GUIDED: int = M.COPTER_MODE_GUIDED
LOITER: int = M.COPTER_MODE_LOITER
RTL: int = M.COPTER_MODE_RTL
LAND: int = M.COPTER_MODE_LAND
BRAKE: int = M.COPTER_MODE_BRAKE


class CopterAutopilot(Autopilot):
    """ArduCopter: custom_mode numbers of Copter's `Mode::Number`."""

    mav_type = MAV_TYPE_QUADROTOR
    modes: ClassVar[dict[str, int]] = {
        "STABILIZE": STABILIZE,
        "ALT_HOLD": ALT_HOLD,
        "AUTO": AUTO,
        "GUIDED": GUIDED,
        "LOITER": LOITER,
        "RTL": RTL,
        "LAND": LAND,
        "BRAKE": BRAKE,
    }
    armable_modes = frozenset({STABILIZE, ALT_HOLD, GUIDED, LOITER})
    auto_mode, guided_mode, rtl_mode, hold_mode = AUTO, GUIDED, RTL, LOITER
    land_mode = LAND

    def __init__(self, vehicle_id: str, world: World, frame: LocalFrame) -> None:
        super().__init__(vehicle_id, world, frame)
        self._rtl_stage = 0

    def initial_mode(self) -> int:
        return self.modes["STABILIZE"]

    def base_mode_flags(self) -> int:
        guided = self.custom_mode in (AUTO, GUIDED, LOITER, RTL, BRAKE)
        return MAV_MODE_FLAG_STABILIZE_ENABLED | (MAV_MODE_FLAG_GUIDED_ENABLED if guided else 0)

    def can_arm(self) -> str | None:
        if not self.vehicle.on_ground:
            return "vehicle is flying"
        if self.custom_mode not in self.armable_modes:
            return "Mode not armable"
        return None

    def start_problem(self) -> str | None:
        if not self.vehicle.on_ground:
            return None
        seq = max(self.current_seq, 1)
        for item in self.mission[seq:]:
            if item.command in NAV_COMMANDS:
                return None if item.command == MavCmd.NAV_TAKEOFF else "Auto: Missing Takeoff Cmd"
        return "Auto: Missing Takeoff Cmd"

    def enter_mode(self, custom_mode: int) -> None:
        super().enter_mode(custom_mode)
        v = self.vehicle
        if custom_mode == self.auto_mode and self.armed and not v.on_ground:
            self._start_mission()
        elif custom_mode == self.land_mode:
            self.world.land(self.vehicle_id, speed_mps=self.cruise_mps)
        elif custom_mode == self.rtl_mode and not v.on_ground:
            # RTL: climb to RTL_ALT first, then fly home at that altitude, then land.
            self.world.goto(self.vehicle_id, v.x, v.y, max(v.z, RTL_MIN_ALT_M), self.cruise_mps)
            self._rtl_stage = 0

    def takeoff(self, altitude_m: float) -> MavResult:
        """MAV_CMD_NAV_TAKEOFF outside a mission: GUIDED (or LOITER), armed and landed."""
        v = self.vehicle
        if self.custom_mode not in (self.guided_mode, self.hold_mode) or not self.armed:
            return MavResult.FAILED
        if not v.on_ground or altitude_m <= 0:
            return MavResult.FAILED
        self.world.takeoff(self.vehicle_id, altitude_m)
        return MavResult.ACCEPTED

    def land(self, lat_lon: tuple[float, float] | None) -> MavResult:
        """MAV_CMD_NAV_LAND as a command: LAND mode, landing where the copter is.

        ArduCopter ignores the command's position (4.5.7 SITL, asked to land 100 m away,
        touched down 0.3 m from where it was); a mission's NAV_LAND does fly there first.
        """
        return self.set_mode(self.land_mode)

    def update_mode(self) -> None:
        if self.custom_mode == self.rtl_mode and not self.vehicle.on_ground:
            self._update_rtl()

    def _update_rtl(self) -> None:
        v = self.vehicle
        stage = self._rtl_stage
        if not v.at_target():
            return
        hx, hy = self.home_xy
        if stage == 0:
            self.world.goto(self.vehicle_id, hx, hy, v.z, self.cruise_mps)
            self._rtl_stage = 1
        elif stage == 1:
            self.world.land(self.vehicle_id, hx, hy, speed_mps=self.cruise_mps)
            self._rtl_stage = 2

    def begin_item(self, item: MissionItem, leg: Leg) -> bool:
        common = self._common_item(item, leg)
        if common is not None:
            return common
        v = self.vehicle
        if item.command == MavCmd.NAV_TAKEOFF:
            alt = max(item.z, 1.0)
            if v.on_ground:
                self.world.takeoff(self.vehicle_id, alt)
            else:
                self.world.goto(self.vehicle_id, v.x, v.y, max(alt, v.z), 0.0)
            return True
        if item.command == MavCmd.NAV_LAND:
            x, y, _ = self._item_xyz(item)
            self.world.land(self.vehicle_id, x, y, speed_mps=self.cruise_mps)
            leg.landing = True
            return True
        if item.command == MavCmd.NAV_RETURN_TO_LAUNCH:
            hx, hy = self.home_xy
            self.world.land(self.vehicle_id, hx, hy, speed_mps=self.cruise_mps)
            leg.landing = True
            return True
        return False

    def on_forced_landing(self) -> None:
        self._pause_mission()
        self.custom_mode = self.land_mode

    def on_landed(self) -> None:
        # ArduCopter disarms as soon as LAND, RTL or an AUTO landing touches down.
        if self.armed and self.custom_mode in (self.auto_mode, self.land_mode, self.rtl_mode):
            if self.custom_mode == self.auto_mode and self._leg is not None:
                self._complete_item(self.mission[self.current_seq], reached=True)
                self._finish_mission()
            self.disarm()
