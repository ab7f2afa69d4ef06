"""Energy and speed watched in flight, and each vehicle's planning model corrected from them.

The planner's power curves are the paper's; the airframe flying is not: a stock
ArduCopter quad flies 10 m/s where 16 were commanded, at 1.85 times the paper's
Pe_a(10). Over every stretch of flight between two battery reports the watch
adds what the battery lost and what the model says a vehicle at that ground
speed would have spent (Eq. airpower, Eq. gndpower); their ratio, over the whole
run, is the vehicle's power factor. A vehicle that, commanded faster, keeps
flying slower shows its reachable speed. Both are bounded (`FACTOR_BOUNDS`,
`MIN_SPEED_MPS`) and applied only after enough flight (`MIN_FLIGHT_S`), so one
gust does not rewrite the model; the corrected model is what every replan and
the final check of the executed record use, so plans fit the airframe flown.

Written by `LiveState.update` (every snapshot) and by the UAV executors (the
speed they commanded); read by the replanning loop, the executors' energy
gate in flight, the live view and summary.json.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

from planner.model.problem import Agent, PlanningModel, UavAgent

__all__ = [
    "DEADBAND",
    "FACTOR_BOUNDS",
    "MIN_FLIGHT_S",
    "Correction",
    "EnergyWatch",
    "corrected_model",
]

FACTOR_BOUNDS = (0.25, 4.0)  # a power factor outside these is a sensor fault, not an airframe
# A factor this close to 1 is the model's own accuracy (and the mock's rounding), which the
# live planner's execution margin covers: the model is kept as it is.
DEADBAND = 0.05
MIN_FLIGHT_S = 60.0  # seconds of moving flight (or driving) before a correction applies
FORECAST_S = 20.0  # seconds of moving flight before in-flight forecasts use the measured factor
MIN_SPEED_MPS = 1.0  # below this a vehicle hovers or waits: the stretch says nothing of speed
SLOW_SHARE = 0.95  # flying under this share of the commanded speed is not reaching it
MAX_GAP_S = 5.0  # battery reports further apart than this (a lost link) are not paired


@dataclass(frozen=True, slots=True)
class Correction:
    """A vehicle's measured deviation from the planning model."""

    power_factor: float  # measured energy / modelled energy, bounded
    max_speed_mps: float | None  # the fastest it was seen to fly when commanded faster
    measured_s: float  # moving time the factor is measured over

    def to_json(self) -> dict[str, float | None]:
        speed = None if self.max_speed_mps is None else round(self.max_speed_mps, 2)
        return {
            "power_factor": round(self.power_factor, 3),
            "max_speed_mps": speed,
            "measured_s": round(self.measured_s, 1),
        }


@dataclass
class _Track:
    last_t: float | None = None
    last_e: float | None = None
    speeds: list[float] | None = None  # ground speeds since the last battery report
    measured_j: float = 0.0
    modelled_j: float = 0.0
    moving_s: float = 0.0
    commanded_mps: float | None = None
    slow_s: float = 0.0  # seconds flown under SLOW_SHARE of the commanded speed
    fastest_mps: float = 0.0  # the fastest stretch flown while commanded a speed
    top_commanded_mps: float = 0.0  # the fastest speed it was commanded


class EnergyWatch:
    """Per vehicle: energy lost in flight against the model, and the speed reached."""

    def __init__(self, model: PlanningModel) -> None:
        self.model = model
        self._tracks: dict[str, _Track] = {a.id: _Track() for a in model.agents}

    def commanded(self, vehicle_id: str, speed_mps: float | None) -> None:
        """The speed the vehicle was told to fly (None: none, on the ground)."""
        self._tracks[vehicle_id].commanded_mps = speed_mps

    def observe(
        self,
        vehicle_id: str,
        t: float,
        speed_mps: float,
        moving: bool,
        battery_j: float | None = None,
    ) -> None:
        """One snapshot at mission time `t`; `moving`: it flies or drives on its own power (not
        on a pad; a UGV with no UAV docked on it, whose charge its battery pays);
        `battery_j`: the energy of a battery report new with this snapshot, else None."""
        track = self._tracks[vehicle_id]
        if track.speeds is not None and moving:
            track.speeds.append(speed_mps)
        if battery_j is not None:
            self._close(vehicle_id, track, t, battery_j, moving)

    def _close(self, vid: str, track: _Track, t: float, energy_j: float, moving: bool) -> None:
        speeds = track.speeds or []
        if track.last_t is not None and track.last_e is not None and speeds:
            dt = t - track.last_t
            v = sum(speeds) / len(speeds)
            if 0.0 < dt <= MAX_GAP_S and v >= MIN_SPEED_MPS and track.last_e >= energy_j:
                track.measured_j += track.last_e - energy_j
                track.modelled_j += _power_w(self.model.agent(vid), v) * dt
                track.moving_s += dt
                self._speed(track, v, dt)
        track.last_t, track.last_e = t, energy_j
        track.speeds = [] if moving else None

    @staticmethod
    def _speed(track: _Track, v: float, dt: float) -> None:
        if track.commanded_mps is None:
            return
        track.fastest_mps = max(track.fastest_mps, v)
        track.top_commanded_mps = max(track.top_commanded_mps, track.commanded_mps)
        if v < SLOW_SHARE * track.commanded_mps:
            track.slow_s += dt

    def power_factor(self, vehicle_id: str) -> float:
        """For forecasts in flight: the measured factor once `FORECAST_S` of flight say it,
        never below 1 (a forecast does not count on the airframe being thriftier)."""
        track = self._tracks[vehicle_id]
        if track.moving_s < FORECAST_S or track.modelled_j <= 0.0:
            return 1.0
        return min(FACTOR_BOUNDS[1], max(1.0, track.measured_j / track.modelled_j))

    def correction(self, vehicle_id: str) -> Correction | None:
        """The vehicle's correction, once it has flown `MIN_FLIGHT_S`; None before."""
        track = self._tracks[vehicle_id]
        if track.moving_s < MIN_FLIGHT_S or track.modelled_j <= 0.0:
            return None
        low, high = FACTOR_BOUNDS
        factor = min(high, max(low, track.measured_j / track.modelled_j))
        if abs(factor - 1.0) <= DEADBAND:
            factor = 1.0
        # Slow stretches (speeding up, turning, a headwind) say nothing of the top speed while
        # it reaches the commanded speed elsewhere: only a vehicle that never does is capped.
        never = track.fastest_mps < SLOW_SHARE * track.top_commanded_mps
        reach = track.fastest_mps if never and track.slow_s >= MIN_FLIGHT_S / 2 else None
        if factor == 1.0 and reach is None:
            return None
        return Correction(factor, reach, track.moving_s)

    def corrections(self) -> dict[str, Correction]:
        return {vid: c for vid in self._tracks if (c := self.correction(vid)) is not None}

    def corrected(self, model: PlanningModel) -> PlanningModel:
        """`model` with each vehicle's correction applied (`corrected_model`)."""
        return corrected_model(model, self.corrections())


def corrected_model(model: PlanningModel, corrections: Mapping[str, Correction]) -> PlanningModel:
    """`model` with each vehicle's power curve scaled by its factor and its top speed lowered
    to what it was seen to reach (never raised above the fleet file's)."""
    if not corrections:
        return model
    agents = tuple(
        _corrected(a, corrections[a.id]) if a.id in corrections else a for a in model.agents
    )
    return replace(model, agents=agents)


def _power_w(agent: Agent, speed_mps: float) -> float:
    return agent.spec.power.power_w(speed_mps)


def _corrected(agent: Agent, c: Correction) -> Agent:
    speed = agent.spec.max_speed_mps
    if c.max_speed_mps is not None:
        speed = min(speed, max(MIN_SPEED_MPS, c.max_speed_mps))
    if isinstance(agent, UavAgent):
        power = replace(agent.spec.power, factor=agent.spec.power.factor * c.power_factor)
        return replace(agent, spec=replace(agent.spec, power=power, max_speed_mps=speed))
    ugv_power = replace(
        agent.spec.power,
        factor=agent.spec.power.factor * c.power_factor,
        idle_w=agent.spec.power.idle_w * c.power_factor,
    )
    return replace(agent, spec=replace(agent.spec, power=ugv_power, max_speed_mps=speed))
