"""What happened: the event log (log, MQTT, the operator view), counters, vehicle activities.

Events go to one place (`EventLog.event`): the log, the publisher and the
view's list of recent events. `Activity` is what each vehicle is doing, in the
operator's words ("flying", "waiting for ugv1"), written by its executor.
"""

from __future__ import annotations

import collections
import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from gcs_bridge.state.waiting import Waiter

__all__ = ["Activity", "Counters", "EventLog", "EventSink"]

log = logging.getLogger(__name__)

RECENT_EVENTS = 10


class EventSink(Protocol):
    """Where events are published besides the log (the MQTT publisher)."""

    def event(self, kind: str, **fields: Any) -> None: ...


@dataclass
class Counters:
    """What summary.json reports besides the record itself."""

    replans: int = 0
    adopted: int = 0
    uploads: int = 0
    retries: int = 0
    link_losses: int = 0


class EventLog:
    """Events with their mission time; the last few kept for the operator view, and every one
    handed to `journal` (the records' events.jsonl) if there is one."""

    def __init__(
        self,
        sink: EventSink,
        now: Callable[[], float | None],
        journal: Callable[[dict[str, Any]], None] | None = None,
    ) -> None:
        self.sink = sink
        self.now = now  # mission time, or None before the mission clock starts
        self.journal = journal
        self.recent: collections.deque[str] = collections.deque(maxlen=RECENT_EVENTS)

    def event(self, kind: str, **fields: Any) -> None:
        text = " ".join(f"{k}={v}" for k, v in fields.items())
        t = self.now() or 0.0
        self.recent.append(f"{t / 60:6.1f} min  {kind} {text}")
        log.info("%s %s", kind, text)
        self.sink.event(kind, **fields)
        if self.journal is not None:
            self.journal({"mission_time_s": round(t, 2), "kind": kind, **fields})


@dataclass
class _Doing:
    phase: str = "ground"
    leg: str = "-"


class Activity:
    """What each vehicle is doing (its phase) and which leg it flies, per its executor."""

    def __init__(self, vehicle_ids: list[str], waiter: Waiter) -> None:
        self.waiter = waiter
        self._doing = {vid: _Doing() for vid in vehicle_ids}

    def set(self, vehicle_id: str, phase: str, leg: str | None = None) -> None:
        doing = self._doing[vehicle_id]
        doing.phase = phase
        if leg is not None:
            doing.leg = leg
        self.waiter.poke()

    def phase(self, vehicle_id: str) -> str:
        return self._doing[vehicle_id].phase

    def leg(self, vehicle_id: str) -> str:
        return self._doing[vehicle_id].leg
