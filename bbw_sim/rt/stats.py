"""Timing statistics of a scheduler run: percentiles and overrun counts, never a mean.

Lateness (wake-up time minus deadline) and compute time (time the tick's tasks
ran) are heavy-tailed: a loop with a fine mean can still miss deadlines, so the
headline figures are the median, the tail percentiles, the maximum and the
count of overruns per 10^4 ticks.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: Lateness percentiles reported (p50, p99, p99.9), plus the maximum.
LATENESS_PERCENTILES = (50.0, 99.0, 99.9)
#: Compute-time percentiles reported (p50, p99), plus the maximum.
COMPUTE_PERCENTILES = (50.0, 99.0)
#: Overruns are reported per this many scheduled ticks.
OVERRUN_RATE_TICKS = 10_000
_US_PER_S = 1e6


def _key(q: float) -> str:
    """50.0 -> 'p50', 99.9 -> 'p99_9'."""
    return "p" + f"{q:g}".replace(".", "_")


def _percentiles_us(x_s: np.ndarray, qs: tuple[float, ...]) -> dict[str, float]:
    """Percentiles (numpy's default, linear interpolation) and max, in microseconds; NaN if empty."""
    if x_s.size == 0:
        return {**{_key(q): math.nan for q in qs}, "max": math.nan}
    values = np.percentile(x_s, qs) * _US_PER_S
    out = {_key(q): float(v) for q, v in zip(qs, values)}
    out["max"] = float(np.max(x_s) * _US_PER_S)
    return out


@dataclass(frozen=True)
class TimingStats:
    """Timing of one scheduler run.

    The arrays hold the recorded window (the last ``capacity`` ticks of the
    run, see :class:`~bbw_sim.rt.scheduler.RateScheduler`); the counters cover
    the whole run.

    Attributes:
        period_s: base tick period.
        lateness_s: per executed tick, wake-up time minus deadline.
        compute_s: per executed tick, time all its tasks took.
        ticks_run: ticks executed in the whole run.
        ticks_missed: deadlines skipped when resynchronising (each is an overrun).
        compute_overruns: executed ticks whose compute time exceeded ``period_s``.
        max_resync_lateness_s: how far behind its deadline the loop was at the
            worst wake-up that led to skipping ticks (0 if none was skipped).
            Executed ticks are always less than a period late, so without this
            figure a long stall would show only as a count.
        task_compute_s: per task name, compute time of each call (recorded window).
    """

    period_s: float
    lateness_s: np.ndarray
    compute_s: np.ndarray
    ticks_run: int
    ticks_missed: int = 0
    compute_overruns: int = 0
    max_resync_lateness_s: float = 0.0
    task_compute_s: Mapping[str, np.ndarray] = field(default_factory=dict)

    @property
    def ticks_scheduled(self) -> int:
        """Deadlines that passed: executed plus missed ticks."""
        return self.ticks_run + self.ticks_missed

    @property
    def overruns(self) -> int:
        """Missed ticks plus executed ticks whose compute exceeded a period."""
        return self.ticks_missed + self.compute_overruns

    @property
    def overruns_per_10k(self) -> float:
        """Overruns per :data:`OVERRUN_RATE_TICKS` scheduled ticks (NaN if none scheduled)."""
        n = self.ticks_scheduled
        return self.overruns * OVERRUN_RATE_TICKS / n if n else math.nan

    def summary(self) -> dict[str, Any]:
        """Headline figures as a flat-ish dict (times in microseconds).

        Keys: ``ticks_run, ticks_missed, compute_overruns, overruns,
        overruns_per_10k, window_ticks, lateness_p50_us, lateness_p99_us,
        lateness_p99_9_us, lateness_max_us, resync_lateness_max_us,
        compute_p50_us, compute_p99_us, compute_max_us`` and ``tasks``:
        ``{name: {calls_in_window, compute_p50_us, compute_p99_us, compute_max_us}}``.
        """
        out: dict[str, Any] = {
            "period_us": self.period_s * _US_PER_S,
            "ticks_run": self.ticks_run,
            "ticks_missed": self.ticks_missed,
            "compute_overruns": self.compute_overruns,
            "overruns": self.overruns,
            "overruns_per_10k": self.overruns_per_10k,
            "window_ticks": int(self.lateness_s.size),
        }
        for k, v in _percentiles_us(self.lateness_s, LATENESS_PERCENTILES).items():
            out[f"lateness_{k}_us"] = v
        out["resync_lateness_max_us"] = self.max_resync_lateness_s * _US_PER_S
        for k, v in _percentiles_us(self.compute_s, COMPUTE_PERCENTILES).items():
            out[f"compute_{k}_us"] = v
        tasks: dict[str, dict[str, float | int]] = {}
        for name, arr in self.task_compute_s.items():
            t: dict[str, float | int] = {"calls_in_window": int(arr.size)}
            for k, v in _percentiles_us(arr, COMPUTE_PERCENTILES).items():
                t[f"compute_{k}_us"] = v
            tasks[name] = t
        out["tasks"] = tasks
        return out

    def format(self) -> str:
        """Plain multi-line text of :meth:`summary` (no colour, no rich)."""
        s = self.summary()
        lines = [
            f"ticks: {s['ticks_run']} run, {s['ticks_missed']} missed "
            f"(period {s['period_us']:.0f} us; percentiles over the last {s['window_ticks']})",
            f"overruns: {s['overruns']} = {s['ticks_missed']} missed + "
            f"{s['compute_overruns']} compute > period  ->  {s['overruns_per_10k']:.2f} per 10^4 ticks",
            "lateness us: p50 {lateness_p50_us:.1f}  p99 {lateness_p99_us:.1f}  "
            "p99.9 {lateness_p99_9_us:.1f}  max {lateness_max_us:.1f}".format(**s),
            "compute  us: p50 {compute_p50_us:.1f}  p99 {compute_p99_us:.1f}  max {compute_max_us:.1f}".format(**s),
        ]
        if self.ticks_missed:
            lines.append(f"worst resync: {s['resync_lateness_max_us']:.1f} us behind schedule")
        for name, t in s["tasks"].items():
            lines.append(
                f"  task {name}: {t['calls_in_window']} calls, compute us p50 "
                f"{t['compute_p50_us']:.1f}  p99 {t['compute_p99_us']:.1f}  max {t['compute_max_us']:.1f}"
            )
        return "\n".join(lines)
