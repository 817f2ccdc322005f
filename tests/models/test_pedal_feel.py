"""Pedal feel (sec. 2.1) and what the five models do to it (sec. 4.2)."""

import numpy as np
import pytest

from bbw_sim.analysis.sysid import fit_booster_feel, fit_linear_feel
from bbw_sim.models.impedance import ControllerState, ImpedanceController
from bbw_sim.models.pedal_feel import BoosterFeel, LinearFeel, TableFeel, booster_force_array
from bbw_sim.models.systems import brake_system

RNG_SEED = 20050113
NOISE_N = 2.0  # N, force-sensor noise (1 sigma) in the synthetic data


def synthetic_strokes(n=4000):
    """Pedal applications like those of sec. 2.1's experiments: stroke 0..0.1 m, rate -0.5..1.5 m/s."""
    rng = np.random.default_rng(RNG_SEED)
    x = rng.uniform(0.0, 0.1, n)
    xd = rng.uniform(-0.5, 1.5, n)
    return rng, x, xd


def test_least_squares_recovers_eq10():
    """Eq. 10 from noisy data: C1 and C2 within 1% (2 N noise, 4000 samples)."""
    true = LinearFeel(2000.0, 60.0)
    rng, x, xd = synthetic_strokes()
    f = np.array([true.force(a, b) for a, b in zip(x, xd)]) + rng.normal(0, NOISE_N, x.size)
    fit = fit_linear_feel(x, xd, f)
    assert fit.params[0] == pytest.approx(true.c1, rel=0.01)
    assert fit.params[1] == pytest.approx(true.c2, rel=0.01)
    assert fit.rms_residual_n == pytest.approx(NOISE_N, rel=0.1)


EQ8_NOISE_N = 0.5  # N, a good pedal force sensor (0.2% of full scale)
EQ8_SAMPLES = 10_000  # 10 s of 1 kHz data


def test_least_squares_recovers_eq8(cfg):
    """Eq. 8 from noisy data (0.5 N noise, 10^4 samples; C3 held at its true value, since eq. 8
    is invariant to scaling C1..C5 together).

    Tolerances, stated: the surface itself within 0.25 N rms; the terms that shape it
    near the end of travel and in damping (C4, C5, C7, C8, C9) within 3%; the vacuum-chamber
    group (C1, C2, C6) within 30% -- over 0..0.1 m the term -C1/(C2 + C3 x) is nearly
    linear and trades off against C6 + C7 x (measured: up to 20% over 8 seeds)."""
    c = cfg.pedal.feels["booster"]
    true = BoosterFeel(c.c1, c.c2, c.c3, c.c4, c.c5, c.c6, c.c7, c.c8, c.c9)
    rng = np.random.default_rng(RNG_SEED)
    x = rng.uniform(0.0, 0.1, EQ8_SAMPLES)
    xd = rng.uniform(-0.5, 1.5, EQ8_SAMPLES)
    f = booster_force_array(true.params(), x, xd) + rng.normal(0, EQ8_NOISE_N, x.size)
    fit = fit_booster_feel(x, xd, f, c3=true.c3)
    got = dict(zip(fit.names, fit.params))
    want = dict(zip(fit.names, true.params()))
    for k in ("c4", "c5", "c7", "c8", "c9"):
        assert got[k] == pytest.approx(want[k], rel=0.03), k
    for k in ("c1", "c2", "c6"):
        assert got[k] == pytest.approx(want[k], rel=0.30), k
    assert got["c3"] == true.c3
    xs, vs = np.meshgrid(np.linspace(0, 0.1, 21), np.linspace(-0.5, 1.5, 21))
    err = booster_force_array(fit.params, xs, vs) - booster_force_array(true.params(), xs, vs)
    assert np.sqrt(np.mean(err**2)) < 0.25
    assert fit.rms_residual_n == pytest.approx(EQ8_NOISE_N, rel=0.05)


def test_table_surface_interpolates_bilinearly(cfg):
    """A tabulated surface is exact at its nodes and exact between them for a bilinear F."""
    bil = LinearFeel(1500.0, 40.0)  # F linear in x and dx/dt: bilinear interpolation is exact
    table = TableFeel.from_surface(bil, np.linspace(0, 0.1, 6), np.linspace(-1, 2, 4))
    rng = np.random.default_rng(1)
    for x, v in zip(rng.uniform(0, 0.1, 200), rng.uniform(-1, 2, 200)):
        assert table.force(x, v) == pytest.approx(bil.force(x, v), abs=1e-9)
    c = cfg.pedal.feels["booster"]
    b8 = BoosterFeel(c.c1, c.c2, c.c3, c.c4, c.c5, c.c6, c.c7, c.c8, c.c9)
    t8 = TableFeel.from_surface(b8, np.linspace(0, 0.1, 11), np.linspace(-1, 2, 7))
    for x in np.linspace(0, 0.1, 11):
        assert t8.force(x, 0.5) == pytest.approx(b8.force(x, 0.5), rel=1e-12)
    # clamped outside the grid
    assert t8.force(0.2, 0.0) == pytest.approx(b8.force(0.1, 0.0))


def _rendered(cfg, model, x, xd, abs_active, wet, t=0.0):
    system = brake_system(cfg.models, cfg.pedal, model, cfg.control_rate_hz)
    scale = system.stiffness_scale(abs_active, wet)
    return system.feel.impedance(x, xd, scale), scale


@pytest.mark.parametrize("model", [1, 2, 3, 4, 5])
@pytest.mark.parametrize("abs_active", [False, True])
@pytest.mark.parametrize("wet", [False, True])
def test_models_3_and_4_halve_stiffness_exactly_when_they_should(cfg, model, abs_active, wet):
    """Model 3: stiffness -50% while ABS is active; Model 4: -50% on a wet/icy road; others never.
    The stiffness dF/dx is halved exactly; the damping part is untouched."""
    system = brake_system(cfg.models, cfg.pedal, 1, cfg.control_rate_hz)
    nominal = system.feel.surface
    soft = (model == 3 and abs_active) or (model == 4 and wet)
    want = 0.5 if soft else 1.0
    h = 1e-6
    for x in (0.02, 0.05, 0.08):
        f_hi, s = _rendered(cfg, model, x + h, 0.0, abs_active, wet)
        f_lo, _ = _rendered(cfg, model, x - h, 0.0, abs_active, wet)
        k = (f_hi - f_lo) / (2 * h)
        k_nom = (nominal.force(x + h, 0.0) - nominal.force(x - h, 0.0)) / (2 * h)
        assert s == want
        assert k == pytest.approx(want * k_nom, rel=1e-6)
        damp = _rendered(cfg, model, x, 0.4, abs_active, wet)[0] - _rendered(cfg, model, x, 0.0, abs_active, wet)[0]
        assert damp == pytest.approx(nominal.force(x, 0.4) - nominal.force(x, 0.0), rel=1e-9)


# Model 2's ABS pulsation (it follows the ABS pressure cycle), Model 5's filter and Models 1, 3, 4
# without it: tests/models/test_pedal_cues.py.


def test_controller_limits_torque_and_slew(cfg):
    system = brake_system(cfg.models, cfg.pedal, 1, cfg.control_rate_hz)
    ctrl = ImpedanceController.from_config(system, cfg.controller, cfg.dt)
    c = cfg.controller
    s = ControllerState()
    prev = 0.0
    for k in range(200):  # a violent stroke step and a huge velocity
        s, out = ctrl.step(s, 0.1 if k > 5 else 0.0, k * cfg.dt, False, False)
        assert abs(out.torque_nm) <= c.max_torque_nm + 1e-9
        assert abs(out.torque_nm - prev) <= c.max_slew_nm_per_s * cfg.dt + 1e-9
        prev = out.torque_nm
    s, out = ctrl.step(s, 0.05, 1.0, False, False, enabled=False)
    assert out.torque_nm == 0.0  # disabled: zero at once, no slew


def test_rendered_torque_is_force_times_lever_arm(cfg):
    system = brake_system(cfg.models, cfg.pedal, 1, cfg.control_rate_hz)
    ctrl = ImpedanceController.from_config(system, cfg.controller, cfg.dt)
    s = ControllerState()
    for k in range(2000):
        s, out = ctrl.step(s, 0.04, k * cfg.dt, False, False)
    assert out.velocity_m_s == pytest.approx(0.0, abs=1e-9)
    assert out.force_n == pytest.approx(system.feel.surface.force(0.04, 0.0))
    assert out.torque_nm == pytest.approx(out.force_n * cfg.controller.lever_arm_m)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_model_3_stays_soft_until_the_pedal_is_released(cfg, seed):
    """Model 3 softens on ABS activation and stays soft until the driver releases the pedal below
    soft_until_release_m: ABS switching off at the end of the stop (below min_speed_m_s) does not
    re-stiffen the pedal under the foot."""
    from bbw_sim.timebase.simulated import run_trial
    from bbw_sim.trial import TrialSpec

    rows = []
    run_trial(cfg, TrialSpec(3, "emergency-dry", seed), on_row=rows.append)
    scale = np.array([r.stiffness_scale for r in rows])
    stroke = np.array([r.pedal_stroke_m for r in rows])
    abs_on = np.array([r.abs_active for r in rows])
    release = cfg.models.models[3].soft_until_release_m
    assert abs_on.any() and (scale == 0.5).any()
    off = np.flatnonzero((abs_on[1:] == 0) & (abs_on[:-1] == 1)) + 1  # ABS switching off
    assert off.size and np.all(scale[off] == 0.5), "ABS switching off re-stiffened the pedal"
    stiffened = np.flatnonzero((scale[1:] == 1.0) & (scale[:-1] == 0.5)) + 1
    assert np.all(stroke[stiffened] < release), "the pedal re-stiffened under the foot"
    first = int(np.argmax(abs_on > 0))
    assert np.all(scale[:first] == 1.0)  # nominal until ABS activates
