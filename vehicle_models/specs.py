"""Vehicle specifications (paper, Section "Running Example") and energy integration."""

from __future__ import annotations

from dataclasses import dataclass, field

from vehicle_models.power import ChargeCurve, UavPowerCurve, UgvPowerCurve

__all__ = [
    "PAPER_UAV",
    "PAPER_UGV",
    "GroundRules",
    "UavSpec",
    "UgvSpec",
]


@dataclass(frozen=True, slots=True)
class UavSpec:
    """A UAV: battery, speed limit, power and charging curves (SI units)."""

    capacity_j: float = 287_700.0
    max_speed_mps: float = 16.0
    power: UavPowerCurve = field(default_factory=UavPowerCurve)
    charge: ChargeCurve = field(default_factory=ChargeCurve)

    def move_energy(self, speed_mps: float, duration_s: float) -> float:
        """Energy of a constant-speed leg: Pe_a(v) * dt."""
        return self.power.power_w(speed_mps) * duration_s

    def hover_energy(self, duration_s: float) -> float:
        """Energy to hold position in the air: Pe_a(0) * dt."""
        return self.power.hover_w() * duration_s

    def charged(self, energy_j: float, duration_s: float) -> float:
        """Energy after charging for `duration_s` (Eq. aircharge integrated exactly)."""
        if energy_j >= self.capacity_j:
            return energy_j  # nothing to add; never lowered
        return min(self.capacity_j, self.charge.energy_after(energy_j, duration_s))

    def time_to_charge(self, from_j: float, to_j: float) -> float:
        return self.charge.time_to_charge(from_j, to_j)

    def range_m(self, speed_mps: float | None = None) -> float:
        v = self.max_speed_mps if speed_mps is None else speed_mps
        return self.capacity_j / self.power.power_w(v) * v


@dataclass(frozen=True, slots=True)
class UgvSpec:
    """A UGV: battery, speed limit, power curve and the UAV pads it carries."""

    capacity_j: float = 25_010_000.0
    max_speed_mps: float = 4.5
    pads: int = 2
    power: UgvPowerCurve = field(default_factory=UgvPowerCurve)

    def move_energy(self, speed_mps: float, duration_s: float) -> float:
        """Energy over `duration_s` at constant speed (Pe_g(0) = idle power at rest)."""
        return self.power.power_w(speed_mps) * duration_s

    def range_m(self, speed_mps: float | None = None) -> float:
        v = self.max_speed_mps if speed_mps is None else speed_mps
        return self.capacity_j / self.power.power_w(v) * v


@dataclass(frozen=True, slots=True)
class GroundRules:
    """Realism knobs from the ARL scenario; the defaults are the paper's (all off).

    A landing takes `landing_time_s` and `landing_energy_j` at the start of a
    ground segment and a take-off `takeoff_time_s` / `takeoff_energy_j` at its
    end; neither charges. The UGV spends `ugv_charge_efficiency` J per J it
    delivers to a docked UAV. Without `ugv_carries_uavs` a UGV never moves while a UAV
    is docked on it (ArduPilot SITL: a copter stays where it landed when the rover drives
    on).
    """

    landing_time_s: float = 0.0
    landing_energy_j: float = 0.0
    takeoff_time_s: float = 0.0
    takeoff_energy_j: float = 0.0
    ugv_charge_efficiency: float = 1.0
    off_pad_landing: bool = True
    ugv_max_speed_docking_mps: float | None = None
    ugv_max_speed_charging_mps: float | None = None
    single_pad_operations: bool = False
    ugv_carries_uavs: bool = True


PAPER_UAV = UavSpec()
PAPER_UGV = UgvSpec()
