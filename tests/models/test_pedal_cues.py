"""The ABS cue at the pedal (sec. 4.2): Model 2's pulsation follows the ABS pressure cycle, Model 5's
filter leaves nothing a foot can feel, Models 1, 3 and 4 have none.

The law (bbw_sim/models/pedal_feel.py, config/pedal.yaml ``vibration``): a return-pump ABS pushes the
pedal back while the wheel pressure P falls (dump: the pump returns the wheel's fluid to the master
cylinder) and lets it sink while P rises (rebuild: master-cylinder fluid flows to the wheel),
F_vib = G (-dP/dt) / P_lock.  Each trial row logs the overlay (``vibration_n``) computed from the
brake state that the same row logs (``brake_pressure_pa``), so the row-to-row pressure change is
the one the law saw.
"""

import math

import numpy as np
import pytest

from bbw_sim.models.brake import BrakeChain, BrakeState
from bbw_sim.models.impedance import ControllerState, ImpedanceController
from bbw_sim.models.systems import brake_system
from bbw_sim.models.tyre import Burckhardt
from bbw_sim.models.vehicle import WheelParams, WheelState, step_wheel
from bbw_sim.timebase.simulated import run_trial
from bbw_sim.trial import TrialSpec

SITUATION, SEED = "emergency-wet", 1
MIN_CYCLES = 10  # an emergency stop on a wet road cycles the ABS tens of times (~10 Hz for seconds)
N_WINDOWS = 4  # the ABS cycle speeds up as the car slows: compare frequencies window by window
# Model 5's filter (config/pedal.yaml vibration_filter): "second-order Butterworth low-pass", -32 dB at
# the slowest ABS cycle of an emergency stop
BUTTER_ORDER = 2
ABS_SLOWEST_HZ = 6.5
# The controller and scipy run the same recursion in float64 from the same design, so they differ by
# rounding only: measured 2e-14 of the peak input (tick by tick) and 1e-12 (gain).  1e-9 leaves room
# for an equivalent evaluation order (a compiled kernel may fuse multiply-adds) and is still 1e5
# below what a 0.1 % change of the cutoff or of Q does (1e-4 of the peak, 1e-3 of the gain).
ROUNDING_OF_PEAK = 1e-9
GAIN_RTOL = 1e-9
SETTLE_TAUS = 40  # the sine drive's start-up transient, e^-40 = 4e-18 of it left: below rounding
FIT_PERIODS = 8  # the steady-state amplitude from a least-squares sine fit over this many periods
LOCK_PA = 5.0e6  # Pa, P_lock of the sine drive (any: the overlay G (-dP/dt) / P_lock is linear in P)
SWING = 0.2  # the wheel pressure swings +-20 % about P_lock (any, likewise)
HELD_STROKE_M = 0.05  # m, the stroke at the controllers (any: the overlay does not depend on it)


@pytest.fixture(scope="module")
def trials(cfg):
    """Model -> (summary, columns) of one simulated-time emergency trial on a wet road."""
    out = {}
    for model in (1, 2, 3, 4, 5):
        rows = []
        res = run_trial(cfg, TrialSpec(model, SITUATION, SEED), on_row=rows.append)
        cols = {
            k: np.array([getattr(r, k) for r in rows], dtype=float)
            for k in ("t_s", "vibration_n", "abs_active", "brake_pressure_pa", "pedal_force_n")
        }
        cols["abs_active"] = cols["abs_active"] > 0
        out[model] = (res.summary, cols)
    return out


def _dump_alpha(cfg):
    """The fraction of the wheel pressure the dump valve releases per tick (brake.py, exact ZOH)."""
    return 1.0 - math.exp(-cfg.dt / cfg.brake.abs.dump_time_constant_s)


def _dump_onsets(cfg, c):
    """Row indices where a dump starts: the wheel pressure begins to fall at the dump valve's rate
    (P -= alpha P per tick; we take half of it), while ABS is active.  From the pressure alone."""
    p = c["brake_pressure_pa"]
    fall = np.r_[False, (p[:-1] - p[1:]) >= 0.5 * _dump_alpha(cfg) * p[:-1]] & c["abs_active"]
    return np.nonzero(fall[1:] & ~fall[:-1])[0] + 1


def _dominant_hz(x, dt):
    """Frequency of the largest spectral peak of ``x`` (mean removed, Hann window, zero-padded)."""
    n = 1 << 16
    s = np.abs(np.fft.rfft((x - x.mean()) * np.hanning(x.size), n))
    return np.fft.rfftfreq(n, dt)[np.argmax(s)]


def _active(trials, model):
    summary, c = trials[model]
    assert summary["abs_cycles"] >= MIN_CYCLES, f"model {model}: ABS cycled {summary['abs_cycles']} times only"
    return summary, c


def test_one_push_back_per_abs_cycle(cfg, trials):
    """Every dump of the ABS, and only a dump, kicks the pedal back: the overlay rises above half the
    dump-onset kick exactly once per ABS cycle, at the tick the wheel pressure starts to fall."""
    summary, c = _active(trials, 2)
    f = c["vibration_n"]
    kick_n = cfg.pedal.vibration.gain_n_s * _dump_alpha(cfg) / cfg.dt  # G (-dP/dt)/P_lock at P = P_lock
    kicks = np.nonzero((f[1:] > 0.5 * kick_n) & (f[:-1] <= 0.5 * kick_n))[0] + 1
    dumps = _dump_onsets(cfg, c)
    assert dumps.size == summary["abs_cycles"]
    np.testing.assert_array_equal(kicks, dumps)


def test_pulsation_frequency_is_the_abs_cycle_frequency(cfg, trials):
    """The dominant frequency of the overlay is the ABS cycle frequency (dumps per second), window by
    window as the cycle speeds up towards the end of the stop, within the window's frequency
    resolution 1/T; and over the whole ABS episode it is near abs_cycles / ABS-active time."""
    summary, c = _active(trials, 2)
    t, f, dt = c["t_s"], c["vibration_n"], cfg.dt
    dumps = t[_dump_onsets(cfg, c)]
    edges = np.linspace(dumps[0], dumps[-1], N_WINDOWS + 1)
    for lo, hi in zip(edges, edges[1:]):
        w = (t >= lo) & (t < hi)
        cycle_hz = np.count_nonzero((dumps >= lo) & (dumps < hi)) / (hi - lo)
        assert _dominant_hz(f[w], dt) == pytest.approx(cycle_hz, abs=1.0 / (hi - lo)), (lo, hi)
    on = c["abs_active"]
    abs_hz = summary["abs_cycles"] / (np.count_nonzero(on) * dt)
    assert _dominant_hz(f[on], dt) == pytest.approx(abs_hz, rel=0.15)  # the chirp spreads it: 6-13 Hz


def test_pulsation_amplitude_is_the_configured_one(cfg, trials):
    """Per ABS cycle the overlay swings from the dump-onset push-back G alpha/dt (the wheel pressure
    falls from P_lock by alpha P_lock in the first dump tick) to the rebuild's sink -G rebuild_rate
    (the inlet valve raises P by rebuild_rate P_lock per second)."""
    _, c = _active(trials, 2)
    g, f = cfg.pedal.vibration.gain_n_s, c["vibration_n"]
    push_n = g * _dump_alpha(cfg) / cfg.dt
    sink_n = g * cfg.brake.abs.rebuild_rate_1_s
    d = _dump_onsets(cfg, c)
    cycles = [f[i:j] for i, j in zip(d, d[1:])]
    assert np.median([x.max() for x in cycles]) == pytest.approx(push_n, rel=0.01)
    assert np.median([-x.min() for x in cycles]) == pytest.approx(sink_n, rel=0.01)
    assert np.median([np.ptp(x) for x in cycles]) == pytest.approx(push_n + sink_n, rel=0.01)


def test_push_back_while_the_wheel_pressure_is_low(cfg, trials):
    """The pedal is pushed back while the wheel pressure falls and sinks while it rises; so the fluid
    returned to the master cylinder, the running integral of the overlay, is largest where the wheel
    pressure is lowest: a negative correlation."""
    _, c = _active(trials, 2)
    on, f, p = c["abs_active"], c["vibration_n"], c["brake_pressure_pa"]
    dp = np.r_[0.0, np.diff(p)]
    moving = on & (np.abs(f) > 0.0)
    assert np.all(np.sign(f[moving]) == -np.sign(dp[moving]))
    returned_n_s = np.cumsum(np.where(on, f, 0.0)) * cfg.dt
    assert np.corrcoef(returned_n_s[on], p[on])[0, 1] < -0.8


def test_no_pulsation_without_abs(trials):
    """The overlay is exactly zero whenever ABS is not active (Model 2), before and after the stop."""
    _, c = _active(trials, 2)
    off = ~c["abs_active"]
    assert off.any()
    assert np.all(c["vibration_n"][off] == 0.0)


def test_model5_residual_is_imperceptible_and_small_against_model2(cfg, trials):
    """Model 5 (the pulsation filtered out): what its low-pass leaves during ABS stays below the force
    JND (force_jnd_fraction of the pedal force, Weber), which Model 2's pulsation exceeds; and it is
    less than cutoff_hz / f_ABS of Model 2's swing (the filter takes the cycle down by (fc/f)^2; what
    passes is the slow drift of the lock pressure from cycle to cycle).  A one-sided push-back
    (P_lock - P) / P_lock would leave a steady push-back and fail the ratio."""
    summary2, c2 = _active(trials, 2)
    _, c5 = _active(trials, 5)
    jnd = cfg.pedal.vibration_filter.force_jnd_fraction
    on2, on5 = c2["abs_active"], c5["abs_active"]
    pp2 = np.ptp(c2["vibration_n"][on2])
    pp5 = np.ptp(c5["vibration_n"][on5])
    assert pp2 > jnd * c2["pedal_force_n"][on2].mean(), "Model 2's cue must be perceptible"
    assert pp5 < jnd * c5["pedal_force_n"][on5].mean(), "Model 5's residual must be imperceptible"
    f_abs = summary2["abs_cycles"] / (np.count_nonzero(on2) * cfg.dt)
    assert pp5 < cfg.pedal.vibration_filter.cutoff_hz / f_abs * pp2


@pytest.mark.parametrize("model", [1, 3, 4])
def test_models_without_vibration_have_none(cfg, trials, model):
    """models.yaml gives Models 1, 3 and 4 ``vibration: none``: the overlay is zero throughout, also
    while the ABS of Models 3 and 4 cycles."""
    assert cfg.models.models[model].vibration == "none"
    summary, c = trials[model]
    if cfg.models.models[model].abs:
        assert summary["abs_cycles"] >= MIN_CYCLES
    assert np.all(c["vibration_n"] == 0.0)


def _model_controllers(cfg):
    """The controllers of Models 2 (the pulsation as is) and 5 (the pulsation low-passed), as the
    trial builds them from the config."""
    return {
        m: ImpedanceController.from_config(
            brake_system(cfg.models, cfg.pedal, m, cfg.control_rate_hz), cfg.controller, cfg.dt
        )
        for m in (2, 5)
    }


def test_model5_is_model2_through_the_butterworth_low_pass(cfg):
    """Open loop, one ABS stop (full pedal, wet road, the real brake chain) fed to the controllers of
    Models 2 and 5 at a held stroke: Model 5's overlay is Model 2's through the configured
    second-order Butterworth low-pass, tick by tick, as scipy.signal designs and runs it
    (``butter`` of order 2 at cutoff_hz for the control rate, ``lfilter``)."""
    from scipy import signal

    dt, road = cfg.dt, "wet"
    tyre = Burckhardt.from_config(cfg.vehicle.surfaces[road])
    wp = WheelParams.from_config(cfg.vehicle)
    chain = BrakeChain.from_config(cfg.brake, dt, abs_enabled=True)
    ctrl = _model_controllers(cfg)
    cs = {m: ControllerState() for m in ctrl}
    w, b = WheelState.rolling(100 / 3.6, wp.radius_m), BrakeState()
    vib = {2: [], 5: []}
    k = 0
    while w.v_m_s > 0.0 and k < 60_000:
        for m in ctrl:
            cs[m], out = ctrl[m].step(
                cs[m], HELD_STROKE_M, k * dt, b.abs_active, False, True, b.wheel_pressure_pa, b.lock_pressure_pa
            )
            vib[m].append(out.vibration_n)
        b = chain.step(b, 0.10, w.slip, w.v_m_s)
        w = step_wheel(wp, tyre, w, b.brake_torque_nm, 0.0, dt)
        k += 1
    assert b.abs_cycles >= MIN_CYCLES
    assert np.ptp(vib[2]) > 0.0
    num, den = signal.butter(BUTTER_ORDER, cfg.pedal.vibration_filter.cutoff_hz, btype="low", fs=cfg.control_rate_hz)
    want = signal.lfilter(num, den, vib[2])
    peak = np.max(np.abs(vib[2]))
    np.testing.assert_allclose(vib[5], want, rtol=0.0, atol=ROUNDING_OF_PEAK * peak)


@pytest.mark.parametrize("at", ["cutoff", "slowest ABS cycle"])
def test_model5_filter_gain_is_the_butterworth_magnitude(cfg, at):
    """The controllers of Models 2 and 5 driven by a wheel pressure that swings sinusoidally at f
    (ABS active): in the steady state Model 5's overlay is Model 2's scaled by the magnitude of the
    digital Butterworth low-pass of order n = 2 (bilinear, cutoff pre-warped, as scipy designs it),
    |H(f)|^2 = 1 / (1 + (tan(pi f / fs) / tan(pi fc / fs))^(2n)): 1/sqrt(2) at the cutoff whatever
    n, and -32.5 dB at the slowest ABS cycle, which only n = 2 at fc gives.  The overlay is linear
    in the pressure, so the swing's size does not matter."""
    fc, fs, dt = cfg.pedal.vibration_filter.cutoff_hz, cfg.control_rate_hz, cfg.dt
    f = fc if at == "cutoff" else ABS_SLOWEST_HZ
    ctrl = _model_controllers(cfg)
    cs = {m: ControllerState() for m in ctrl}
    # the transient decays as exp(-t / tau), tau = 1 / (zeta 2 pi fc), zeta = 1/sqrt(2) (the poles)
    n_settle = round(SETTLE_TAUS / (2.0 * math.pi * fc / math.sqrt(2.0)) * fs)
    n_fit = round(FIT_PERIODS / f * fs)
    vib = {m: np.empty(n_settle + n_fit) for m in ctrl}
    for k in range(n_settle + n_fit):
        p = LOCK_PA * (1.0 + SWING * math.sin(2.0 * math.pi * f * k * dt))
        for m in ctrl:
            cs[m], out = ctrl[m].step(cs[m], HELD_STROKE_M, k * dt, True, False, True, p, LOCK_PA)
            vib[m][k] = out.vibration_n
    wt = 2.0 * math.pi * f * dt * np.arange(n_settle, n_settle + n_fit)
    basis = np.column_stack([np.sin(wt), np.cos(wt)])
    amp = {m: np.hypot(*np.linalg.lstsq(basis, vib[m][n_settle:], rcond=None)[0]) for m in ctrl}
    if at == "cutoff":
        want = 1.0 / math.sqrt(2.0)
    else:
        want = 1.0 / math.sqrt(1.0 + (math.tan(math.pi * f / fs) / math.tan(math.pi * fc / fs)) ** (2 * BUTTER_ORDER))
    assert amp[5] / amp[2] == pytest.approx(want, rel=GAIN_RTOL)
