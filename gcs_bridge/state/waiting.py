"""Waiting on the live state: every change wakes the waiters, who re-check their predicate.

Executors and the replanning loop never poll: they `await waiter.until(predicate)`,
which re-checks the predicate whenever a telemetry snapshot arrives or some part
of the live state changes (`poke`). Timeouts are given in vehicle seconds and
turned into wall seconds with the speedup, so a wait means the same at any time
acceleration.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable

__all__ = ["MIN_WALL_TIMEOUT_S", "Waiter"]

MIN_WALL_TIMEOUT_S = 3.0


class Waiter:
    """Wakes every `until` when the live state changes (one event loop; no locks)."""

    def __init__(self, speedup: float) -> None:
        self.speedup = speedup
        self._wake = asyncio.Event()

    def poke(self) -> None:
        """Wake every waiter to re-check its predicate."""
        wake, self._wake = self._wake, asyncio.Event()
        wake.set()

    async def until(self, predicate: Callable[[], bool], timeout_s: float | None = None) -> None:
        """Return once `predicate()` holds; TimeoutError after `timeout_s` vehicle seconds."""
        async with asyncio.timeout(None if timeout_s is None else self.wall(timeout_s)):
            while not predicate():
                await self._wake.wait()

    def wall(self, vehicle_s: float) -> float:
        """A wall-clock timeout for a wait of `vehicle_s` vehicle seconds (with slack)."""
        return max(MIN_WALL_TIMEOUT_S, 2.0 * vehicle_s / self.speedup)
