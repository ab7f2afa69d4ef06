"""ArduPilot-like autopilots: modes, arming and mission execution for Copter and Rover.

One interface (`Autopilot`) with two behaviours behind it: `CopterAutopilot`
follows ArduCopter (arm in GUIDED, MISSION_START takes off into the mission,
auto-disarm after landing), `RoverAutopilot` follows ArduRover (AUTO starts
driving, NAV_TAKEOFF/NAV_LAND are skipped, holds at the mission's end).
The autopilot steers its vehicle through the `World`; it never moves it itself.

Like ArduPilot after boot, it has no position estimate until `ready_at_s`
(simulated): arming is refused with "Arm: Need Position Estimate" (4.5.7 SITL
says so, with other "Arm:" texts, for its first seconds), and once ready it says
"EKF3 IMU0 is using GPS". A failsafe (`failsafe`) switches mode the way
ArduCopter's announce_failsafe reports it: "GCS Failsafe", then RTL.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl_mock.items import (
    AMSL_FRAMES,
    NAV_COMMANDS,
    ItemReached,
    MavCmd,
    MavResult,
    MissionItem,
    Notice,
    Severity,
    StatusText,
)
from sitl_mock.world import EventKind, SimVehicle, World, WorldEvent
from vehicle_models.geo import LocalFrame

__all__ = ["Autopilot", "Leg", "MissionState"]

M = mavlink
MAV_TYPE_QUADROTOR: int = M.MAV_TYPE_QUADROTOR
MAV_TYPE_GROUND_ROVER: int = M.MAV_TYPE_GROUND_ROVER
MAV_MODE_FLAG_SAFETY_ARMED: int = M.MAV_MODE_FLAG_SAFETY_ARMED
MAV_MODE_FLAG_MANUAL_INPUT_ENABLED: int = M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
MAV_MODE_FLAG_STABILIZE_ENABLED: int = M.MAV_MODE_FLAG_STABILIZE_ENABLED
MAV_MODE_FLAG_GUIDED_ENABLED: int = M.MAV_MODE_FLAG_GUIDED_ENABLED
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED: int = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
# COMPONENT_ARM_DISARM param2: skip the checks. ArduPilot's magic number, in no MAVLink XML.
FORCE_ARM_MAGIC = 21196
RTL_MIN_ALT_M = 15.0  # ArduCopter's RTL_ALT default


class MissionState:
    """MISSION_CURRENT.mission_state (MISSION_STATE enum)."""

    NO_MISSION: int = M.MISSION_STATE_NO_MISSION
    NOT_STARTED: int = M.MISSION_STATE_NOT_STARTED
    ACTIVE: int = M.MISSION_STATE_ACTIVE
    PAUSED: int = M.MISSION_STATE_PAUSED
    COMPLETE: int = M.MISSION_STATE_COMPLETE


@dataclass(slots=True)
class Leg:
    """Progress of the mission item being flown."""

    seq: int
    hold_s: float = 0.0
    hold_until: float | None = None
    forever: bool = False
    landing: bool = False


class Autopilot:
    """The shared part: mode and arming bookkeeping, mission storage and execution."""

    mav_type: int = 0
    modes: ClassVar[dict[str, int]] = {}
    armable_modes: ClassVar[frozenset[int]] = frozenset()
    auto_mode: int = 0
    guided_mode: int = 0
    rtl_mode: int = 0
    hold_mode: int = 0

    def __init__(self, vehicle_id: str, world: World, frame: LocalFrame) -> None:
        self.vehicle_id = vehicle_id
        self.world = world
        self.frame = frame
        v = self.vehicle
        self.home_xy = (v.x, v.y)
        self.home = frame.to_geodetic(v.x, v.y, 0.0)
        self.custom_mode = self.initial_mode()
        self.armed = False
        self.cruise_mps = v.max_speed_mps
        self.mission: list[MissionItem] = []
        self.current_seq = 0
        self.mission_state = MissionState.NO_MISSION
        self.mission_changed = 0  # bumped on every change, so the endpoint resends MISSION_CURRENT
        self.notices: list[Notice] = []
        self._running = False
        self._leg: Leg | None = None
        self.t = 0.0
        self.ready_at_s = 0.0  # no position estimate (GPS fix, EKF) before this time
        self._said_ready = False

    # Hooks a vehicle type overrides ------------------------------------------

    def initial_mode(self) -> int:
        return 0

    def base_mode_flags(self) -> int:
        return MAV_MODE_FLAG_STABILIZE_ENABLED

    def can_arm(self) -> str | None:
        return None

    def begin_item(self, item: MissionItem, leg: Leg) -> bool:
        """Start flying `item`; return False if it completes at once (a DO command, a skip)."""
        raise NotImplementedError

    def on_mission_end(self) -> None:
        self.world.hold(self.vehicle_id)

    # Properties ---------------------------------------------------------------

    @property
    def vehicle(self) -> SimVehicle:
        return self.world.vehicles[self.vehicle_id]

    @property
    def ready(self) -> bool:
        """Whether it has a position estimate (and so may arm)."""
        return self.t >= self.ready_at_s

    @property
    def base_mode(self) -> int:
        flags = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | self.base_mode_flags()
        return flags | (MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)

    @property
    def mode_name(self) -> str:
        for name, number in self.modes.items():
            if number == self.custom_mode:
                return name
        return str(self.custom_mode)

    def say(self, text: str, severity: Severity = Severity.INFO) -> None:
        self.notices.append(StatusText(severity, text))

    def drain_notices(self) -> list[Notice]:
        notices, self.notices = self.notices, []
        return notices

    def xyz_of(self, lat: float, lon: float, alt: float, amsl: bool = False) -> tuple[float, ...]:
        x, y, _ = self.frame.to_local(lat, lon)
        return (x, y, alt - self.frame.alt0 if amsl else alt)

    def _item_xyz(self, item: MissionItem) -> tuple[float, float, float]:
        v = self.vehicle
        if item.has_position:
            x, y, _ = self.frame.to_local(item.x / 1e7, item.y / 1e7)
        else:
            x, y = v.x, v.y
        z = item.z - self.frame.alt0 if item.frame in AMSL_FRAMES else item.z
        return (x, y, z)

    # Modes and arming -----------------------------------------------------------

    def set_mode(self, custom_mode: int) -> MavResult:
        v = self.vehicle
        if v.empty and v.is_uav and not v.on_ground:
            self.say("Mode change refused: forced landing", Severity.WARNING)
            return MavResult.FAILED
        if custom_mode not in self.modes.values():
            self.say(f"Unknown mode {custom_mode}", Severity.WARNING)
            return MavResult.FAILED
        if custom_mode == self.custom_mode:
            return MavResult.ACCEPTED
        self.custom_mode = custom_mode
        self.enter_mode(custom_mode)
        return MavResult.ACCEPTED

    def enter_mode(self, custom_mode: int) -> None:
        if custom_mode != self.auto_mode:
            self._pause_mission()
        self.world.hold(self.vehicle_id)

    def arm(self, arm: bool, param2: float = 0.0) -> MavResult:
        force = int(param2) == FORCE_ARM_MAGIC
        if not arm:
            return self._disarm(force)
        if self.armed:
            return MavResult.ACCEPTED
        problem = None if force else self._arm_problem()
        if problem is None and self.vehicle.empty:
            problem = "battery empty"
        if problem is not None:
            self.say(f"Arm: {problem}", Severity.CRITICAL)
            return MavResult.FAILED
        self.armed = True
        self.say("Arming motors")
        return MavResult.ACCEPTED

    def _arm_problem(self) -> str | None:
        if not self.ready:
            return "Need Position Estimate"
        return self.can_arm()

    def _disarm(self, force: bool) -> MavResult:
        if not self.armed:
            return MavResult.ACCEPTED
        if self.vehicle.is_uav and not self.vehicle.on_ground:
            self.say("Disarm: vehicle is flying", Severity.CRITICAL)
            return MavResult.FAILED
        self.disarm()
        return MavResult.ACCEPTED

    def disarm(self) -> None:
        self.armed = False
        self._pause_mission()
        if self.vehicle.on_ground:
            self.world.hold(self.vehicle_id)  # motors stop: no take-off still in its window
        self.say("Disarming motors")

    # Commands shared by both types ---------------------------------------------------

    def change_speed(self, speed_mps: float) -> MavResult:
        # MAV_CMD_DO_CHANGE_SPEED param2: -1 or 0 means no change.
        if speed_mps <= 0:
            return MavResult.ACCEPTED
        self.cruise_mps = min(speed_mps, self.vehicle.max_speed_mps)
        g = self.vehicle.guidance
        if g is not None and g.speed_mps > 0:
            g.speed_mps = self.cruise_mps
        return MavResult.ACCEPTED

    def return_to_launch(self) -> MavResult:
        return self.set_mode(self.rtl_mode)

    def mission_start(self) -> MavResult:
        """MAV_CMD_MISSION_START: switch to AUTO and run the mission from the current item."""
        if len(self.mission) < 2:
            self.say("Mission: no mission", Severity.WARNING)
            return MavResult.FAILED
        if not self.armed:
            self.say("Mission: arm first", Severity.WARNING)
            return MavResult.FAILED
        problem = self.start_problem()
        if problem is not None:
            self.say(problem, Severity.CRITICAL)
            return MavResult.FAILED
        self.custom_mode = self.auto_mode
        self._start_mission()
        return MavResult.ACCEPTED

    def start_problem(self) -> str | None:
        return None

    def reposition(self, lat: float, lon: float, alt: float, speed: float) -> MavResult:
        """MAV_CMD_DO_REPOSITION / SET_POSITION_TARGET_GLOBAL_INT: go there in GUIDED."""
        v = self.vehicle
        if not self.armed or (v.is_uav and v.on_ground) or v.empty:
            return MavResult.FAILED
        if self.custom_mode != self.guided_mode:
            self.set_mode(self.guided_mode)
        x, y, z = self.xyz_of(lat, lon, alt)
        if speed > 0:
            self.cruise_mps = min(speed, v.max_speed_mps)
        self.world.goto(self.vehicle_id, x, y, z if v.is_uav else 0.0, self.cruise_mps)
        return MavResult.ACCEPTED

    def takeoff(self, altitude_m: float) -> MavResult:
        return MavResult.UNSUPPORTED

    def failsafe(self, custom_mode: int, reason: str) -> None:
        """A failsafe fires (the fault knob): say so as ArduCopter's announce_failsafe does,
        "<reason> Failsafe", and switch to `custom_mode`; disarmed it only says so, and a
        copter armed on the ground disarms ("<reason> Failsafe - Disarming")."""
        v = self.vehicle
        if self.armed and v.is_uav and v.on_ground:
            self.say(f"{reason} Failsafe - Disarming", Severity.WARNING)
            self.disarm()
            return
        self.say(f"{reason} Failsafe", Severity.WARNING)
        if self.armed and custom_mode != self.custom_mode:
            self.custom_mode = custom_mode
            self.enter_mode(custom_mode)

    def reset_battery(self, fraction: float) -> None:
        """MAV_CMD_BATTERY_RESET: the pack now holds `fraction` of its capacity."""
        self.world.set_charge(self.vehicle_id, fraction)

    def land(self, lat_lon: tuple[float, float] | None) -> MavResult:
        return MavResult.UNSUPPORTED

    # Mission storage -----------------------------------------------------------------

    def replace_mission(self, items: list[MissionItem]) -> None:
        """A completed upload: item 0 is home, as in ArduPilot; execution starts at 1."""
        was_running = self._running
        self.mission = list(items)
        self.current_seq = 0 if not items else min(self.current_seq, len(items) - 1)
        self.mission_state = MissionState.NOT_STARTED if len(items) > 1 else MissionState.NO_MISSION
        self._leg = None
        self._running = False
        if was_running and len(items) > 1:
            self._start_mission()
        self.mission_changed += 1

    def set_current(self, seq: int) -> bool:
        """MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT; returns False for an invalid seq."""
        if not 0 <= seq < len(self.mission):
            return False
        self.current_seq = max(seq, 1) if len(self.mission) > 1 else seq
        self._leg = None
        self.mission_changed += 1
        return True

    # Execution -----------------------------------------------------------------------

    def _start_mission(self) -> None:
        self._running = True
        self.current_seq = max(self.current_seq, 1)
        if self.current_seq >= len(self.mission):
            self.current_seq = 1
        self._leg = None
        self.mission_state = MissionState.ACTIVE
        self.mission_changed += 1

    def _pause_mission(self) -> None:
        if self._running:
            self._running = False
            self._leg = None
            self.mission_state = MissionState.PAUSED
            self.mission_changed += 1

    def update(self, t: float) -> None:
        """Advance the mode's state machine at simulated time `t` (before `World.step`)."""
        self.t = t
        if self.ready_at_s > 0 and self.ready and not self._said_ready:
            self._said_ready = True
            self.say("EKF3 IMU0 is using GPS")
        if self.custom_mode == self.auto_mode and self._running and self.armed:
            self._run_mission()
        else:
            self.update_mode()

    def update_mode(self) -> None:
        """Non-mission modes; the copter's RTL and LAND live here."""

    def _run_mission(self) -> None:
        for _ in range(len(self.mission) + 1):  # DO items complete in the same tick
            if self.current_seq >= len(self.mission):
                self._finish_mission()
                return
            if self._leg is None:
                item = self.mission[self.current_seq]
                self._leg = Leg(item.seq)
                self.mission_changed += 1
                if not self.begin_item(item, self._leg):
                    self._complete_item(item, reached=item.command in NAV_COMMANDS)
                    continue
            if not self._leg_done(self._leg):
                return
            self._complete_item(self.mission[self.current_seq], reached=True)

    def _leg_done(self, leg: Leg) -> bool:
        v = self.vehicle
        if leg.landing:
            return v.on_ground
        if not v.at_target():
            return False
        if leg.forever:
            return False
        if leg.hold_until is None:
            leg.hold_until = self.t + leg.hold_s
        return self.t >= leg.hold_until

    def _complete_item(self, item: MissionItem, reached: bool) -> None:
        if reached:
            self.notices.append(ItemReached(item.seq))
            self.say(f"Reached command #{item.seq}")
        self._leg = None
        self.current_seq += 1
        self.mission_changed += 1
        if item.command == MavCmd.NAV_LAND and self.vehicle.on_ground and self.vehicle.is_uav:
            self.current_seq = len(self.mission)

    def _finish_mission(self) -> None:
        self._running = False
        self.current_seq = max(0, len(self.mission) - 1)
        self.mission_state = MissionState.COMPLETE
        self.mission_changed += 1
        self.say("Mission complete")
        self.on_mission_end()

    def _goto_item(self, item: MissionItem, leg: Leg) -> None:
        x, y, z = self._item_xyz(item)
        v = self.vehicle
        if not v.is_uav:
            z = 0.0
        elif z <= 0.0:
            z = v.z  # an altitude of 0 keeps the current one
        self.world.goto(self.vehicle_id, x, y, z, self.cruise_mps)

    def _common_item(self, item: MissionItem, leg: Leg) -> bool | None:
        """Items both vehicle types fly the same way; None if `item` is not one of them."""
        cmd = item.command
        if cmd == MavCmd.NAV_WAYPOINT:
            self._goto_item(item, leg)
            leg.hold_s = max(0.0, item.param1)
            return True
        if cmd == MavCmd.NAV_LOITER_TIME:
            self._goto_item(item, leg)
            leg.hold_s = max(0.0, item.param1)
            return True
        if cmd == MavCmd.NAV_LOITER_UNLIM:
            self._goto_item(item, leg)
            leg.forever = True
            return True
        if cmd == MavCmd.NAV_DELAY:
            self.world.hold(self.vehicle_id)
            leg.hold_s = max(0.0, item.param1)
            return True
        if cmd == MavCmd.DO_CHANGE_SPEED:
            self.change_speed(item.param2)
            return False
        return None

    # World events ----------------------------------------------------------------------

    def on_world_event(self, event: WorldEvent) -> None:
        if event.kind == EventKind.FORCED_LANDING:
            self.say(event.text, Severity.CRITICAL)
            self.on_forced_landing()
        elif event.kind == EventKind.UGV_EMPTY:
            self.say(event.text, Severity.CRITICAL)
            self._pause_mission()
            self.custom_mode = self.hold_mode
        elif event.kind == EventKind.LANDED:
            self.say(event.text)
            self.on_landed()
        else:
            self.say(event.text)

    def on_forced_landing(self) -> None:
        pass

    def on_landed(self) -> None:
        pass
