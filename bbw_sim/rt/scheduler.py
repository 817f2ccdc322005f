"""Fixed-rate multi-rate scheduler on absolute deadlines.

One loop ticks at a base rate (1 kHz: the pedal impedance loop).  Each task
runs at an integer divisor of it: a 20 Hz display task runs on every 50th tick.
Tick ``k`` has the absolute deadline ``t0 + k * period`` on the scheduler's
:class:`~bbw_sim.rt.clock.Clock`, so timing errors never accumulate.  Every
task of a tick receives the same tick time ``k * period`` in seconds since the
start of the run (exactly ``k * 1e-3`` at 1 kHz), never the wake-up time:
the core is stepped on the nominal grid, which is what makes replay exact.

Overrun policy
--------------
- A tick that wakes up late by less than one period runs at once (its
  lateness is recorded).  That includes the tick right after one whose tasks
  ran a little into the next period.
- A tick whose deadline is one full period or more in the past when the loop
  reaches it is *missed*: it is not run.  The loop does not catch up with a
  burst of back-to-back ticks; it resynchronises to the next deadline that is
  not yet in the past (the first ``t0 + j * period >= now``) and sleeps until
  it.  Every skipped deadline counts as one missed tick, and tasks whose tick
  was skipped simply wait for their next own tick.  The tick time passed to the
  tasks then jumps by more than one period, which a task can detect.
- Overruns = missed ticks + executed ticks whose compute time (all tasks of
  the tick) exceeded one period.

Recording
---------
Per executed tick the lateness (wake-up minus deadline) and the compute time
go into numpy ring buffers allocated up front (``capacity_ticks`` entries, so
a long session keeps its last ``capacity_ticks`` ticks); per task its own
compute time goes into a ring of matching size.  Counters cover the whole run.
Nothing is allocated per tick beyond Python's short-lived floats.  While the
loop runs, a task can read two live figures (for the experimenter's monitor):
:attr:`RateScheduler.overruns_so_far` and the worst lateness since it last
asked, :meth:`RateScheduler.take_lateness_max` (a stall that skipped ticks
counts with its full lateness).

Real-time measures
------------------
Around the loop, :class:`~bbw_sim.rt.realtime.RealtimeSetup` freezes and
disables the garbage collector and optionally takes SCHED_FIFO, mlockall and
CPU affinity, each with a fallback warning; they are undone in a ``finally``,
also when a task raises, so the caller's own ``finally`` (which sends the
rig's disable frame) runs with the process back to normal.

Stopping
--------
The loop ends after the current tick when :meth:`RateScheduler.request_stop`
has been called (safe from a signal handler or another thread; a request that
arrives while the loop sleeps ends it without running the tick it slept for),
when a task returns :data:`STOP`, or after ``max_ticks`` / ``duration_s``.
Without a handler, Ctrl-C raises ``KeyboardInterrupt`` in the loop, which
propagates like a task's exception, after the real-time measures are undone.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Final

import numpy as np

from .clock import Clock
from .realtime import RealtimeOptions, RealtimeSetup
from .stats import TimingStats

#: Default ring-buffer length in ticks: 10 minutes at 1 kHz (about 10 MB for
#: the two float64 tick arrays).
DEFAULT_CAPACITY_TICKS = 600_000

#: Relative tolerance when checking that base_rate_hz / rate_hz is an integer.
RATE_RATIO_TOLERANCE = 1e-9


class _StopType:
    """Type of :data:`STOP`."""

    _instance: _StopType | None = None

    def __new__(cls) -> _StopType:
        if cls._instance is None:
            cls._instance = super().__new__(cls)
        return cls._instance

    def __repr__(self) -> str:
        return "STOP"


#: Return this from a task to end the run after the current tick.
STOP: Final = _StopType()

#: A task: called with the tick time in seconds since the start of the run.
#: Its return value is ignored unless it is :data:`STOP`.
Task = Callable[[float], object]


@dataclass(frozen=True)
class RunResult:
    """How a run ended.

    Attributes:
        stop_reason: ``"ticks"`` (max_ticks or duration reached), ``"request"``
            (:meth:`RateScheduler.request_stop`) or ``"task"`` (a task returned STOP).
        ticks_run: ticks executed.
        ticks_missed: deadlines skipped when resynchronising.
        compute_overruns: executed ticks whose compute exceeded a period.
        setup: one line per real-time measure, saying what was done.
        warnings: the lines of ``setup`` that are fallbacks (measure refused).
    """

    stop_reason: str
    ticks_run: int
    ticks_missed: int
    compute_overruns: int
    setup: tuple[str, ...]
    warnings: tuple[str, ...]


@dataclass
class _TaskSlot:
    name: str
    fn: Task
    divisor: int
    offset: int
    compute_s: np.ndarray
    calls: int = 0


class RateScheduler:
    """Run tasks at integer divisors of a base rate on absolute deadlines.

    Args:
        clock: :class:`~bbw_sim.rt.clock.MonotonicClock` for real time,
            :class:`~bbw_sim.rt.clock.SimulatedClock` for as fast as possible.
        base_rate_hz: the tick rate (typically config ``control_rate_hz``).
        capacity_ticks: ring-buffer length for the timing records.
        realtime: OS measures to take around the loop (default: gc only).

    Example::

        sched = RateScheduler(MonotonicClock(), rig.control_rate_hz,
                              realtime=RealtimeOptions(fifo_priority=DEFAULT_FIFO_PRIORITY))
        sched.add_task("control", control_step, rig.control_rate_hz)
        sched.add_task("display", push_snapshot, rig.display_rate_hz)
        signal.signal(signal.SIGTERM, lambda *_: sched.request_stop())
        try:
            result = sched.run(duration_s=60.0)
        finally:
            send_disable_frame()
        print(sched.stats().format())
    """

    def __init__(
        self,
        clock: Clock,
        base_rate_hz: float,
        *,
        capacity_ticks: int = DEFAULT_CAPACITY_TICKS,
        realtime: RealtimeOptions | None = None,
    ) -> None:
        if not (isinstance(base_rate_hz, (int, float)) and math.isfinite(base_rate_hz) and base_rate_hz > 0):
            raise ValueError(f"base_rate_hz must be a finite rate > 0 Hz, got {base_rate_hz!r}")
        if not (isinstance(capacity_ticks, int) and capacity_ticks >= 1):
            raise ValueError(f"capacity_ticks must be an int >= 1, got {capacity_ticks!r}")
        self.clock = clock
        self.base_rate_hz = float(base_rate_hz)
        self.period_s = 1.0 / self.base_rate_hz
        self.capacity_ticks = capacity_ticks
        self.realtime = realtime if realtime is not None else RealtimeOptions()
        self._tasks: list[_TaskSlot] = []
        self._lateness_s = np.zeros(capacity_ticks)
        self._compute_s = np.zeros(capacity_ticks)
        self._stop_requested = False
        self._phase_shift_s = 0.0
        self._running = False
        self._reset_counters()
        self.setup_lines: tuple[str, ...] = ()
        self.setup_warnings: tuple[str, ...] = ()

    def _reset_counters(self) -> None:
        self._ticks_run = 0
        self._ticks_missed = 0
        self._compute_overruns = 0
        self._max_resync_lateness_s = 0.0
        #: overruns (missed + compute > period) so far in this run, kept up to date while it runs
        self.overruns_so_far = 0
        #: s, the worst wake-up lateness since :meth:`take_lateness_max` (or the start of the run)
        self.lateness_max_s = 0.0
        for slot in self._tasks:
            slot.calls = 0

    # ------------------------------------------------------------------ set-up
    def add_task(self, name: str, fn: Task, rate_hz: float, *, offset_ticks: int = 0) -> int:
        """Run ``fn(t_s)`` at ``rate_hz``, which must divide the base rate.

        Tasks of the same tick run in the order they were added.
        ``offset_ticks`` (0 .. divisor-1) shifts a slow task off tick 0, so two
        slow tasks need not share a tick.  Returns the divisor (ticks per call).
        """
        if self._running:
            raise RuntimeError("cannot add a task while the scheduler is running")
        if any(s.name == name for s in self._tasks):
            raise ValueError(f"a task named {name!r} already exists")
        if not (isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"task {name!r}: rate_hz must be a finite rate > 0 Hz, got {rate_hz!r}")
        ratio = self.base_rate_hz / rate_hz
        divisor = round(ratio)
        if divisor < 1 or abs(ratio - divisor) > RATE_RATIO_TOLERANCE * ratio:
            raise ValueError(
                f"task {name!r}: rate {rate_hz!r} Hz must be the base rate {self.base_rate_hz!r} Hz "
                f"divided by an integer (ratio is {ratio!r})"
            )
        if not (isinstance(offset_ticks, int) and 0 <= offset_ticks < divisor):
            raise ValueError(f"task {name!r}: offset_ticks must be an int in 0..{divisor - 1}, got {offset_ticks!r}")
        task_capacity = -(-self.capacity_ticks // divisor)  # ceil
        self._tasks.append(_TaskSlot(name, fn, divisor, offset_ticks, np.zeros(task_capacity)))
        return divisor

    # ------------------------------------------------------------------ control
    def request_stop(self) -> None:
        """Ask the loop to end after the current tick.

        Only sets a flag, so it is safe from a signal handler or another
        thread.  A request made before :meth:`run` makes it return without a
        tick; the flag is cleared when :meth:`run` returns.
        """
        self._stop_requested = True

    def take_lateness_max(self) -> float:
        """The worst wake-up lateness (s) since the previous call or the start of the run, and start
        a new window.  For a task (same thread as the loop): the current tick's lateness is in it."""
        late = self.lateness_max_s
        self.lateness_max_s = 0.0
        return late

    def shift_phase(self, delay_s: float) -> None:
        """Delay every following deadline by ``delay_s`` (0 <= delay < one period), once.

        Lets a task phase-lock the loop to an external rhythm (the rig's
        PedalState arrivals) without ever making a deadline earlier, so a
        shift never counts as an overrun.  Tick times passed to the tasks
        (k * period) are unchanged.
        """
        if not (0.0 <= delay_s < self.period_s):
            raise ValueError(f"phase shift must be in [0, {self.period_s}) s, got {delay_s!r}")
        self._phase_shift_s += delay_s

    def run(self, *, max_ticks: int | None = None, duration_s: float | None = None) -> RunResult:
        """Run the loop until a stop request, a task's :data:`STOP` or the tick limit.

        Args:
            max_ticks: end once the tick index reaches this (ticks 0..max_ticks-1
                are scheduled; missed ones count towards it).
            duration_s: the same, as ``round(duration_s * base_rate_hz)`` ticks.
                With neither, run until stopped.

        Timing records and counters are reset at the start.  An exception from
        a task propagates after the real-time measures are undone;
        :meth:`stats` still describes the ticks before it.
        """
        if self._running:
            raise RuntimeError("the scheduler is already running")
        n_end = sys.maxsize
        if max_ticks is not None:
            if not (isinstance(max_ticks, int) and max_ticks >= 0):
                raise ValueError(f"max_ticks must be an int >= 0, got {max_ticks!r}")
            n_end = max_ticks
        if duration_s is not None:
            if not (math.isfinite(duration_s) and duration_s >= 0):
                raise ValueError(f"duration_s must be finite and >= 0 s, got {duration_s!r}")
            n_end = min(n_end, round(duration_s * self.base_rate_hz))
        self._reset_counters()
        self._running = True
        setup = RealtimeSetup(self.realtime)
        try:
            with setup:
                self.setup_lines = tuple(setup.lines)
                self.setup_warnings = tuple(setup.warnings)
                reason = self._loop(n_end)
        finally:
            self._running = False
            self._stop_requested = False
            self.setup_warnings = tuple(setup.warnings)  # restore failures, if any
        return RunResult(
            stop_reason=reason,
            ticks_run=self._ticks_run,
            ticks_missed=self._ticks_missed,
            compute_overruns=self._compute_overruns,
            setup=self.setup_lines,
            warnings=self.setup_warnings,
        )

    def _loop(self, n_end: int) -> str:
        """The tick loop; see the module docstring for the overrun policy."""
        now = self.clock.now
        sleep_until = self.clock.sleep_until
        period = self.period_s
        lat_buf = self._lateness_s
        comp_buf = self._compute_s
        cap = self.capacity_ticks
        tasks = tuple(self._tasks)
        n_run = missed = overruns = 0
        max_resync = 0.0
        i = 0  # next ring index
        k = 0  # tick index
        reason = "ticks"
        t0 = now()
        try:
            while True:
                if self._stop_requested:
                    reason = "request"
                    break
                if k >= n_end:
                    break
                if self._phase_shift_s:
                    t0 += self._phase_shift_s  # a later phase: this tick comes that much later, once
                    self._phase_shift_s = 0.0
                deadline = t0 + k * period
                sleep_until(deadline)
                wake = now()
                if self._stop_requested:  # arrived while we slept (signal handler)
                    reason = "request"
                    break
                late = wake - deadline
                if late >= period:
                    # Resynchronise: first deadline not in the past, no burst.
                    j = k + int(late / period)
                    while t0 + j * period < wake:
                        j += 1
                    while j > k + 1 and t0 + (j - 1) * period >= wake:
                        j -= 1
                    missed += min(j, n_end) - k
                    self.overruns_so_far += min(j, n_end) - k
                    if late > max_resync:
                        max_resync = late
                    if late > self.lateness_max_s:
                        self.lateness_max_s = late
                    k = j
                    continue
                if late > self.lateness_max_s:  # the live figure (one compare per tick)
                    self.lateness_max_s = late
                t_tick = k * period
                stop_now = False
                for slot in tasks:
                    if k % slot.divisor == slot.offset:
                        a = now()
                        if slot.fn(t_tick) is STOP:
                            stop_now = True
                        slot.compute_s[slot.calls % slot.compute_s.shape[0]] = now() - a
                        slot.calls += 1
                compute = now() - wake
                if compute > period:
                    overruns += 1
                    self.overruns_so_far += 1
                lat_buf[i] = late
                comp_buf[i] = compute
                i += 1
                if i == cap:
                    i = 0
                n_run += 1
                k += 1
                if stop_now:
                    reason = "task"
                    break
        finally:
            self._ticks_run = n_run
            self._ticks_missed = missed
            self._compute_overruns = overruns
            self._max_resync_lateness_s = max_resync
        return reason

    # ------------------------------------------------------------------ results
    @staticmethod
    def _window(buf: np.ndarray, n: int) -> np.ndarray:
        """The recorded part of a ring buffer after ``n`` writes, oldest first (a copy)."""
        cap = buf.shape[0]
        if n <= cap:
            return buf[:n].copy()
        i = n % cap
        return np.concatenate((buf[i:], buf[:i]))

    def stats(self) -> TimingStats:
        """Timing statistics of the last run (also one that ended with an exception)."""
        return TimingStats(
            period_s=self.period_s,
            lateness_s=self._window(self._lateness_s, self._ticks_run),
            compute_s=self._window(self._compute_s, self._ticks_run),
            ticks_run=self._ticks_run,
            ticks_missed=self._ticks_missed,
            compute_overruns=self._compute_overruns,
            max_resync_lateness_s=self._max_resync_lateness_s,
            task_compute_s={s.name: self._window(s.compute_s, s.calls) for s in self._tasks},
        )
