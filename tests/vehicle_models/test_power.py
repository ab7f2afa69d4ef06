"""The paper's power and charging curves, against hand-computed values."""

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from vehicle_models import PAPER_UAV, PAPER_UGV, ChargeCurve


def test_uav_power_at_max_speed():
    """Pe_a(16) = 1.05 (0.0461*16^3 - 0.5834*16^2 - 1.8761*16 + 229.6) = 251.0 W."""
    assert PAPER_UAV.power.power_w(16) == pytest.approx(251.1, rel=1e-3)


def test_uav_hover_power():
    """Pe_a(0) = 1.05 * 229.6 = 241.08 W."""
    assert PAPER_UAV.power.hover_w() == pytest.approx(241.08, abs=1e-9)


def test_ugv_power():
    """Pe_g(4.5) = 1.05 (464.8*4.5 + 356.3) W and 200 W at rest."""
    assert PAPER_UGV.power.power_w(4.5) == pytest.approx(2569.7, rel=1e-3)
    assert PAPER_UGV.power.power_w(0.0) == 200.0


def test_charge_from_empty_to_knee():
    """310.8 W from 0 to 270.4 kJ takes 870 s."""
    assert PAPER_UAV.time_to_charge(0.0, 270_400.0) == pytest.approx(870.0, abs=0.1)


def test_charge_curve_is_continuous_at_the_knee():
    """17.965 (287.7 - 270.4) W equals the constant 310.8 W at the knee."""
    c = ChargeCurve()
    assert c.charge_power_w(270_400.0) == pytest.approx(310.8)
    assert c.charge_power_w(270_401.0) == pytest.approx(310.8, rel=1e-3)
    assert c.tail_rate_per_s * 1000 == pytest.approx(17.965, rel=1e-3)


def test_tail_is_exponential():
    """Above the knee E(t) = cap - (cap - E0) exp(-k t)."""
    c = ChargeCurve()
    e = c.energy_after(270_400.0, 100.0)
    assert e == pytest.approx(287_700 - 17_300 * math.exp(-c.tail_rate_per_s * 100))
    assert c.energy_after(0.0, 1500.0) < c.capacity_j


def test_range_and_energy_per_metre():
    """About 15.7 J/m and 18.3 km for the UAV at 16 m/s; 571 J/m and 43.8 km for the UGV."""
    assert PAPER_UAV.power.power_w(16) / 16 == pytest.approx(15.7, abs=0.05)
    assert PAPER_UAV.range_m() == pytest.approx(18_340, rel=2e-3)
    assert PAPER_UGV.power.power_w(4.5) / 4.5 == pytest.approx(571, rel=2e-3)
    assert PAPER_UGV.range_m() == pytest.approx(43_790, rel=2e-3)


def test_max_power_bounds_every_speed():
    """The max over [0, vmax] is an upper bound of Pe_a at any speed in range."""
    top = PAPER_UAV.power.max_power_w(16)
    assert all(PAPER_UAV.power.power_w(v / 10) <= top + 1e-9 for v in range(161))


@given(st.floats(0, 287_000), st.floats(0, 5000), st.floats(0, 5000))
def test_charging_composes(e0, t1, t2):
    """Charging for t1 then t2 equals charging for t1 + t2 (exact integration)."""
    c = ChargeCurve()
    assert c.energy_after(c.energy_after(e0, t1), t2) == pytest.approx(
        c.energy_after(e0, t1 + t2), rel=1e-9, abs=1e-6
    )


@given(st.floats(0, 280_000), st.floats(1, 4000))
def test_time_to_charge_inverts_energy_after(e0, t):
    """time_to_charge(E0, energy_after(E0, t)) == t."""
    c = ChargeCurve()
    e1 = c.energy_after(e0, t)
    if e1 < c.capacity_j - 1e-3:
        assert c.time_to_charge(e0, e1) == pytest.approx(t, rel=1e-6, abs=1e-6)
