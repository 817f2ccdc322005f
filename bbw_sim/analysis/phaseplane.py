"""The phase plane of the pedal depression (sec. 4.4, Fig. 12, Table 1) and its three characteristics.

The phase plane plots the pedal depression speed dx/dt against the pedal
travel x, from brake onset to the car's stop.  Table 1 characterises each plot by

* its area, "taken to include only the region above the pedal-depression axis":
  the integral of dx/dt over x where the pedal moves down, which is the
  integral of (dx/dt)^2 over time where dx/dt > 0 (m^2/s);
* the peak depression, max x (m);
* the peak depression speed, max dx/dt (m/s).

The paper prints them normalised without saying by what (its peak depressions
of 0.98-1.20 cannot be fractions of the 10 cm maximum stroke), so these are in
SI units; :func:`normalised` divides by a stroke scale (default the maximum
stroke) and says which it used.  dx/dt is the central difference of the logged
stroke (the stroke as measured, not the controller's filtered rate, whose lag
would shift the plot).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..phases import Phase

#: m, the stroke above which the driver is braking (brake onset)
ONSET_STROKE_M = 0.001


@dataclass(frozen=True)
class PhasePlane:
    x_m: np.ndarray  # stroke from brake onset to stop
    v_m_s: np.ndarray  # its rate
    area_m2_s: float
    peak_depression_m: float
    peak_speed_m_s: float

    def normalised(self, stroke_scale_m: float) -> dict[str, float]:
        """The three characteristics with strokes in units of ``stroke_scale_m`` (and time in s)."""
        s = stroke_scale_m
        return {
            "area": self.area_m2_s / (s * s),
            "peak_depression": self.peak_depression_m / s,
            "peak_speed": self.peak_speed_m_s / s,
        }


def phase_plane(
    t_s: np.ndarray, stroke_m: np.ndarray, stop_index: int | None = None, onset_m: float = ONSET_STROKE_M
) -> PhasePlane:
    """The phase plane of one trial from its logged time and stroke; ``stop_index`` is the row at
    which the car stopped (default: the end).  A trial without braking gives empty arrays and zeros."""
    t = np.asarray(t_s, dtype=float)
    x = np.asarray(stroke_m, dtype=float)
    end = len(x) if stop_index is None else min(len(x), stop_index + 1)
    pressed = np.flatnonzero(x[:end] > onset_m)
    if pressed.size == 0 or end - pressed[0] < 2:
        empty = np.empty(0)
        return PhasePlane(empty, empty, 0.0, 0.0, 0.0)
    i0 = pressed[0]
    xs, ts = x[i0:end], t[i0:end]
    v = np.gradient(xs, ts)
    down = np.where(v > 0.0, v, 0.0)
    # area above the stroke axis: sum of v dx over the downward strokes = integral of v^2 dt
    area = float(np.trapezoid(down * down, ts))
    return PhasePlane(xs, v, area, float(xs.max()), float(v.max()))


def fig12_curve(pp: PhasePlane) -> np.ndarray:
    """A trial's phase plane as Fig. 12 draws it: an (n, 2) array of (stroke mm, speed m/s)."""
    return np.column_stack((pp.x_m * 1e3, pp.v_m_s))


#: What Fig. 12 draws of some trials, known before the analysis (the study's sessions computed them):
#: curve_key(session folder, trial folder name) -> fig12_curve(the trial's phase plane).
KnownCurves = dict[tuple[str, str], np.ndarray]


def curve_key(session: str | Path, folder: str) -> tuple[str, str]:
    return os.path.realpath(session), folder


def trial_phase_plane(rows: dict[str, np.ndarray]) -> PhasePlane:
    """The phase plane of a logged trial (its ``t_s``, ``pedal_stroke_m`` and ``phase`` columns),
    from brake onset to the first row at which the car stopped (phase STOPPED)."""
    stopped = np.flatnonzero(np.asarray(rows["phase"]) == int(Phase.STOPPED))
    return phase_plane(rows["t_s"], rows["pedal_stroke_m"], int(stopped[0]) if stopped.size else None)
