"""Pre-flight facts: is this vehicle ready, and will it fly the plan the way the plan assumes?

Pure: `build_report` judges a vehicle's latest `Telemetry`, its parameters
(`Params`, read by name with `Vehicle.read_params(preflight_params(kind))`) and what
the mission expects of it (`MissionFacts`), and returns a `PreflightReport`: one
`Finding` per topic, OK / WARN / FAIL, saying what the fact means for the mission.
FAIL: the vehicle will refuse or fail the mission as planned; WARN: it will fly,
differently from what the plan or the bridge assumes; OK: as assumed.

Readiness is what ArduPilot's own autotest waits for before arming in a mode that
needs a position (GUIDED, AUTO): a 3D GPS fix, the EKF flags of `EKF_REQUIRED` and
none of `EKF_FORBIDDEN` (4.5.7 SITL reports 0x33f once "EKF3 IMU0 is using GPS",
0xa7 before), and SYS_STATUS's pre-arm bit healthy. Parameter meanings are
ArduPilot 4.5's (Copter and Rover parameter docs).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_bridge.mavlink.params import Params
from gcs_bridge.mavlink.statustext import StatusText
from gcs_bridge.mavlink.telemetry import Telemetry
from vehicle_models.fleet import FleetConfig

__all__ = [
    "EKF_FORBIDDEN",
    "EKF_REQUIRED",
    "Finding",
    "Level",
    "MissionFacts",
    "PreflightReport",
    "build_report",
    "ekf_flag_names",
    "preflight_params",
]

M = mavlink
Kind = Literal["uav", "ugv"]

EKF_REQUIRED: int = (
    M.EKF_ATTITUDE
    | M.EKF_VELOCITY_HORIZ
    | M.EKF_VELOCITY_VERT
    | M.EKF_POS_HORIZ_REL
    | M.EKF_POS_HORIZ_ABS
    | M.EKF_POS_VERT_ABS
    | M.EKF_PRED_POS_HORIZ_REL
    | M.EKF_PRED_POS_HORIZ_ABS
)
EKF_FORBIDDEN: int = M.EKF_CONST_POS_MODE | M.EKF_UNINITIALIZED | M.EKF_GPS_GLITCHING
MIN_SATELLITES = 6
CAPACITY_TOLERANCE = 0.02  # BATT_CAPACITY within 2 % of the fleet's battery_j
LAND_ALT_LOW_M = 10.0  # ArduCopter's LAND_ALT_LOW default: LAND_SPEED below it
_COMMON = (
    "BATT_CAPACITY", "BATT_FS_LOW_ACT", "BATT_FS_CRT_ACT", "BATT_LOW_MAH", "BATT_CRT_MAH",
    "BATT_LOW_VOLT", "BATT_CRT_VOLT", "FS_GCS_ENABLE", "FS_GCS_TIMEOUT", "FENCE_ENABLE",
    "FENCE_TYPE", "FENCE_RADIUS", "FENCE_ALT_MAX", "FENCE_ACTION",
)  # fmt: skip
_KIND_PARAMS: dict[str, tuple[str, ...]] = {
    "uav": ("WPNAV_SPEED", "WPNAV_SPEED_UP", "WPNAV_SPEED_DN", "LAND_SPEED", "LAND_SPEED_HIGH"),
    "ugv": ("WP_SPEED", "CRUISE_SPEED"),
}
# BATT_FS_LOW_ACT / BATT_FS_CRT_ACT values.
_COPTER_BATT_ACTIONS = {
    0: "none", 1: "LAND", 2: "RTL", 3: "SmartRTL or RTL", 4: "SmartRTL or LAND",
    5: "terminate", 6: "DO_LAND_START or RTL", 7: "BRAKE or LAND",
}  # fmt: skip
_ROVER_BATT_ACTIONS = {
    0: "none", 1: "RTL", 2: "HOLD", 3: "SmartRTL or RTL", 4: "SmartRTL or HOLD", 5: "terminate",
}  # fmt: skip
_AT_ZERO = {"uav": "a copter at 0 % keeps flying", "ugv": "a rover at 0 % keeps driving"}
_EKF_NAMES = {
    M.EKF_ATTITUDE: "ATTITUDE",
    M.EKF_VELOCITY_HORIZ: "VELOCITY_HORIZ",
    M.EKF_VELOCITY_VERT: "VELOCITY_VERT",
    M.EKF_POS_HORIZ_REL: "POS_HORIZ_REL",
    M.EKF_POS_HORIZ_ABS: "POS_HORIZ_ABS",
    M.EKF_POS_VERT_ABS: "POS_VERT_ABS",
    M.EKF_PRED_POS_HORIZ_REL: "PRED_POS_HORIZ_REL",
    M.EKF_PRED_POS_HORIZ_ABS: "PRED_POS_HORIZ_ABS",
    M.EKF_CONST_POS_MODE: "CONST_POS_MODE",
    M.EKF_UNINITIALIZED: "UNINITIALIZED",
    M.EKF_GPS_GLITCHING: "GPS_GLITCHING",
}


class Level(enum.IntEnum):
    """How a finding bears on the mission; higher is worse."""

    OK = 0
    WARN = 1
    FAIL = 2


@dataclass(frozen=True, slots=True)
class Finding:
    level: Level
    topic: str
    text: str

    def __str__(self) -> str:
        return f"{self.level.name:<4} {self.topic}: {self.text}"


@dataclass(frozen=True, slots=True)
class PreflightReport:
    """One line per finding; `level` is the worst of them."""

    vehicle_id: str
    findings: tuple[Finding, ...]

    @property
    def level(self) -> Level:
        return max((f.level for f in self.findings), default=Level.OK)

    @property
    def ok(self) -> bool:
        """No FAIL: the vehicle can fly the mission (perhaps not as planned)."""
        return self.level < Level.FAIL

    def topic(self, topic: str) -> Finding:
        """The finding of `topic`; KeyError if the report has none."""
        for finding in self.findings:
            if finding.topic == topic:
                return finding
        raise KeyError(topic)

    def lines(self) -> list[str]:
        return [str(f) for f in self.findings]

    def failures(self) -> list[Finding]:
        return [f for f in self.findings if f.level >= Level.FAIL]

    def __str__(self) -> str:
        return "\n".join([f"{self.vehicle_id}: pre-flight {self.level.name}", *self.lines()])


@dataclass(frozen=True, slots=True)
class MissionFacts:
    """What the plan assumes of one vehicle.

    `pack_voltage_v`: the pack's nominal voltage, to turn battery_j into mAh (None: the
    voltage the vehicle reports now, right for SITL's fixed 12.6 V pack, ~13 % high for a
    fully charged LiPo). `max_range_m`: the farthest the plan takes it from home, if known.
    """

    kind: Kind
    battery_j: float
    speed_mps: float
    cruise_alt_m: float = 30.0
    reserve_j: float = 0.0
    takeoff_time_s: float = 0.0
    landing_time_s: float = 0.0
    pack_voltage_v: float | None = None
    max_range_m: float | None = None

    @classmethod
    def from_fleet(
        cls,
        config: FleetConfig,
        vehicle_id: str,
        *,
        speed_mps: float | None = None,
        pack_voltage_v: float | None = None,
        max_range_m: float | None = None,
    ) -> MissionFacts:
        """The fleet file's vehicle; the plan's speed defaults to its max_speed_mps."""
        v = config.vehicle(vehicle_id)
        return cls(
            kind=v.type,
            battery_j=v.battery_j,
            speed_mps=v.max_speed_mps if speed_mps is None else speed_mps,
            cruise_alt_m=config.cruise_alt_m(v) if v.type == "uav" else 0.0,
            reserve_j=config.reserve_j(v),
            takeoff_time_s=config.rules.takeoff_time_s,
            landing_time_s=config.rules.landing_time_s,
            pack_voltage_v=pack_voltage_v,
            max_range_m=max_range_m,
        )


def preflight_params(kind: Kind) -> tuple[str, ...]:
    """The parameters `build_report` judges for a vehicle of `kind`."""
    return _COMMON + _KIND_PARAMS[kind]


def build_report(
    vehicle_id: str,
    telemetry: Telemetry,
    params: Params,
    facts: MissionFacts,
    texts: Sequence[StatusText] = (),
) -> PreflightReport:
    """The pre-flight report; `texts` (the vehicle's recent STATUSTEXT) name a failing check."""
    checks: list[Callable[[], Iterable[Finding]]] = [
        lambda: [_gps(telemetry)],
        lambda: [_ekf(telemetry)],
        lambda: [_prearm(telemetry, texts)],
        lambda: [_capacity(telemetry, params, facts)],
        lambda: [_battery_failsafe(params, facts)],
        lambda: [_gcs_failsafe(params)],
        lambda: [_fence(params, facts)],
        lambda: _speeds(params, facts),
    ]
    findings = tuple(f for check in checks for f in check())
    return PreflightReport(vehicle_id, findings)


# Readiness ------------------------------------------------------------------------------


def _gps(t: Telemetry) -> Finding:
    if t.gps_fix_type is None:
        return Finding(Level.WARN, "gps", "no GPS_RAW_INT yet: the fix is unknown")
    fix = _enum_name("GPS_FIX_TYPE", t.gps_fix_type)
    sats = "?" if t.satellites is None else str(t.satellites)
    if t.gps_fix_type < M.GPS_FIX_TYPE_3D_FIX:
        return Finding(
            Level.FAIL,
            "gps",
            f"{fix}, {sats} satellites: no 3D fix, so the autopilot refuses to arm in "
            "GUIDED/AUTO and cannot fly the mission",
        )
    if t.satellites is not None and t.satellites < MIN_SATELLITES:
        return Finding(Level.WARN, "gps", f"{fix} with {sats} satellites: the position may wander")
    return Finding(Level.OK, "gps", f"{fix}, {sats} satellites")


def _ekf(t: Telemetry) -> Finding:
    if t.ekf_flags is None:
        return Finding(Level.WARN, "ekf", "no EKF_STATUS_REPORT yet: the estimate is unknown")
    flags = t.ekf_flags
    lacking = ekf_flag_names(EKF_REQUIRED & ~flags)
    wrong = ekf_flag_names(EKF_FORBIDDEN & flags)
    if lacking or wrong:
        parts = ([f"lacking {'|'.join(lacking)}"] if lacking else []) + (
            [f"set {'|'.join(wrong)}"] if wrong else []
        )
        return Finding(
            Level.FAIL,
            "ekf",
            f"flags {flags:#x} ({', '.join(parts)}): no position estimate yet, so arming in "
            "GUIDED/AUTO is refused ('Need Position Estimate')",
        )
    return Finding(Level.OK, "ekf", f"flags {flags:#x}: attitude, velocity and position good")


def _prearm(t: Telemetry, texts: Sequence[StatusText]) -> Finding:
    if t.prearm_ok is None:
        return Finding(Level.WARN, "prearm", "pre-arm health not reported: GPS and EKF decide")
    if t.prearm_ok:
        return Finding(Level.OK, "prearm", "pre-arm checks pass")
    said = [s.text for s in texts if s.text.startswith(("PreArm:", "Arm:"))]
    why = f" (last said: {said[-1]!r})" if said else ""
    return Finding(
        Level.FAIL, "prearm", f"pre-arm checks failing: the autopilot will refuse to arm{why}"
    )


# Battery --------------------------------------------------------------------------------


def _capacity(t: Telemetry, params: Params, facts: MissionFacts) -> Finding:
    capacity = params.get("BATT_CAPACITY")
    if capacity is None:
        return Finding(Level.WARN, "battery capacity", "BATT_CAPACITY not readable")
    if capacity <= 0:
        return Finding(
            Level.FAIL,
            "battery capacity",
            "BATT_CAPACITY 0: the autopilot reports no remaining % and its mAh failsafes "
            "cannot fire",
        )
    volts = facts.pack_voltage_v or t.battery.voltage_v
    if not volts:
        return Finding(Level.WARN, "battery capacity", "no pack voltage to convert battery_j")
    expected = facts.battery_j / volts / 3.6  # E = mAh * 3.6 * V
    off = capacity / expected - 1.0
    said = (
        f"BATT_CAPACITY {capacity:.0f} mAh; the fleet's {facts.battery_j / 1000:.1f} kJ at "
        f"{volts:.1f} V is {expected:.0f} mAh"
    )
    if abs(off) <= CAPACITY_TOLERANCE:
        return Finding(Level.OK, "battery capacity", f"{said}: they agree")
    return Finding(
        Level.WARN,
        "battery capacity",
        f"{said} ({off:+.0%}): battery_remaining % and the autopilot's mAh failsafes disagree "
        "with the plan's energy (the bridge's own energy comes from energy_consumed)",
    )


def _battery_failsafe(params: Params, facts: MissionFacts) -> Finding:
    actions = _COPTER_BATT_ACTIONS if facts.kind == "uav" else _ROVER_BATT_ACTIONS
    stages = []
    for stage, act, mah, volt in (
        ("low", "BATT_FS_LOW_ACT", "BATT_LOW_MAH", "BATT_LOW_VOLT"),
        ("critical", "BATT_FS_CRT_ACT", "BATT_CRT_MAH", "BATT_CRT_VOLT"),
    ):
        action = int(params.get(act) or 0)
        at_mah, at_v = params.get(mah) or 0.0, params.get(volt) or 0.0
        if action != 0 and (at_mah > 0 or at_v > 0):
            stages.append((stage, actions.get(action, f"action {action}"), at_mah, at_v))
    if not stages:
        keeps = _AT_ZERO[facts.kind]
        return Finding(
            Level.WARN,
            "battery failsafe",
            f"no battery failsafe (BATT_FS_LOW_ACT {_num(params, 'BATT_FS_LOW_ACT')}, "
            f"BATT_LOW_MAH {_num(params, 'BATT_LOW_MAH')}, BATT_CRT_MAH "
            f"{_num(params, 'BATT_CRT_MAH')}): {keeps} — the bridge's reserve is the only guard",
        )
    capacity = params.get("BATT_CAPACITY") or 0.0
    described, early = [], False
    for name, what, at_mah, at_v in stages:
        where = [f"{at_mah:.0f} mAh left"] if at_mah > 0 else []
        where += [f"below {at_v:g} V"] if at_v > 0 else []
        described.append(f"{name}: {what} at {' or '.join(where)}")
        if at_mah > 0 and capacity > 0:
            early = early or at_mah / capacity > facts.reserve_j / facts.battery_j + 0.01
    text = "; ".join(described)
    if early:
        reserve = facts.reserve_j / facts.battery_j
        return Finding(
            Level.WARN,
            "battery failsafe",
            f"{text}: it fires above the plan's reserve ({reserve:.0%} of the pack), so a "
            "plan that spends its energy meets the failsafe first",
        )
    return Finding(Level.OK, "battery failsafe", text)


# Link loss and fence --------------------------------------------------------------------


def _gcs_failsafe(params: Params) -> Finding:
    enabled = params.get("FS_GCS_ENABLE")
    if enabled is None:
        return Finding(Level.WARN, "gcs failsafe", "FS_GCS_ENABLE not readable")
    if enabled == 0:
        return Finding(
            Level.WARN,
            "gcs failsafe",
            "FS_GCS_ENABLE 0: a vehicle that loses the bridge carries on alone (AUTO flies "
            "on, GUIDED holds where it is) — nothing brings it back but the bridge",
        )
    timeout = _num(params, "FS_GCS_TIMEOUT")
    return Finding(
        Level.OK,
        "gcs failsafe",
        f"FS_GCS_ENABLE {enabled:g}: it acts after FS_GCS_TIMEOUT {timeout} s without the "
        "bridge's HEARTBEAT (sent every second)",
    )


def _fence(params: Params, facts: MissionFacts) -> Finding:
    if not params.get("FENCE_ENABLE"):
        return Finding(Level.OK, "fence", "no fence: only the bridge keeps the vehicle in the area")
    kinds = int(params.get("FENCE_TYPE") or 0)
    radius, alt_max = params.get("FENCE_RADIUS"), params.get("FENCE_ALT_MAX")
    action = _num(params, "FENCE_ACTION")
    if kinds & 2 and radius and facts.max_range_m is not None and facts.max_range_m > radius:
        return Finding(
            Level.FAIL,
            "fence",
            f"circle fence FENCE_RADIUS {radius:g} m < the plan's {facts.max_range_m:.0f} m "
            f"from home: the vehicle breaches it and FENCE_ACTION {action} takes over",
        )
    if facts.kind == "uav" and kinds & 1 and alt_max and facts.cruise_alt_m > alt_max:
        return Finding(
            Level.FAIL,
            "fence",
            f"FENCE_ALT_MAX {alt_max:g} m < the plan's {facts.cruise_alt_m:g} m cruise altitude: "
            f"the vehicle breaches it and FENCE_ACTION {action} takes over",
        )
    unchecked = "circle radius" if kinds & 2 and facts.max_range_m is None else ""
    unchecked = "polygon" if kinds & 4 else unchecked
    if unchecked:
        return Finding(
            Level.WARN,
            "fence",
            f"fence on (FENCE_TYPE {kinds}): its {unchecked} is not checked against the plan; a "
            f"leg outside it ends in FENCE_ACTION {action}",
        )
    return Finding(Level.OK, "fence", f"fence on (FENCE_TYPE {kinds}): the plan stays inside")


# Speeds ---------------------------------------------------------------------------------


def _speeds(params: Params, facts: MissionFacts) -> list[Finding]:
    if facts.kind == "ugv":
        return [_rover_speed(params, facts)]
    return [_copter_speed(params, facts), *_copter_vertical(params, facts)]


def _copter_speed(params: Params, facts: MissionFacts) -> Finding:
    cms = params.get("WPNAV_SPEED")
    if cms is None:
        return Finding(Level.WARN, "speed", "WPNAV_SPEED not readable")
    speed = cms / 100.0
    if speed + 0.05 < facts.speed_mps:
        return Finding(
            Level.WARN,
            "speed",
            f"WPNAV_SPEED {speed:g} m/s < the plan's {facts.speed_mps:g} m/s: the vehicle cannot "
            "fly the plan's speed where no DO_CHANGE_SPEED raises it (GUIDED, RTL)",
        )
    return Finding(
        Level.OK, "speed", f"WPNAV_SPEED {speed:g} m/s ≥ the plan's {facts.speed_mps:g} m/s"
    )


def _copter_vertical(params: Params, facts: MissionFacts) -> list[Finding]:
    up, down, land = (params.get(n) for n in ("WPNAV_SPEED_UP", "WPNAV_SPEED_DN", "LAND_SPEED"))
    if not (up and down and land):
        return [Finding(Level.WARN, "climb and landing", "WPNAV_SPEED_UP/DN or LAND_SPEED unread")]
    alt = facts.cruise_alt_m
    high = params.get("LAND_SPEED_HIGH") or down  # 0: WPNAV_SPEED_DN
    climb_s = alt / (up / 100.0)
    # ArduCopter's LAND: LAND_SPEED_HIGH (or WPNAV_SPEED_DN) down to LAND_ALT_LOW, then LAND_SPEED.
    land_s = max(0.0, alt - LAND_ALT_LOW_M) / (high / 100.0) + min(alt, LAND_ALT_LOW_M) / (
        land / 100.0
    )
    return [
        _duration(
            "climb", f"to {alt:g} m at {up / 100:g} m/s", climb_s, facts.takeoff_time_s, "takeoff"
        ),
        _duration(
            "landing",
            f"from {alt:g} m at {high / 100:g} m/s, {land / 100:g} m/s below {LAND_ALT_LOW_M:g} m",
            land_s,
            facts.landing_time_s,
            "landing",
        ),
    ]


def _duration(topic: str, how: str, needs_s: float, plan_s: float, rule: str) -> Finding:
    text = f"{topic} {how} takes about {needs_s:.0f} s"
    if needs_s > plan_s + 1.0:
        return Finding(
            Level.WARN,
            topic,
            f"{text}; the plan counts {plan_s:g} s (rules.{rule}_time_s), so each one ends "
            "that much later than planned",
        )
    return Finding(Level.OK, topic, f"{text}, within the plan's {plan_s:g} s")


def _rover_speed(params: Params, facts: MissionFacts) -> Finding:
    wp, cruise = params.get("WP_SPEED"), params.get("CRUISE_SPEED")
    speed, name = (wp, "WP_SPEED") if wp else (cruise, "CRUISE_SPEED")
    if speed is None:
        return Finding(Level.WARN, "speed", "WP_SPEED and CRUISE_SPEED not readable")
    if speed + 0.05 < facts.speed_mps:
        return Finding(
            Level.WARN,
            "speed",
            f"{name} {speed:g} m/s < the plan's {facts.speed_mps:g} m/s: the vehicle cannot "
            "drive the plan's speed where no DO_CHANGE_SPEED raises it",
        )
    return Finding(Level.OK, "speed", f"{name} {speed:g} m/s ≥ the plan's {facts.speed_mps:g} m/s")


# Helpers --------------------------------------------------------------------------------


def ekf_flag_names(bits: int) -> list[str]:
    """The EKF_STATUS_FLAGS names of `bits`, lowest bit first."""
    return [name for bit, name in sorted(_EKF_NAMES.items()) if bits & bit]


def _enum_name(enum_name: str, value: int) -> str:
    entry = M.enums.get(enum_name, {}).get(value)
    return str(entry.name) if entry is not None else f"{enum_name} {value}"


def _num(params: Params, name: str) -> str:
    value = params.get(name)
    if value is None or math.isnan(value):
        return "?"
    return f"{value:g}"
