"""Keeping the loop's ticks just after the rig's PedalState arrivals: :class:`PhaseLock`.

With the tick placed ``margin`` after each arrival, the MotorCommand answering
a PedalState leaves within the same period (the round trip stays well inside one
period; see the docs' benchmarks).
"""

from __future__ import annotations

#: s, the loop ticks this long after the rig's PedalState arrives (arrival jitter margin)
PHASE_MARGIN_S = 150e-6
#: s, re-align when the median age of the newest PedalState strays further
PHASE_TOLERANCE_S = 100e-6
#: ticks of PedalState ages per median
PHASE_WINDOW_TICKS = 100


class PhaseLock:
    """Keeps the loop's ticks just after the rig's PedalState arrivals (round trip < one period).

    Fed, each tick, the age of the newest PedalState (now minus its receive
    timestamp); every ``window`` ticks it compares the median age with the
    margin and returns the delay that puts the next ticks ``margin`` after
    the arrivals (never an earlier deadline: see RateScheduler.shift_phase).
    It also follows a rig whose clock drifts against ours.
    """

    def __init__(
        self,
        period_s: float,
        margin_s: float = PHASE_MARGIN_S,
        tolerance_s: float = PHASE_TOLERANCE_S,
        window: int = PHASE_WINDOW_TICKS,
    ) -> None:
        self.period_s = period_s
        self.margin_s = margin_s
        self.tolerance_s = tolerance_s
        self.window = window
        self._ages: list[float] = []
        self.shifts = 0

    def update(self, age_s: float) -> float:
        if not (0.0 <= age_s < 2.0 * self.period_s):
            return 0.0
        self._ages.append(age_s % self.period_s)
        if len(self._ages) < self.window:
            return 0.0
        self._ages.sort()
        med = self._ages[len(self._ages) // 2]
        self._ages.clear()
        if abs(med - self.margin_s) <= self.tolerance_s:
            return 0.0
        self.shifts += 1
        return (self.margin_s - med) % self.period_s
