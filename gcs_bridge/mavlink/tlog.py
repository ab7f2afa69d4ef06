"""Telemetry logs in the MAVProxy / QGroundControl `.tlog` format.

A tlog is the raw MAVLink packets of a link, sent and received, each preceded
by its arrival time as an 8-byte big-endian count of microseconds since the
UNIX epoch. `pymavlink.mavutil.mavlink_connection("flight.tlog")` replays it,
as do MAVExplorer and QGroundControl.

Writes go to a buffered file: a packet costs a memory copy, and the buffer
reaches the OS page cache in 64 KiB writes that do not wait for the disk, so
logging from the event loop does not stall it.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import BinaryIO

__all__ = ["TlogWriter"]

_STAMP = struct.Struct(">Q")
_BUFFER = 1 << 16


class TlogWriter:
    """Appends timestamped packets to a tlog file; a context manager that closes it.

    `clock` returns UNIX seconds (inject one for reproducible logs).
    """

    def __init__(self, path: str | Path, *, clock: Callable[[], float] = time.time) -> None:
        self.path = Path(path)
        self._clock = clock
        self._file: BinaryIO | None = None
        self.packets = 0

    def open(self) -> TlogWriter:
        if self._file is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "ab", buffering=_BUFFER)  # noqa: SIM115 (closed in close())
        return self

    def write(self, packet: bytes, at: float | None = None) -> None:
        """Record one MAVLink packet, stamped `at` (UNIX seconds; default: now)."""
        if self._file is None:
            raise ValueError(f"{self.path}: tlog is not open")
        stamp = self._clock() if at is None else at
        self._file.write(_STAMP.pack(int(stamp * 1e6)) + packet)
        self.packets += 1

    def flush(self) -> None:
        if self._file is not None:
            self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    @property
    def closed(self) -> bool:
        return self._file is None

    def __enter__(self) -> TlogWriter:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
