"""Finding the SITL folder: explicit, environment, beside the checkout; clear errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from gcs_bridge.sitl import ENV_VAR, ArdupilotNotFound, default_location, find_ardupilot, locate
from tests.gcs_bridge.sitl.conftest import ROOT


def fake_sitl(root: Path, *, executable: bool = True) -> Path:
    """A folder shaped like the SITL one (empty scripts for binaries)."""
    for name in ("bin/arducopter", "bin/ardurover", "params/copter.parm", "params/rover.parm"):
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("")
    for name in ("bin/arducopter", "bin/ardurover"):
        (root / name).chmod(0o755 if executable else 0o644)
    return root


def test_default_is_shared_beside_the_checkout():
    assert default_location() == ROOT.parent / "shared" / "ardupilot-sitl"


def test_explicit_folder_wins(tmp_path):
    """An explicit folder is used even when the environment names another."""
    a, b = fake_sitl(tmp_path / "a"), fake_sitl(tmp_path / "b")
    assert find_ardupilot(a, environ={ENV_VAR: str(b)}) == a.resolve()


def test_environment_is_next(tmp_path):
    b = fake_sitl(tmp_path / "b")
    assert find_ardupilot(environ={ENV_VAR: str(b)}) == b.resolve()


@pytest.mark.parametrize(
    ("make", "problem"),
    [
        (lambda p: p / "missing", "no such folder"),
        (
            lambda p: fake_sitl(p / "x", executable=False),
            "bin/arducopter is missing or not executable",
        ),
        (
            lambda p: (fake_sitl(p / "y") / "params" / "rover.parm").unlink() or p / "y",
            "rover.parm",
        ),
    ],
    ids=["missing", "not-executable", "no-params"],
)
def test_a_wrong_named_folder_is_an_error(tmp_path, make, problem):
    """A folder the user named that is not a SITL folder says which and what is missing."""
    bad = make(tmp_path)
    with pytest.raises(ArdupilotNotFound, match="--ardupilot") as err:
        find_ardupilot(bad, environ={})
    assert problem in str(err.value)
    with pytest.raises(ArdupilotNotFound, match=ENV_VAR):
        find_ardupilot(environ={ENV_VAR: str(bad)})


def test_absent_default_is_none(tmp_path, monkeypatch):
    """Nothing named and nothing beside the checkout: None, for the caller to explain."""
    monkeypatch.setattr(locate, "default_location", lambda: tmp_path / "none")
    assert find_ardupilot(environ={}) is None
    monkeypatch.setattr(locate, "default_location", lambda: fake_sitl(tmp_path / "here"))
    assert find_ardupilot(environ={ENV_VAR: "  "}) == (tmp_path / "here").resolve()
