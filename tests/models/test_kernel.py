"""One model code, two ways to run it (bbw_sim/kernel.py): a whole trial compiled by numba
in one call gives the rows, events and summary of the same trial stepped tick by tick in Python.

The compiled trial is :func:`bbw_sim.trial.fastloop.trial_loop`; the tick-by-tick one is
:class:`~bbw_sim.trial.SimCore` and :class:`~bbw_sim.trial.PlantCore` driven from Python, as the
real-time loop and the virtual plant drive them.  Under CI numba is a required part: no skip.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from bbw_sim.config import load_config
from bbw_sim.kernel import compiled, jit_enabled, kernels
from bbw_sim.models.brake import BrakeChain, BrakeState, brake_step
from bbw_sim.models.driver import Mode
from bbw_sim.timebase.simulated import run_trial
from bbw_sim.trial import COLUMNS, TrialSpec

CFG = load_config()
#: the relative difference allowed between the two forms (they agree bit for bit today)
REL_TOL = 1e-9
# every model on every road and lead behaviour, and a few drivers of the population
CASES = [
    (m, f"{lead}-{road}", seed, driver)
    for m, (lead, road, seed, driver) in zip(
        (1, 2, 3, 4, 5, 2, 3, 4),
        (
            ("emergency", "dry", 1, 0),
            ("emergency", "wet", 2, 1),
            ("emergency", "wet", 3, 2),
            ("gentle", "wet", 4, 3),
            ("emergency", "dry", 5, 4),
            ("gentle", "dry", 6, 5),
            ("gentle", "dry", 7, 6),
            ("emergency", "dry", 8, 7),
        ),
    )
]


def test_numba_is_there_and_on():
    assert jit_enabled(), "numba is a dependency (pyproject.toml); BBW_SIM_JIT must not be 0 in the tests"


def _run(spec: TrialSpec, compiled_: bool):
    rows: list = []
    events: list = []
    res = run_trial(CFG, spec, on_rows=rows.append, on_event=events.append, compiled=compiled_)
    return res, rows[0], events


@pytest.mark.parametrize("model,situation,seed,driver", CASES)
def test_a_compiled_trial_is_the_python_trial(model, situation, seed, driver):
    spec = TrialSpec(model, situation, seed, driver)
    py, py_rows, py_events = _run(spec, False)
    jit, jit_rows, jit_events = _run(spec, True)
    assert jit_rows.shape == py_rows.shape == (py.rows, len(COLUMNS))
    both = np.isfinite(py_rows)
    assert np.array_equal(both, np.isfinite(jit_rows)), "NaN in different places"
    scale = np.maximum(np.abs(py_rows[both]), 1.0)
    worst = np.max(np.abs(jit_rows[both] - py_rows[both]) / scale)
    assert worst <= REL_TOL, f"largest relative difference {worst:g}"
    assert [(e.name, e.t_s) for e in jit_events] == [(e.name, e.t_s) for e in py_events]
    for a, b in zip(jit_events, py_events):
        assert a.fields == pytest.approx(b.fields, rel=REL_TOL)
    for key, value in py.summary.items():
        other = jit.summary[key]
        if isinstance(value, float) and math.isnan(value):
            assert math.isnan(other), key
        elif isinstance(value, float):
            assert other == pytest.approx(value, rel=REL_TOL), key
        else:
            assert other == value, key


def test_the_cases_exercise_what_they_are_meant_to():
    """The comparison above covers ABS cycling, a softened pedal, the filtered pulsation, an emergency
    reach and normal braking: otherwise it would prove little."""
    modes, abs_cycles, soft = set(), 0, False
    for model, situation, seed, driver in CASES:
        res, rows, _ = _run(TrialSpec(model, situation, seed, driver), True)
        modes.add(res.summary["driver_mode"])
        abs_cycles += res.summary["abs_cycles"]
        soft |= bool((rows[:, COLUMNS.index("stiffness_scale")] != 1.0).any())
    assert abs_cycles > 0 and soft
    assert Mode.STOPPED.name in modes
    emergencies = [_run(TrialSpec(m, s, seed, d), True)[0].summary["driver_emergency_t_s"] for m, s, seed, d in CASES]
    assert any(t is not None for t in emergencies) and any(t is None for t in emergencies)


def test_a_kernel_compiled_alone_agrees_with_python():
    """One kernel called directly in both forms: the ABS state machine through a dump and a rebuild."""
    chain = BrakeChain.from_config(CFG.brake, CFG.dt, True)
    fast = compiled(brake_step)
    s_py = s_jit = BrakeState()
    for k in range(3000):
        slip = 0.3 if (k // 200) % 2 else 0.05  # the wheel slips and recovers, again and again
        s_py = brake_step(chain, s_py, 0.08, slip, 20.0)
        s_jit = fast(chain, s_jit, 0.08, slip, 20.0)
        assert tuple(s_jit) == pytest.approx(tuple(s_py), rel=REL_TOL)
    assert s_py.abs_cycles > 3


def test_every_kernel_is_registered_once_by_its_module():
    names = kernels()
    assert "bbw_sim.trial.fastloop.trial_loop" in names and "bbw_sim.trial.core.sim_tick" in names
    assert all(fn.__module__.startswith("bbw_sim.") for fn in names.values())


def test_the_compiled_row_store_writes_every_column():
    import inspect

    from bbw_sim.trial.fastloop import _store

    src = inspect.getsource(_store)
    assert [f"cols[{j}, k] = r[{j}]" in src for j in range(len(COLUMNS))] == [True] * len(COLUMNS)
    assert src.count("cols[") == len(COLUMNS)
