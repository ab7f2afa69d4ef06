"""Pure physics of the paper's vehicles: power curves, charging, energy integration.

Nothing here imports the rest of the project; the planner, the mock vehicles
and the bridge all depend on these models, and the continuous model defined
here is the authority on feasibility.
"""

from vehicle_models.power import ChargeCurve, UavPowerCurve, UgvPowerCurve
from vehicle_models.specs import PAPER_UAV, PAPER_UGV, GroundRules, UavSpec, UgvSpec

__all__ = [
    "PAPER_UAV",
    "PAPER_UGV",
    "ChargeCurve",
    "GroundRules",
    "UavPowerCurve",
    "UavSpec",
    "UgvPowerCurve",
    "UgvSpec",
]
