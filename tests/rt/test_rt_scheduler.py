"""Behaviour of the RateScheduler under a simulated clock (no timing thresholds)."""

from __future__ import annotations

import gc
import os
import threading

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bbw_sim.rt import STOP, RateScheduler, RealtimeOptions, SimulatedClock

BASE_HZ = 1000.0
DISPLAY_HZ = 20.0
PERIOD_S = 1e-3


def recorder(clock: SimulatedClock, log: list[tuple[float, float]]):
    """Task that logs (tick time, clock time at the call)."""

    def task(t_s: float) -> None:
        log.append((t_s, clock.now()))

    return task


def test_1000_ticks_call_tasks_at_exact_tick_times() -> None:
    clock = SimulatedClock()
    sched = RateScheduler(clock, BASE_HZ)
    control: list[tuple[float, float]] = []
    display: list[tuple[float, float]] = []
    assert sched.add_task("control", recorder(clock, control), BASE_HZ) == 1
    assert sched.add_task("display", recorder(clock, display), DISPLAY_HZ) == 50

    result = sched.run(max_ticks=1000)

    assert result.stop_reason == "ticks"
    assert result.ticks_run == 1000 and result.ticks_missed == 0 and result.compute_overruns == 0
    assert [t for t, _ in control] == [k * 1e-3 for k in range(1000)]
    assert [t for t, _ in display] == [k * 1e-3 for k in range(0, 1000, 50)]
    assert len(display) == 20
    # the simulated clock stood exactly on each deadline when the task ran
    assert [c for _, c in control] == [k * 1e-3 for k in range(1000)]
    stats = sched.stats()
    assert stats.lateness_s.shape == (1000,) and not np.any(stats.lateness_s)
    assert stats.overruns == 0


def test_tick_times_do_not_depend_on_clock_origin() -> None:
    clock = SimulatedClock(start_s=12345.678)
    sched = RateScheduler(clock, BASE_HZ)
    seen: list[float] = []
    sched.add_task("control", seen.append, BASE_HZ)
    sched.run(max_ticks=10)
    assert seen == [k * 1e-3 for k in range(10)]


def test_offset_ticks_shift_a_slow_task() -> None:
    sched = RateScheduler(SimulatedClock(), BASE_HZ)
    seen: list[float] = []
    sched.add_task("display", seen.append, DISPLAY_HZ, offset_ticks=25)
    sched.run(max_ticks=200)
    assert seen == [k * 1e-3 for k in (25, 75, 125, 175)]


def test_duration_is_converted_to_ticks() -> None:
    sched = RateScheduler(SimulatedClock(), BASE_HZ)
    seen: list[float] = []
    sched.add_task("control", seen.append, BASE_HZ)
    assert sched.run(duration_s=0.25).ticks_run == 250
    assert len(seen) == 250


@pytest.mark.parametrize("rate", [300.0, 1500.0, 0.0, -20.0, float("nan"), float("inf")])
def test_rate_must_divide_base_rate(rate: float) -> None:
    sched = RateScheduler(SimulatedClock(), BASE_HZ)
    with pytest.raises(ValueError, match="rate"):
        sched.add_task("bad", lambda t: None, rate)


def test_duplicate_task_name_and_bad_offset_are_rejected() -> None:
    sched = RateScheduler(SimulatedClock(), BASE_HZ)
    sched.add_task("a", lambda t: None, DISPLAY_HZ)
    with pytest.raises(ValueError, match="already exists"):
        sched.add_task("a", lambda t: None, DISPLAY_HZ)
    with pytest.raises(ValueError, match="offset_ticks"):
        sched.add_task("b", lambda t: None, DISPLAY_HZ, offset_ticks=50)


def test_long_tick_counts_overruns_and_resynchronises_without_burst() -> None:
    """Tick 5 takes 2.5 periods: deadlines 6 and 7 pass unexecuted and are skipped."""
    clock = SimulatedClock()
    sched = RateScheduler(clock, BASE_HZ)
    log: list[tuple[float, float]] = []

    def task(t_s: float) -> None:
        log.append((t_s, clock.now()))
        if len(log) == 6:  # tick 5
            clock.advance(2.5 * PERIOD_S)

    sched.add_task("control", task, BASE_HZ)
    result = sched.run(max_ticks=12)

    ticks = [round(t / PERIOD_S) for t, _ in log]
    assert ticks == [0, 1, 2, 3, 4, 5, 8, 9, 10, 11]
    # no burst: after the overrun every call happens on its own deadline, one period apart
    wake = [c for _, c in log]
    assert wake[6:] == pytest.approx([k * PERIOD_S for k in (8, 9, 10, 11)], abs=1e-12)
    assert np.all(np.diff(wake) >= PERIOD_S - 1e-12)
    assert result.ticks_missed == 2
    assert result.compute_overruns == 1
    stats = sched.stats()
    assert stats.overruns == 3
    assert stats.ticks_scheduled == 12
    assert stats.overruns_per_10k == pytest.approx(3 * 10_000 / 12)
    assert stats.max_resync_lateness_s == pytest.approx(1.5 * PERIOD_S)
    assert stats.compute_s[5] == pytest.approx(2.5 * PERIOD_S)


def test_tick_running_into_next_period_only_makes_the_next_one_late() -> None:
    """Tick 5 takes 1.5 periods: tick 6 runs half a period late, tick 7 is back on time."""
    clock = SimulatedClock()
    sched = RateScheduler(clock, BASE_HZ)
    log: list[tuple[float, float]] = []

    def task(t_s: float) -> None:
        log.append((t_s, clock.now()))
        if len(log) == 6:
            clock.advance(1.5 * PERIOD_S)

    sched.add_task("control", task, BASE_HZ)
    result = sched.run(max_ticks=10)

    assert [round(t / PERIOD_S) for t, _ in log] == list(range(10))
    assert log[6][1] == pytest.approx(6.5 * PERIOD_S)
    assert log[7][1] == pytest.approx(7 * PERIOD_S)
    assert result.ticks_missed == 0 and result.compute_overruns == 1
    lateness = sched.stats().lateness_s
    assert lateness[6] == pytest.approx(0.5 * PERIOD_S)
    assert lateness[7] == pytest.approx(0.0, abs=1e-12)


def test_slow_task_on_a_missed_tick_waits_for_its_next_own_tick() -> None:
    clock = SimulatedClock()
    sched = RateScheduler(clock, BASE_HZ)
    display: list[float] = []

    def control(t_s: float) -> None:
        if round(t_s / PERIOD_S) == 49:
            clock.advance(3 * PERIOD_S)  # ticks 50, 51 missed; tick 52 resumes

    sched.add_task("control", control, BASE_HZ)
    sched.add_task("display", display.append, DISPLAY_HZ)
    result = sched.run(max_ticks=200)
    assert [round(t / PERIOD_S) for t in display] == [0, 100, 150]
    assert result.ticks_missed == 2


def test_request_stop_from_a_task_ends_after_the_current_tick() -> None:
    sched = RateScheduler(SimulatedClock(), BASE_HZ)
    first: list[float] = []
    second: list[float] = []

    def control(t_s: float) -> None:
        first.append(t_s)
        if len(first) == 7:
            sched.request_stop()

    sched.add_task("control", control, BASE_HZ)
    sched.add_task("after", second.append, BASE_HZ)
    result = sched.run()  # no limit: only the stop ends it
    assert result.stop_reason == "request"
    assert len(first) == 7 and len(second) == 7  # the rest of the tick still ran
    # the flag is consumed: the next run goes on
    assert sched.run(max_ticks=3).ticks_run == 3


def test_request_stop_from_another_thread() -> None:
    sched = RateScheduler(SimulatedClock(), BASE_HZ)
    started = threading.Event()
    sched.add_task("control", lambda t: started.set(), BASE_HZ)
    stopper = threading.Thread(target=lambda: (started.wait(10), sched.request_stop()))
    stopper.start()
    result = sched.run()
    stopper.join()
    assert result.stop_reason == "request"
    assert result.ticks_run >= 1


def test_request_before_run_returns_without_a_tick() -> None:
    sched = RateScheduler(SimulatedClock(), BASE_HZ)
    seen: list[float] = []
    sched.add_task("control", seen.append, BASE_HZ)
    sched.request_stop()
    assert sched.run(max_ticks=100).ticks_run == 0
    assert seen == []


def test_task_returning_stop_ends_the_run() -> None:
    sched = RateScheduler(SimulatedClock(), BASE_HZ)
    calls: list[float] = []

    def control(t_s: float):
        calls.append(t_s)
        return STOP if len(calls) == 42 else None

    sched.add_task("control", control, BASE_HZ)
    result = sched.run(max_ticks=1000)
    assert result.stop_reason == "task"
    assert result.ticks_run == 42 == len(calls)


class Boom(Exception):
    pass


def test_exception_propagates_after_gc_is_restored() -> None:
    assert gc.isenabled()
    frozen_before = gc.get_freeze_count()
    sched = RateScheduler(SimulatedClock(), BASE_HZ)
    seen_gc: list[bool] = []

    def control(t_s: float) -> None:
        seen_gc.append(gc.isenabled())
        if len(seen_gc) == 10:
            raise Boom("task failed")

    sched.add_task("control", control, BASE_HZ)
    with pytest.raises(Boom):
        sched.run(max_ticks=100)
    assert seen_gc and not any(seen_gc)  # disabled during the loop
    assert gc.isenabled()  # restored before the exception reached us
    assert gc.get_freeze_count() == frozen_before
    assert sched.stats().ticks_run == 9  # the ticks before the failure are kept
    # the scheduler is usable again
    assert RateScheduler(SimulatedClock(), BASE_HZ).run(max_ticks=1).ticks_run == 1


def test_gc_left_disabled_if_it_was_disabled() -> None:
    gc.disable()
    try:
        RateScheduler(SimulatedClock(), BASE_HZ).run(max_ticks=5)
        assert not gc.isenabled()
    finally:
        gc.enable()


def test_refused_fifo_is_a_warning_not_an_error() -> None:
    """An impossible priority is refused by every kernel: the run goes on and says so."""
    policy_before = os.sched_getscheduler(0)
    sched = RateScheduler(SimulatedClock(), BASE_HZ, realtime=RealtimeOptions(fifo_priority=1000))
    sched.add_task("control", lambda t: None, BASE_HZ)
    result = sched.run(max_ticks=5)
    assert result.ticks_run == 5
    assert any("SCHED_FIFO priority 1000: refused" in w for w in result.warnings)
    assert set(result.warnings) <= set(result.setup)
    assert os.sched_getscheduler(0) == policy_before


def test_ring_buffer_keeps_the_last_capacity_ticks() -> None:
    clock = SimulatedClock()
    sched = RateScheduler(clock, BASE_HZ, capacity_ticks=100)
    n = [0]

    def control(t_s: float) -> None:
        n[0] += 1
        clock.advance(n[0] * 1e-7)  # compute time grows with the tick number: 1e-7 * (k + 1)

    sched.add_task("control", control, BASE_HZ)
    sched.add_task("display", lambda t: None, DISPLAY_HZ)
    sched.run(max_ticks=250)
    stats = sched.stats()
    assert stats.ticks_run == 250
    assert stats.compute_s.shape == (100,)
    # the window holds ticks 150..249, oldest first
    np.testing.assert_allclose(stats.compute_s, np.arange(151, 251) * 1e-7, rtol=1e-6)
    np.testing.assert_allclose(stats.task_compute_s["control"], np.arange(151, 251) * 1e-7, rtol=1e-6)
    assert stats.task_compute_s["display"].shape == (2,)  # ceil(100 / 50) display calls kept


def test_realtime_measures_are_taken_or_refused_and_always_undone() -> None:
    """As root the loop runs SCHED_FIFO, pinned and locked; unprivileged it falls back.

    Either way every measure is reported and the thread's policy and CPU set
    are the same after the run as before.
    """
    policy_before = os.sched_getscheduler(0)
    cpus_before = os.sched_getaffinity(0)
    one_cpu = frozenset([min(cpus_before)])
    opts = RealtimeOptions(fifo_priority=10, lock_memory=True, cpus=one_cpu)
    sched = RateScheduler(SimulatedClock(), BASE_HZ, realtime=opts)
    inside: list[tuple[int, set[int]]] = []
    sched.add_task("control", lambda t: inside.append((os.sched_getscheduler(0), os.sched_getaffinity(0))), BASE_HZ)
    result = sched.run(max_ticks=3)

    assert len(result.setup) == 4  # gc, mlockall, affinity, SCHED_FIFO
    policy_inside, cpus_inside = inside[0]
    fifo_refused = any("SCHED_FIFO" in w for w in result.warnings)
    if not fifo_refused:
        assert policy_inside & ~getattr(os, "SCHED_RESET_ON_FORK", 0) == os.SCHED_FIFO
    if not any("affinity" in w for w in result.warnings):
        assert cpus_inside == set(one_cpu)
    assert os.sched_getscheduler(0) == policy_before
    assert os.sched_getaffinity(0) == cpus_before


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.0, 3.0), min_size=1, max_size=60))
def test_policy_invariants_for_any_compute_times(compute_periods: list[float]) -> None:
    """Whatever each tick costs: every executed tick is less than a period late (no burst
    of stale ticks), tick times increase, and every deadline is either run or counted missed."""
    clock = SimulatedClock()
    sched = RateScheduler(clock, BASE_HZ)
    costs = iter(compute_periods * 10)
    ticks: list[int] = []

    def task(t_s: float) -> None:
        ticks.append(round(t_s / PERIOD_S))
        clock.advance(next(costs) * PERIOD_S)

    sched.add_task("control", task, BASE_HZ)
    n = 3 * len(compute_periods)
    result = sched.run(max_ticks=n)
    stats = sched.stats()
    assert result.ticks_run + result.ticks_missed == n
    assert ticks == sorted(set(ticks)) and len(ticks) == result.ticks_run
    assert np.all(stats.lateness_s >= 0.0) and np.all(stats.lateness_s < PERIOD_S)
    assert result.compute_overruns == int(np.sum(stats.compute_s > PERIOD_S))
