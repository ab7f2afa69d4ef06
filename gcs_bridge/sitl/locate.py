"""Where the ArduPilot SITL binaries are: an explicit folder, the environment, or beside us.

The folder is the one `/work/shared/ardupilot-sitl/README.md` describes:
`bin/arducopter`, `bin/ardurover` (executable) and `params/` with ArduPilot's
own SITL defaults. A folder the user named (argument or `GCS_BRIDGE_ARDUPILOT`)
that does not look like that is an error saying what is missing; only the
default location may silently be absent.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

from gcs_bridge.sitl.errors import ArdupilotNotFound

__all__ = ["ENV_VAR", "HOW_TO_POINT", "default_location", "find_ardupilot", "validate_ardupilot"]

ENV_VAR = "GCS_BRIDGE_ARDUPILOT"
HOW_TO_POINT = (
    f"pass --ardupilot DIR or set {ENV_VAR} to a folder with bin/arducopter, bin/ardurover "
    "and params/ (e.g. ../shared/ardupilot-sitl beside the checkout)"
)
_EXECUTABLES = ("bin/arducopter", "bin/ardurover")
_FILES = ("params/copter.parm", "params/rover.parm")


def default_location() -> Path:
    """`../shared/ardupilot-sitl` beside the repository root (this file is gcs_bridge/sitl/)."""
    return Path(__file__).resolve().parents[2].parent / "shared" / "ardupilot-sitl"


def _problem(root: Path) -> str | None:
    """What makes `root` unusable as a SITL folder, or None when it is usable."""
    if not root.is_dir():
        return "no such folder"
    for name in _EXECUTABLES:
        path = root / name
        if not (path.is_file() and os.access(path, os.X_OK)):
            return f"{name} is missing or not executable"
    for name in _FILES:
        if not (root / name).is_file():
            return f"{name} is missing"
    return None


def validate_ardupilot(root: Path, source: str = "--ardupilot") -> Path:
    """`root` resolved, or `ArdupilotNotFound` naming `source` and what is missing."""
    problem = _problem(root)
    if problem is not None:
        raise ArdupilotNotFound(f"{source} {root}: {problem}")
    return root.resolve()


def find_ardupilot(
    explicit: Path | None = None, *, environ: Mapping[str, str] | None = None
) -> Path | None:
    """The SITL folder: `explicit`, else `$GCS_BRIDGE_ARDUPILOT`, else the default location.

    A wrong `explicit` or environment value raises `ArdupilotNotFound`; a default
    location that is absent or incomplete gives None.
    """
    if explicit is not None:
        return validate_ardupilot(explicit)
    env = os.environ if environ is None else environ
    named = env.get(ENV_VAR, "").strip()
    if named:
        return validate_ardupilot(Path(named), ENV_VAR)
    fallback = default_location()
    return fallback.resolve() if _problem(fallback) is None else None
