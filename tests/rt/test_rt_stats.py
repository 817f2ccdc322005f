"""TimingStats: percentiles against numpy, overrun rates, formatting."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from bbw_sim.rt import TimingStats

PERIOD_S = 1e-3


def make(lateness_s: np.ndarray, compute_s: np.ndarray, **kw) -> TimingStats:
    return TimingStats(period_s=PERIOD_S, lateness_s=lateness_s, compute_s=compute_s, ticks_run=lateness_s.size, **kw)


def test_percentiles_match_numpy_on_a_synthetic_array() -> None:
    rng = np.random.default_rng(20050101)
    lateness = rng.exponential(20e-6, 10_000)
    lateness[123] = 900e-6  # one spike
    compute = rng.gamma(4.0, 25e-6, 10_000)
    s = make(lateness, compute).summary()
    exp_l = np.percentile(lateness, [50, 99, 99.9]) * 1e6
    exp_c = np.percentile(compute, [50, 99]) * 1e6
    assert s["lateness_p50_us"] == pytest.approx(exp_l[0])
    assert s["lateness_p99_us"] == pytest.approx(exp_l[1])
    assert s["lateness_p99_9_us"] == pytest.approx(exp_l[2])
    assert s["lateness_max_us"] == pytest.approx(900.0)
    assert s["compute_p50_us"] == pytest.approx(exp_c[0])
    assert s["compute_p99_us"] == pytest.approx(exp_c[1])
    assert s["compute_max_us"] == pytest.approx(compute.max() * 1e6)
    assert s["window_ticks"] == 10_000


def test_known_small_array() -> None:
    # 0..100 us: p50 = 50, p99 = 99, p99.9 = 99.9 (linear interpolation), max 100
    lat = np.arange(101) * 1e-6
    s = make(lat, lat).summary()
    assert s["lateness_p50_us"] == pytest.approx(50.0)
    assert s["lateness_p99_us"] == pytest.approx(99.0)
    assert s["lateness_p99_9_us"] == pytest.approx(99.9)
    assert s["lateness_max_us"] == pytest.approx(100.0)


@settings(max_examples=50, deadline=None)
@given(arrays(np.float64, st.integers(1, 500), elements=st.floats(0, 5e-3)))
def test_percentiles_match_numpy_for_any_array(x: np.ndarray) -> None:
    s = make(x, x).summary()
    for q, key in ((50, "p50"), (99, "p99"), (99.9, "p99_9")):
        assert s[f"lateness_{key}_us"] == pytest.approx(np.percentile(x, q) * 1e6)
    assert s["lateness_max_us"] == pytest.approx(x.max() * 1e6)
    assert s["lateness_p50_us"] <= s["lateness_p99_us"] <= s["lateness_p99_9_us"] <= s["lateness_max_us"]


def test_overruns_per_10k_ticks() -> None:
    lat = np.zeros(19_990)
    st_ = make(lat, lat, ticks_missed=10, compute_overruns=5)
    assert st_.ticks_scheduled == 20_000
    assert st_.overruns == 15
    assert st_.overruns_per_10k == pytest.approx(7.5)
    assert st_.summary()["overruns_per_10k"] == pytest.approx(7.5)


def test_empty_run_gives_nan_not_an_error() -> None:
    e = np.zeros(0)
    st_ = make(e, e)
    s = st_.summary()
    assert math.isnan(s["lateness_p99_us"]) and math.isnan(s["overruns_per_10k"])
    assert "ticks: 0 run" in st_.format()


def test_format_is_plain_text_without_a_mean() -> None:
    lat = np.linspace(0, 1e-4, 1000)
    text = make(lat, lat, task_compute_s={"control": lat, "display": lat[::50]}).format()
    assert "p99.9" in text and "per 10^4 ticks" in text
    assert "task control" in text and "task display" in text
    assert "mean" not in text.lower() and "avg" not in text.lower()
    assert "\x1b" not in text  # no terminal escapes
