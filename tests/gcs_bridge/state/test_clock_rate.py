"""ClockRate: the least-squares rate of an autopilot clock, with resets and jitter."""

from __future__ import annotations

import math

import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from gcs_bridge.state.clock import ClockRate

rates = st.floats(0.1, 100.0)
boot_offsets = st.floats(1000.0, 1e5)  # seconds since boot at the first sample
wall_offsets = st.floats(0.0, 1e6)  # a monotonic clock's reading at the first sample
wall_times = st.lists(st.floats(0.0, 9.0), min_size=5, max_size=60).map(sorted)
QUANTUM_S = 0.0005  # time_boot_ms is whole milliseconds: at most half of one off


def boot_ms(boot0: float, rate: float, dt: float) -> int:
    return round((boot0 + rate * dt) * 1000.0)


def bound(walls: list[float], rate: float, jitter_s: float) -> float:
    """Least-squares slope error: |cov(w, e)| / var(w) <= std(e) / std(w) (Cauchy-Schwarz),
    with e the boot-time errors: up to rate * jitter late arrivals plus ms rounding."""
    mean = math.fsum(walls) / len(walls)
    std_w = math.sqrt(math.fsum((w - mean) ** 2 for w in walls) / len(walls))
    return (rate * jitter_s / 2 + QUANTUM_S) / std_w + 1e-9 * rate


@given(rates, boot_offsets, wall_offsets, wall_times)
def test_exact_samples_give_the_rate(rate, boot0, wall0, walls):
    """Samples on a line (up to ms rounding) give its slope."""
    assume(walls[-1] - walls[0] >= 1.0)
    clock = ClockRate(window_s=10.0, min_span_s=1.0)
    for w in walls:
        clock.add(wall0 + w, boot_ms(boot0, rate, w))
    assert clock.rate is not None
    assert abs(clock.rate - rate) <= bound(walls, rate, 0.0)


@given(rates, boot_offsets, wall_offsets, wall_times, st.floats(0.0, 0.05), st.data())
def test_arrival_jitter_is_bounded(rate, boot0, wall0, walls, jitter, data):
    """Packets arriving up to `jitter` late move the estimate by at most the jitter's bound."""
    assume(walls[-1] - walls[0] >= 1.0)
    delays = data.draw(st.lists(st.floats(0.0, jitter), min_size=len(walls), max_size=len(walls)))
    clock = ClockRate(window_s=10.0, min_span_s=1.0)
    arrived = [w + d for w, d in zip(walls, delays, strict=True)]
    assume(arrived == sorted(arrived))
    for w, a in zip(walls, arrived, strict=True):
        clock.add(wall0 + a, boot_ms(boot0, rate, w))
    assert clock.rate is not None
    assert abs(clock.rate - rate) <= bound(arrived, rate, jitter)


@given(rates, rates, boot_offsets, st.floats(0.0, 5.0), wall_times, wall_times)
def test_a_reboot_starts_the_estimate_again(rate_a, rate_b, boot_a, boot_b, walls_a, walls_b):
    """After time_boot_ms goes back (a reboot), only the new run's samples count."""
    assume(walls_b[-1] - walls_b[0] >= 1.0)
    clock = ClockRate(window_s=30.0, min_span_s=1.0)
    for w in walls_a:
        clock.add(w, boot_ms(boot_a, rate_a, w))
    start_b = 10.0
    for w in walls_b:
        clock.add(start_b + w, boot_ms(boot_b, rate_b, w))
    assert clock.resets == 1
    assert clock.rate is not None
    assert abs(clock.rate - rate_b) <= bound(walls_b, rate_b, 0.0)


@given(rates, boot_offsets, wall_times, st.integers(1, 3), st.floats(0.001, 0.9))
def test_a_reordered_packet_is_dropped(rate, boot0, walls, at, back_s):
    """A sample a little older than the last one is a late packet: dropped, not a reboot."""
    assume(walls[-1] - walls[0] >= 1.0 and at < len(walls))
    clean, noisy = ClockRate(min_span_s=1.0), ClockRate(min_span_s=1.0)
    for i, w in enumerate(walls):
        for clock in (clean, noisy):
            clock.add(w, boot_ms(boot0, rate, w))
        if i == at:
            noisy.add(w, boot_ms(boot0, rate, w) - round(back_s * 1000))
    assert noisy.resets == 0
    assert noisy.rate == clean.rate


@given(rates, rates, boot_offsets)
def test_old_samples_leave_the_window(rate_a, rate_b, boot0):
    """Once a whole window has passed since the speed changed, only the new speed counts."""
    clock = ClockRate(window_s=5.0, min_span_s=1.0)
    boot = boot0
    for k in range(100):  # 10 s at rate_a, 10 Hz
        clock.add(k / 10, round(boot * 1000))
        boot += rate_a / 10
    for k in range(100, 160):  # 6 s at rate_b: the window (5 s) holds only these
        clock.add(k / 10, round(boot * 1000))
        boot += rate_b / 10
    walls = [s.wall_s for s in clock.samples]
    assert min(walls) > 10.0
    assert clock.rate is not None
    assert abs(clock.rate - rate_b) <= bound(walls, rate_b, 0.0)


@pytest.mark.parametrize(
    ("count", "span_s"),
    [(4, 5.0), (5, 0.5), (1, 0.0), (0, 0.0)],
    ids=["few", "short", "one", "none"],
)
def test_too_little_data_gives_none(count, span_s):
    """Below min_samples or min_span_s there is no estimate."""
    clock = ClockRate(min_samples=5, min_span_s=1.0)
    for k in range(count):
        w = span_s * k / max(count - 1, 1)
        clock.add(w, round(w * 5000))
    assert clock.rate is None


def test_non_finite_and_backwards_wall_times_are_ignored():
    """A NaN reading or a wall clock going back leaves the estimate as it was."""
    clock = ClockRate(min_samples=2, min_span_s=1.0)
    clock.add(0.0, 0)
    clock.add(2.0, 10_000)
    clock.add(float("nan"), 99)
    clock.add(1.0, 20_000)
    assert len(clock.samples) == 2 and clock.rate == pytest.approx(5.0)


@pytest.mark.parametrize(
    "kw", [{"window_s": 0}, {"min_samples": 1}, {"min_span_s": -1}, {"reorder_s": -1}]
)
def test_bad_settings_are_refused(kw):
    with pytest.raises(ValueError):
        ClockRate(**kw)
