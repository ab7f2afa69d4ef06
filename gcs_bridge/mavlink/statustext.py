"""STATUSTEXT decoded at the link boundary: what the autopilot says, as typed `StatusText`.

A STATUSTEXT carries at most 50 characters. Longer texts arrive in chunks
(MAVLink 2 extension fields): every chunk has the same non-zero `id`, `chunk_seq`
counts up from 0, and the last chunk is the first one shorter than 50
characters (a text of exactly 50·n characters ends with an empty chunk). A text
with `id` 0 is complete in one message. `StatusTextDecoder` joins chunks; a text
whose last chunk never comes (lost on the link) is given out as far as it got
when the next text starts or `stale_s` later, never held forever.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_bridge.mavlink.streams import Message

__all__ = ["Severity", "StatusText", "StatusTextDecoder"]

M = mavlink
CHUNK_LEN = 50  # STATUSTEXT.text is char[50]


class Severity(enum.IntEnum):
    """MAV_SEVERITY: lower is more severe."""

    EMERGENCY = M.MAV_SEVERITY_EMERGENCY
    ALERT = M.MAV_SEVERITY_ALERT
    CRITICAL = M.MAV_SEVERITY_CRITICAL
    ERROR = M.MAV_SEVERITY_ERROR
    WARNING = M.MAV_SEVERITY_WARNING
    NOTICE = M.MAV_SEVERITY_NOTICE
    INFO = M.MAV_SEVERITY_INFO
    DEBUG = M.MAV_SEVERITY_DEBUG


@dataclass(frozen=True, slots=True)
class StatusText:
    """One text from the vehicle; `t` is the event loop time its (last) chunk arrived."""

    severity: Severity
    text: str
    t: float
    component: int = M.MAV_COMP_ID_AUTOPILOT1

    @property
    def is_warning(self) -> bool:
        """WARNING or worse: what an autopilot says when it refuses or fails something."""
        return self.severity <= Severity.WARNING


@dataclass(slots=True)
class _Pending:
    severity: Severity
    component: int
    started: float
    chunks: dict[int, str] = field(default_factory=dict)

    def text(self) -> str:
        return "".join(self.chunks[k] for k in sorted(self.chunks))


def _severity(value: int) -> Severity:
    try:
        return Severity(value)
    except ValueError:
        return Severity.INFO


class StatusTextDecoder:
    """Joins chunked STATUSTEXT; `feed` returns the texts a message completes."""

    def __init__(self, stale_s: float = 2.0) -> None:
        self.stale_s = stale_s
        self._pending: dict[tuple[int, int], _Pending] = {}  # (component, id) -> chunks so far

    def feed(self, msg: Message, t: float) -> list[StatusText]:
        """The texts complete after `msg` (a STATUSTEXT) arrived at `t`; usually 0 or 1."""
        out = self._flush(lambda key, p: t - p.started > self.stale_s)
        component = msg.get_srcComponent()
        severity = _severity(msg.severity)
        text = str(msg.text).rstrip("\x00")
        text_id = int(getattr(msg, "id", 0) or 0)
        if text_id == 0:
            out.append(StatusText(severity, text, t, component))
            return out
        key = (component, text_id)
        # A new id from this component: its earlier text lost its last chunk.
        out += self._flush(lambda k, p: k[0] == component and k != key)
        pending = self._pending.setdefault(key, _Pending(severity, component, t))
        pending.chunks[int(getattr(msg, "chunk_seq", 0) or 0)] = text
        if len(text) < CHUNK_LEN:
            del self._pending[key]
            out.append(StatusText(pending.severity, pending.text(), t, component))
        return out

    def _flush(self, which: Callable[[tuple[int, int], _Pending], bool]) -> list[StatusText]:
        done = [k for k, p in self._pending.items() if which(k, p)]
        out = []
        for key in done:
            p = self._pending.pop(key)
            out.append(StatusText(p.severity, p.text(), p.started, p.component))
        return out
