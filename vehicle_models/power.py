"""Power and charging curves of the paper's vehicles, in SI units.

Eq. (gndpower): UGV power  Pe_g(v) = 200 W at rest, 1.05 (464.8 v + 356.3) W moving.
Eq. (airpower): UAV power  Pe_a(v) = 1.05 (0.0461 v^3 - 0.5834 v^2 - 1.8761 v + 229.6) W.
Eq. (aircharge): UAV charging power, E in kJ:
    310.8 W for E <= 270.4, 17.965 (287.7 - E) W for 270.4 <= E <= 287.7.

The curves are dataclasses so that a fleet file can describe another vehicle;
the defaults are the paper's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["ChargeCurve", "UavPowerCurve", "UgvPowerCurve"]


@dataclass(frozen=True, slots=True)
class UavPowerCurve:
    """Eq. (airpower): a cubic in airspeed times a margin factor, in W."""

    c3: float = 0.0461
    c2: float = -0.5834
    c1: float = -1.8761
    c0: float = 229.6
    factor: float = 1.05

    def power_w(self, speed_mps: float) -> float:
        v = speed_mps
        return self.factor * (((self.c3 * v + self.c2) * v + self.c1) * v + self.c0)

    def hover_w(self) -> float:
        """Pe_a(0): a UAV holding position in the air."""
        return self.power_w(0.0)

    def max_power_w(self, max_speed_mps: float) -> float:
        """The largest power over [0, max_speed]: an upper bound for any constant-speed leg."""
        candidates = [0.0, max_speed_mps]
        # Stationary points of the cubic: 3 c3 v^2 + 2 c2 v + c1 = 0.
        a, b, c = 3 * self.c3, 2 * self.c2, self.c1
        disc = b * b - 4 * a * c
        if a != 0 and disc >= 0:
            for root in ((-b - math.sqrt(disc)) / (2 * a), (-b + math.sqrt(disc)) / (2 * a)):
                if 0.0 < root < max_speed_mps:
                    candidates.append(root)
        return max(self.power_w(v) for v in candidates)


@dataclass(frozen=True, slots=True)
class UgvPowerCurve:
    """Eq. (gndpower): idle power at rest, affine in speed when moving, in W."""

    idle_w: float = 200.0
    slope: float = 464.8
    offset: float = 356.3
    factor: float = 1.05

    def power_w(self, speed_mps: float) -> float:
        if speed_mps <= 0.0:
            return self.idle_w
        return self.factor * (self.slope * speed_mps + self.offset)


@dataclass(frozen=True, slots=True)
class ChargeCurve:
    """Eq. (aircharge): constant power up to the knee, then an exponential tail.

    Above the knee the power is k (capacity - E) with k = power / (capacity - knee),
    which is the paper's 17.965 W/kJ for the paper's battery: the energy then
    approaches the capacity as capacity - (capacity - E0) exp(-k t) and never
    quite reaches it.
    """

    power_w: float = 310.8
    knee_j: float = 270_400.0
    capacity_j: float = 287_700.0

    @property
    def tail_rate_per_s(self) -> float:
        return self.power_w / (self.capacity_j - self.knee_j)

    def charge_power_w(self, energy_j: float) -> float:
        if energy_j <= self.knee_j:
            return self.power_w
        return max(0.0, self.tail_rate_per_s * (self.capacity_j - energy_j))

    def energy_after(self, energy_j: float, duration_s: float) -> float:
        """Exact integral of dE/dt = Pe_chg(E) over `duration_s` from `energy_j`."""
        if duration_s <= 0.0:
            return energy_j
        e = energy_j
        if e < self.knee_j:
            to_knee = (self.knee_j - e) / self.power_w
            if duration_s <= to_knee:
                return e + self.power_w * duration_s
            duration_s -= to_knee
            e = self.knee_j
        if e >= self.capacity_j:
            return e
        return self.capacity_j - (self.capacity_j - e) * math.exp(
            -self.tail_rate_per_s * duration_s
        )

    def time_to_charge(self, from_j: float, to_j: float) -> float:
        """Seconds to charge from `from_j` to `to_j`; inf if `to_j` is at or above capacity."""
        if to_j <= from_j:
            return 0.0
        if to_j >= self.capacity_j:
            return math.inf
        t = 0.0
        e = from_j
        if e < self.knee_j:
            upto = min(to_j, self.knee_j)
            t += (upto - e) / self.power_w
            e = upto
        if to_j > e:
            t += math.log((self.capacity_j - e) / (self.capacity_j - to_j)) / self.tail_rate_per_s
        return t
