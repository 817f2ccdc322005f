"""Clocks for the scheduler: one real (monotonic), one simulated.

The core never reads a clock.  The scheduler owns one :class:`Clock`, sleeps on
it until each absolute deadline and passes the tick time to the tasks, so the
same loop runs

- in real time with :class:`MonotonicClock` (rig, virtual plant), and
- as fast as possible with :class:`SimulatedClock` (headless trials, replay,
  tests): ``sleep_until`` only moves simulated time forward.

Times are float seconds from the clock's own origin; only differences and
comparisons between times of the same clock mean anything.
"""

from __future__ import annotations

import time
from typing import Protocol, runtime_checkable

#: Default time before a deadline at which :meth:`MonotonicClock.sleep_until`
#: stops sleeping in the kernel and starts spinning, in seconds.  It has to
#: cover the wake-up latency of ``time.sleep`` (timer slack is 50 us for an
#: ordinary thread, and a plain sleep's p99 lateness is larger still;
#: ``tools/bench-scheduler`` shows a machine's figures).  The price is that much busy CPU per tick.
#: Keep it well below (period - compute time): a SCHED_FIFO thread that never
#: sleeps is throttled by the kernel (sched_rt_runtime_us, 950 ms per second by
#: default), which shows up as a 50 ms stall every second (as a 1000 us margin
#: at 1 kHz does).
DEFAULT_SPIN_MARGIN_S = 200e-6

_NS_PER_S = 1_000_000_000


@runtime_checkable
class Clock(Protocol):
    """What the scheduler needs from a clock."""

    def now(self) -> float:
        """Current time in seconds (monotonic, from the clock's origin)."""
        ...

    def sleep_until(self, t: float) -> None:
        """Return no earlier than time ``t`` (seconds); return at once if ``t`` has passed."""
        ...


class MonotonicClock:
    """Real time from ``CLOCK_MONOTONIC`` (via :func:`time.perf_counter_ns`).

    ``now()`` is seconds since the clock was created, so float resolution stays
    at the nanosecond level for days.  ``sleep_until(t)`` sleeps with
    :func:`time.sleep` until ``spin_margin_s`` before ``t``, then busy-waits on
    the clock, so it never returns early and usually returns within a few
    microseconds after ``t`` (when the thread is not pre-empted: that is what
    ``SCHED_FIFO`` is for, see :mod:`bbw_sim.rt.realtime`).

    The spin holds the GIL; other Python threads of the process do not run
    during it.
    """

    def __init__(self, spin_margin_s: float = DEFAULT_SPIN_MARGIN_S) -> None:
        if not spin_margin_s >= 0.0:  # also rejects NaN
            raise ValueError(f"spin_margin_s must be >= 0 s, got {spin_margin_s!r}")
        self.spin_margin_s = float(spin_margin_s)
        self._spin_margin_ns = round(spin_margin_s * _NS_PER_S)
        self._origin_ns = time.perf_counter_ns()

    def now(self) -> float:
        """Seconds since this clock was created."""
        return (time.perf_counter_ns() - self._origin_ns) / _NS_PER_S

    def sleep_until(self, t: float) -> None:
        """Sleep, then spin, until time ``t`` (seconds on this clock)."""
        clock_ns = time.perf_counter_ns
        target_ns = self._origin_ns + round(t * _NS_PER_S)
        coarse_ns = target_ns - clock_ns() - self._spin_margin_ns
        if coarse_ns > 0:
            time.sleep(coarse_ns / _NS_PER_S)
        while clock_ns() < target_ns:
            pass


class SimulatedClock:
    """Simulated time: ``sleep_until`` jumps forward at once, so loops run as fast as possible.

    Time never goes backwards.  :meth:`advance` lets a test (or a model of
    compute time) make a tick "take" simulated time.
    """

    def __init__(self, start_s: float = 0.0) -> None:
        self._t = float(start_s)

    def now(self) -> float:
        """The current simulated time in seconds."""
        return self._t

    def sleep_until(self, t: float) -> None:
        """Jump to ``t`` if it is in the future; otherwise do nothing."""
        if t > self._t:
            self._t = t

    def advance(self, dt_s: float) -> None:
        """Move simulated time forward by ``dt_s`` seconds (``dt_s >= 0``)."""
        if not dt_s >= 0.0:
            raise ValueError(f"simulated time cannot go backwards: dt_s={dt_s!r}")
        self._t += dt_s
