"""The virtual Table 1 (README "Does the simulated driver behave like the paper's drivers?")."""

import numpy as np
import pytest
from scipy import stats

from bbw_sim.analysis.table1 import compare, mean_ci
from bbw_sim.bench.drivercheck import Job, run_job, table


def test_mean_ci_is_students():
    v = np.array([1.0, 2.0, 4.0, 3.5, 2.5])
    m, half = mean_ci(v)
    lo, hi = stats.t.interval(0.95, len(v) - 1, loc=v.mean(), scale=stats.sem(v))
    assert m == pytest.approx(v.mean()) and half == pytest.approx((hi - lo) / 2)
    w = v + 1.5
    assert compare(v, w) == pytest.approx(stats.ttest_ind(v, w, equal_var=True).pvalue)


def test_one_emergency_trial_gives_table1s_quantities_and_a_table():
    r = run_job(Job(4, "wet", 1, 0))
    assert r["emergency"] and not r["collided"]
    assert 0.05 < r["peak_stroke_m"] < 0.11 and 0.2 < r["peak_stroke_rate_m_s"] < 3.0 and r["phase_plane_area_m2_s"] > 0
    rows = [run_job(Job(m, road, 1, 0)) for m in (2, 3) for road in ("dry", "wet")] + [r, run_job(Job(4, "dry", 1, 0))]
    md = table(rows).splitlines()
    assert len(md) == 2 + 9 and md[2].startswith("| all | 2 | area")
