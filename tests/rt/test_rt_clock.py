"""Clocks: simulated semantics, and a smoke run on the real monotonic clock."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bbw_sim.rt import Clock, MonotonicClock, RateScheduler, SimulatedClock


def test_both_clocks_satisfy_the_protocol() -> None:
    assert isinstance(MonotonicClock(), Clock)
    assert isinstance(SimulatedClock(), Clock)


def test_simulated_clock_jumps_forward_and_never_back() -> None:
    c = SimulatedClock(start_s=1.0)
    assert c.now() == 1.0
    c.sleep_until(2.5)
    assert c.now() == 2.5
    c.sleep_until(2.0)  # in the past: nothing happens
    assert c.now() == 2.5
    c.advance(0.5)
    assert c.now() == 3.0
    with pytest.raises(ValueError):
        c.advance(-1e-3)


def test_monotonic_clock_never_returns_early() -> None:
    c = MonotonicClock()
    for k in range(1, 20):
        t = c.now() + k * 1e-4
        c.sleep_until(t)
        assert c.now() >= t
    past = c.now() - 1.0
    c.sleep_until(past)  # returns at once
    with pytest.raises(ValueError):
        MonotonicClock(spin_margin_s=-1e-6)


def test_monotonic_smoke_run_of_a_fifth_of_a_second() -> None:
    """Runs and yields finite numbers; no timing thresholds (the machine may be loaded)."""
    sched = RateScheduler(MonotonicClock(), 1000.0)
    control: list[float] = []
    display: list[float] = []
    sched.add_task("control", control.append, 1000.0)
    sched.add_task("display", display.append, 20.0)
    result = sched.run(duration_s=0.2)
    assert result.ticks_run + result.ticks_missed == 200
    assert result.ticks_run > 0 and control and len(control) == result.ticks_run
    assert all(b > a for a, b in zip(control, control[1:]))
    stats = sched.stats()
    assert np.all(np.isfinite(stats.lateness_s)) and np.all(stats.lateness_s >= 0)
    assert np.all(np.isfinite(stats.compute_s)) and np.all(stats.compute_s >= 0)
    s = stats.summary()
    assert all(math.isfinite(s[k]) for k in ("lateness_p50_us", "lateness_p99_us", "lateness_max_us"))


def test_stop_from_a_signal_handler_ends_a_real_time_run() -> None:
    """SIGALRM after 50 ms calls request_stop; an unlimited run then returns cleanly."""
    import gc
    import signal

    sched = RateScheduler(MonotonicClock(), 1000.0)
    sched.add_task("control", lambda t: None, 1000.0)
    previous = signal.signal(signal.SIGALRM, lambda *_: sched.request_stop())
    try:
        signal.setitimer(signal.ITIMER_REAL, 0.05)
        result = sched.run(duration_s=60.0)  # the limit is only a safety net
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)
    assert result.stop_reason == "request"
    assert gc.isenabled()
