"""Table 1's phase-plane characteristics (bbw_sim/analysis/phaseplane.py) on closed-form trajectories."""

import math

import numpy as np
import pytest

from bbw_sim.analysis.phaseplane import phase_plane

DT = 1e-3


def test_a_cosine_press_has_its_closed_form_area_and_peaks():
    """x = A (1 - cos w t) / 2 for half a period, then held: peak A, peak speed A w / 2, area above
    the stroke axis = integral of v^2 dt = (A w / 2)^2 pi / (2 w)."""
    a, w = 0.09, 2 * math.pi * 2.0
    t = np.arange(0.0, 1.0, DT)
    x = np.where(t < math.pi / w, a * (1 - np.cos(w * t)) / 2, a)
    pp = phase_plane(t, x, onset_m=0.0)
    assert pp.peak_depression_m == pytest.approx(a)
    assert pp.peak_speed_m_s == pytest.approx(a * w / 2, rel=1e-3)
    assert pp.area_m2_s == pytest.approx((a * w / 2) ** 2 * math.pi / (2 * w), rel=2e-3)


def test_only_the_region_above_the_stroke_axis_counts_and_the_stop_ends_it():
    """A press, a release and a second press: the release (v < 0) adds nothing; after the stop row
    nothing counts."""
    t = np.arange(0.0, 3.0, DT)
    ramp = lambda t0: np.clip((t - t0) / 0.5, 0.0, 1.0)  # noqa: E731 - 0 -> 1 in 0.5 s
    x = 0.05 * ramp(0.0) - 0.05 * ramp(1.0) + 0.08 * ramp(2.0)
    stop = int(round(1.9 / DT))
    one = phase_plane(t, x, stop_index=stop, onset_m=0.0)
    assert one.peak_depression_m == pytest.approx(0.05)
    assert one.area_m2_s == pytest.approx(0.1**2 * 0.5, rel=0.01)  # v = 0.1 m/s for 0.5 s
    both = phase_plane(t, x, onset_m=0.0)
    assert both.peak_depression_m == pytest.approx(0.08)
    assert both.area_m2_s == pytest.approx(0.1**2 * 0.5 + 0.16**2 * 0.5, rel=0.01)


def test_no_braking_gives_zeros():
    t = np.arange(0.0, 1.0, DT)
    pp = phase_plane(t, np.zeros_like(t))
    assert (pp.area_m2_s, pp.peak_depression_m, pp.peak_speed_m_s) == (0.0, 0.0, 0.0)
    assert pp.normalised(0.1) == {"area": 0.0, "peak_depression": 0.0, "peak_speed": 0.0}
