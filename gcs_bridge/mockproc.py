"""Start the built-in mock vehicles (`sitl-mock`) as a child process.

The bridge runs `python -m sitl_mock.cli --fleet F --speedup N --base-port 0`
(free loopback ports, so it never collides with a SITL or another run),
reads the vehicles' addresses from the lines the mock prints at startup
(`sitl-mock: uav1 sysid 1 (ArduCopter) on tcp:127.0.0.1:PORT`), and stops it
with SIGTERM when the run ends. A child process rather than an in-process
`MockFleet`: the mock's clock then never shares an event loop (or a GIL) with
the bridge, just like a real autopilot.
"""

from __future__ import annotations

import asyncio
import contextlib
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType

__all__ = ["MockProcess", "MockStartError", "parse_startup_line", "terminate"]

_LINE = re.compile(
    r"^sitl-mock: (?P<id>\S+) sysid (?P<sysid>\d+) \((?P<kind>\w+)\) on (?P<conn>\S+)$"
)
_SERVING = "sitl-mock: serving"


class MockStartError(RuntimeError):
    """sitl-mock did not come up; the message carries what it said."""


def parse_startup_line(line: str) -> tuple[str, str] | None:
    """(vehicle id, connection string) of a startup line, or None for any other line."""
    m = _LINE.match(line.strip())
    return (m["id"], m["conn"]) if m else None


class MockProcess:
    """`sitl-mock` serving a fleet file; `connections` maps vehicle id -> tcp:127.0.0.1:PORT.

    `log_path` receives the mock's stderr. Start-up waits at most `timeout` seconds.
    """

    def __init__(
        self,
        fleet_path: Path,
        *,
        speedup: float,
        loss: float = 0.0,
        latency_ms: float = 0.0,
        extra_args: Sequence[str] = (),
        log_path: Path | None = None,
        timeout: float = 30.0,
    ) -> None:
        self.args = [
            sys.executable,
            "-m",
            "sitl_mock.cli",
            "--fleet",
            str(fleet_path),
            "--speedup",
            repr(float(speedup)),
            "--base-port",
            "0",
            "--loss",
            repr(float(loss)),
            "--latency-ms",
            repr(float(latency_ms)),
            *extra_args,
        ]
        self.log_path = log_path
        self.timeout = timeout
        self.connections: dict[str, str] = {}
        self._proc: asyncio.subprocess.Process | None = None
        self._drain: asyncio.Task[None] | None = None

    async def __aenter__(self) -> MockProcess:
        log = self.log_path.open("ab") if self.log_path is not None else None
        try:
            self._proc = await asyncio.create_subprocess_exec(
                *self.args,
                stdin=asyncio.subprocess.DEVNULL,
                stdout=asyncio.subprocess.PIPE,
                stderr=log if log is not None else asyncio.subprocess.DEVNULL,
            )
        finally:
            if log is not None:
                log.close()
        try:
            async with asyncio.timeout(self.timeout):
                await self._read_startup()
        except BaseException as exc:
            await self._stop()
            if isinstance(exc, TimeoutError):
                raise MockStartError(f"sitl-mock did not start within {self.timeout:g} s") from exc
            raise
        self._drain = asyncio.create_task(self._discard_output(), name="sitl-mock-stdout")
        return self

    async def _read_startup(self) -> None:
        proc = self._proc
        if proc is None or proc.stdout is None:
            raise MockStartError("sitl-mock: no process")
        said: list[str] = []
        while True:
            raw = await proc.stdout.readline()
            if not raw:
                code = await proc.wait()
                detail = "; ".join(said[-3:]) or self._log_tail()
                raise MockStartError(f"sitl-mock exited with {code}: {detail}")
            line = raw.decode(errors="replace").rstrip()
            said.append(line)
            found = parse_startup_line(line)
            if found is not None:
                self.connections[found[0]] = found[1]
            elif line.startswith(_SERVING):
                return

    def _log_tail(self) -> str:
        if self.log_path is None or not self.log_path.exists():
            return "no output"
        lines = self.log_path.read_text(errors="replace").strip().splitlines()
        return lines[-1] if lines else "no output"

    async def _discard_output(self) -> None:
        proc = self._proc
        if proc is not None and proc.stdout is not None:
            while await proc.stdout.readline():
                pass

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self._stop()

    async def _stop(self) -> None:
        proc, self._proc = self._proc, None
        if proc is not None:
            await terminate(proc)
        if self._drain is not None:
            self._drain.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._drain
            self._drain = None


async def terminate(proc: asyncio.subprocess.Process, grace_s: float = 10.0) -> None:
    """SIGTERM a child (sitl-mock and SITL exit cleanly on it), SIGKILL it after `grace_s`."""
    if proc.returncode is not None:
        return
    with contextlib.suppress(ProcessLookupError):
        proc.terminate()
    try:
        async with asyncio.timeout(grace_s):
            await proc.wait()
    except TimeoutError:
        with contextlib.suppress(ProcessLookupError):
            proc.kill()
        await proc.wait()
