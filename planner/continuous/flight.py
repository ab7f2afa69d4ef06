"""The cost of one step of UAV flight in continuous time, and how it is flown.

The sampled system S_d charges a step of flight what its cheapest
implementation costs (`flight_energy`), and trajectory → plan and re-timing
implement the step the same way, so the discrete model never promises a
flight the continuous model cannot fly.
"""

from __future__ import annotations

from enum import Enum

from vehicle_models.specs import GroundRules, UavSpec

__all__ = ["FlightOption", "flight_energy"]


class FlightOption(Enum):
    """How a UAV implements one step of flight over distance d."""

    CRUISE = "cruise"  # constant speed d / gamma_d for the whole step
    DASH_HOVER = "dash_hover"  # max speed, then hover until the step ends
    DASH_LAND = "dash_land"  # max speed, then land and wait (0 W) until the step ends


def flight_energy(
    spec: UavSpec, rules: GroundRules, distance_m: float, step_s: float
) -> tuple[float, FlightOption]:
    """The cheapest way to cover `distance_m` within one step, and its energy (J).

    A step of flight also pays one landing and one take-off when the scenario
    charges for them: the discrete model cannot tell which step lands, so it
    over-approximates.
    """
    vmax = spec.max_speed_mps
    d = max(0.0, distance_m)
    dash_t = d / vmax
    # A flight that ends in the air lands at the start of the next (ground) step, whose
    # first instant already carries the landing energy; the take-off is paid by the ground
    # step it ends. Dashing and landing inside the step pays both.
    overhead = rules.landing_energy_j
    options = {
        FlightOption.CRUISE: spec.power.power_w(d / step_s) * step_s,
        FlightOption.DASH_HOVER: spec.power.power_w(vmax) * dash_t
        + spec.power.hover_w() * (step_s - dash_t),
    }
    if rules.off_pad_landing and dash_t + rules.landing_time_s + rules.takeoff_time_s <= step_s:
        options[FlightOption.DASH_LAND] = spec.power.power_w(vmax) * dash_t + rules.takeoff_energy_j
    best = min(options, key=lambda o: options[o])
    return options[best] + overhead, best
