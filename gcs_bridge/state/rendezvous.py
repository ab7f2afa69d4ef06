"""Where each UGV is parked for its UAVs, which holds it has passed, and who gave up on whom.

Written by the UGV executors (a hold reached, a hold released, a new mission);
read by the UAV executors, which take off from or land on a UGV only while it
is parked for them, and by the replanning loop, which adopts no plan while a
UGV waits for a landing.

A rendezvous is one record both sides read. When either side gives up on it
(a UAV whose UGV does not come, a UGV whose UAV stays on the ground elsewhere
past its patience) it says so here (`abandon`), for the plan version both
follow; the other side then stops waiting at once, whatever either believes
about the plan, and the giver-up asks for a new plan. No rendezvous waits on
a side that has left it.
"""

from __future__ import annotations

from typing import Literal

from gcs_bridge.missions.items import Hold
from gcs_bridge.state.telemetry import FleetTelemetry
from gcs_bridge.state.waiting import Waiter

__all__ = ["Parked", "RendezvousBoard"]

Parked = Hold | Literal["end"] | None  # at a hold, at the end of its mission, or driving


class RendezvousBoard:
    """Each UGV's parking state and passed holds (one event loop; no locks)."""

    def __init__(self, telemetry: FleetTelemetry, waiter: Waiter) -> None:
        self.telemetry = telemetry
        self.waiter = waiter
        self.parked: dict[str, Parked] = {}
        self.released: dict[str, set[int]] = {}  # UGV -> seqs of the holds of its mission passed
        self._abandoned: set[tuple[int, str, str]] = set()  # (plan version, UGV, UAV)

    def park(self, ugv: str, where: Parked) -> None:
        self.parked[ugv] = where
        self.waiter.poke()

    def new_mission(self, ugv: str) -> None:
        """A UGV starts a new mission: none of its holds passed yet."""
        self.released[ugv] = set()

    def release(self, ugv: str, seq: int) -> None:
        self.released.setdefault(ugv, set()).add(seq)
        self.waiter.poke()

    def passed(self, ugv: str) -> set[int]:
        return self.released.get(ugv, set())

    def abandon(self, version: int, ugv: str, uav: str) -> None:
        """Under plan `version`, `uav` and `ugv` no longer meet: neither waits for the other."""
        self._abandoned.add((version, ugv, uav))
        self.waiter.poke()

    def abandoned(self, version: int, ugv: str, uav: str) -> bool:
        return (version, ugv, uav) in self._abandoned

    def parked_for(self, ugv: str, uav: str) -> bool:
        """The UGV stands still at a hold that lets `uav` take off (or at its mission's end)."""
        parked = self.parked.get(ugv)
        if parked == "end":
            return self.telemetry.still(ugv)
        return isinstance(parked, Hold) and uav in parked.departing and self.telemetry.still(ugv)

    def parked_for_landing(self, ugv: str, uav: str) -> bool:
        """The UGV stands still at a hold where `uav` is to land on it (or at its mission's end)."""
        parked = self.parked.get(ugv)
        if parked == "end":
            return self.telemetry.still(ugv)
        return isinstance(parked, Hold) and uav in parked.landing and self.telemetry.still(ugv)
