"""Physics of the vehicle, brake chain and ABS against closed forms and the paper."""

import math

import numpy as np
import pytest

from bbw_sim.models.brake import BrakeChain, BrakeState, FirstOrderLag
from bbw_sim.models.systems import brake_system
from bbw_sim.models.tyre import Burckhardt
from bbw_sim.models.vehicle import Cruise, WheelParams, WheelState, slip_ratio, step_wheel
from bbw_sim.trial import VehicleWorld

FULL_STROKE_M = 0.10
V0 = 100 / 3.6
# m, float64 rounding of a locked stop's sum over 10^4-10^5 sub-steps: against the exact sum at most
# 5e-10 m measured (snow, 298 m); this allows 20 times that, and is a quarter of the smallest h^2 a / 8
# (snow: 4e-8 m)
ROUNDING_M = 1e-8
# The ABS cycle frequency, one over the mean time between dump onsets: the paper's "around 10 Hz"
# (sec. 4.1.2) read as 10 Hz +- 25 %.  Measured from 100 km/h: 10.6-10.9 Hz dry (held 80-100 mm),
# 8.5 Hz wet (40-100 mm), so 1.6 Hz below the top and 0.95 Hz above the bottom.
ABS_HZ = (7.5, 12.5)


def full_pedal_stop(cfg, road, abs_enabled, stroke=FULL_STROKE_M, deeper_at_s=None, deeper_m=None):
    """Held pedal (full by default) from 100 km/h on ``road`` through the real brake chain; per-tick
    record.  With ``deeper_at_s`` the stroke steps to ``deeper_m`` at that time."""
    dt = cfg.dt
    tyre = Burckhardt.from_config(cfg.vehicle.surfaces[road])
    wp = WheelParams.from_config(cfg.vehicle)
    chain = BrakeChain.from_config(cfg.brake, dt, abs_enabled)
    w = WheelState.rolling(V0, wp.radius_m)
    b = BrakeState()
    rec = []
    t = 0.0
    while w.v_m_s > 0.0 and t < 60.0:
        x = deeper_m if deeper_at_s is not None and t >= deeper_at_s else stroke
        b = chain.step(b, x, w.slip, w.v_m_s)
        w = step_wheel(wp, tyre, w, b.brake_torque_nm, 0.0, dt)
        t += dt
        rec.append((t, w.v_m_s, w.omega_rad_s, w.x_m, b.abs_active, b.abs_dumping, w.slip, b.wheel_pressure_pa))
    return tyre, np.array(rec, dtype=float)


@pytest.mark.parametrize("road", ["dry", "wet", "wet_asphalt", "snow"])
def test_model1_locked_wheel_stopping_distance(cfg, road):
    """Model 1, full pedal: the wheel locks, and from then on the car stops in v^2 / (2 mu(1) g),
    less what the integration itself loses: at the locked tyre's constant deceleration a = mu(1) g
    the position takes each sub-step's new speed (x += h v_k+1, h = dt / wheel_substeps), so from
    v_L it travels sum_k h (v_L - k h a) = v_L^2 / (2 a) - v_L h / 2 + h^2 a phi (1 - phi) / 2, phi
    in [0, 1] the last sub-step's fraction: short of the closed form by v_L h / 2 (6.5-6.9 mm from
    26-28 m/s at h = 0.5 ms), less at most h^2 a / 8, and nothing else."""
    tyre, r = full_pedal_stop(cfg, road, abs_enabled=False)
    locked = np.nonzero(r[:, 2] == 0.0)[0]
    assert locked.size, "the wheel never locked"
    i = locked[0]
    assert np.all(r[i:, 2] == 0.0), "a locked wheel (no ABS, full pedal) must stay locked"
    assert r[-1, 1] == 0.0
    v_lock, x_lock = r[i, 1], r[i, 3]
    a = tyre.mu_locked * cfg.vehicle.gravity_m_s2
    h = cfg.dt / WheelParams.from_config(cfg.vehicle).substeps
    error = (r[-1, 3] - x_lock) - v_lock**2 / (2 * a)
    lo, hi = -v_lock * h / 2, -v_lock * h / 2 + h * h * a / 8
    assert lo - ROUNDING_M <= error <= hi + ROUNDING_M, (error, lo, hi)


@pytest.mark.parametrize("road", ["dry", "wet"])
def test_abs_never_stays_locked_and_cycles_near_10hz(cfg, road):
    """With ABS and full pedal: no lock above the ABS cut-off speed; cycles at about 10 Hz (paper)."""
    tyre, r = full_pedal_stop(cfg, road, abs_enabled=True)
    t, v, w, dumping = r[:, 0], r[:, 1], r[:, 2], r[:, 5]
    above = v > cfg.brake.abs.min_speed_m_s
    # "stays locked": zero wheel speed for more than 20 ms (one fifth of an ABS cycle)
    run = longest = 0
    for lockd in w[above] == 0.0:
        run = run + 1 if lockd else 0
        longest = max(longest, run)
    assert longest * cfg.dt <= 0.020, f"wheel locked for {longest} ms with ABS on {road}"
    starts = t[1:][(dumping[1:] > 0) & (dumping[:-1] == 0)]
    assert len(starts) >= 5
    freq = 1.0 / np.mean(np.diff(starts))
    assert ABS_HZ[0] <= freq <= ABS_HZ[1], f"ABS cycles at {freq:.1f} Hz on {road}"


def _abs_figures(cfg, tyre, r):
    """(mean deceleration while ABS works / mu_peak g, cycle frequency Hz)."""
    on = r[r[:, 4] > 0]
    decel = (on[0, 1] - on[-1, 1]) / (on[-1, 0] - on[0, 0])
    t, dumping = r[:, 0], r[:, 5]
    starts = t[1:][(dumping[1:] > 0) & (dumping[:-1] == 0)]
    return decel / (tyre.mu_peak * cfg.vehicle.gravity_m_s2), 1.0 / np.mean(np.diff(starts))


# held strokes at which the pedal locks the wheel without ABS (a lighter one never needs ABS)
ABS_STROKES_M = {"dry": (0.08, 0.09, 0.10), "wet": (0.04, 0.06, 0.08, 0.10)}


@pytest.mark.parametrize("road", ["dry", "wet"])
def test_abs_holds_90_percent_of_peak_friction_at_about_10hz_at_any_stroke(cfg, road):
    """Sec. 4.1.2: the ABS cycle 'around 10 Hz'; a working ABS holds the tyre near its friction peak,
    on both roads and whatever the held stroke (once it locks the wheel at all)."""
    for stroke in ABS_STROKES_M[road]:
        tyre, r = full_pedal_stop(cfg, road, abs_enabled=True, stroke=stroke)
        eff, freq = _abs_figures(cfg, tyre, r)
        assert eff >= 0.90, f"{road}, {stroke * 1000:.0f} mm: {eff:.1%} of mu_peak g"
        assert ABS_HZ[0] <= freq <= ABS_HZ[1], f"{road}, {stroke * 1000:.0f} mm: ABS cycles at {freq:.1f} Hz"


@pytest.mark.parametrize("road,stroke", [("wet", 0.04), ("wet", 0.05), ("wet", 0.07)])
def test_after_abs_activation_further_stroke_makes_no_difference(cfg, road, stroke):
    """Sec. 3.2: 'a further pedal depression after ABS activation makes no difference in the braking
    force'.  The pedal goes from a held stroke to full 1 s into ABS braking: the wheel pressure is the
    same, tick for tick, as long as ABS works.  (Only while the master cylinder supplies more than the
    ABS lets through: on dry asphalt the strokes that lock the wheel, 80-100 mm, are close to that
    limit, and there a deeper stroke still raises the ceiling of the rebuild.)"""
    _, held = full_pedal_stop(cfg, road, abs_enabled=True, stroke=stroke)
    t_on = held[np.argmax(held[:, 4] > 0), 0]
    _, deeper = full_pedal_stop(
        cfg, road, abs_enabled=True, stroke=stroke, deeper_at_s=t_on + 1.0, deeper_m=FULL_STROKE_M
    )
    n = int(np.argmin(held[:, 4][np.argmax(held[:, 4] > 0) :] > 0)) + int(np.argmax(held[:, 4] > 0))
    assert n > 1000
    np.testing.assert_array_equal(deeper[:n, 7], held[:n, 7])


def test_abs_beats_locked_wheel(cfg):
    for road in ("dry", "wet"):
        _, locked = full_pedal_stop(cfg, road, abs_enabled=False)
        _, abs_ = full_pedal_stop(cfg, road, abs_enabled=True)
        assert abs_[-1, 3] < locked[-1, 3]


@pytest.mark.parametrize("which", ["booster", "hydraulics"])
def test_first_order_step_reaches_63_percent_at_tau(cfg, which):
    """Eqs. 14 and 15 are first-order lags: a step reaches 1 - 1/e at t = tau (within 2%)."""
    dt = cfg.dt
    if which == "booster":
        gain, tau = cfg.brake.booster.gain_n_per_m, cfg.brake.booster.time_constant_s
        u = FULL_STROKE_M
    else:
        gain, tau = cfg.brake.hydraulics.gain, cfg.brake.hydraulics.time_constant_s
        u = 5e6
    lag = FirstOrderLag.make(gain, tau, dt)
    y = 0.0
    n = int(round(tau / dt))
    for _ in range(n):
        y = lag.step(y, u)
    assert y / (gain * u) == pytest.approx(1 - math.exp(-1), rel=0.02)
    for _ in range(20 * n):
        y = lag.step(y, u)
    assert y == pytest.approx(gain * u, rel=1e-6)


def test_brake_chain_static_gain(cfg):
    """At steady state T = K K2 K1 x / A_mc (eqs. 14-16)."""
    chain = BrakeChain.from_config(cfg.brake, cfg.dt, abs_enabled=False)
    b = BrakeState()
    x = 0.03
    for _ in range(5000):
        b = chain.step(b, x, 0.0, V0)
    br = cfg.brake
    expect = br.brake_gain_nm_per_pa * br.hydraulics.gain * br.booster.gain_n_per_m * x / br.master_cylinder_area_m2
    assert b.brake_torque_nm == pytest.approx(expect, rel=1e-6)


def test_burckhardt_curve_properties(cfg):
    dry = Burckhardt.from_config(cfg.vehicle.surfaces["dry"])
    s = np.linspace(0, 1, 10001)
    mu = np.array([dry.mu(x) for x in s])
    assert dry.peak_slip == pytest.approx(s[np.argmax(mu)], abs=2e-4)
    assert dry.mu_peak == pytest.approx(mu.max(), rel=1e-6)
    assert dry.mu(-0.1) == -dry.mu(0.1)
    # the ABS slip threshold must be below the friction peak of the paper's two roads
    for road in ("dry", "wet"):
        assert cfg.brake.abs.slip_release < Burckhardt.from_config(cfg.vehicle.surfaces[road]).peak_slip


def test_slip_is_finite_at_standstill(cfg):
    wp = WheelParams.from_config(cfg.vehicle)
    assert slip_ratio(0.0, 0.0, wp.radius_m, wp.slip_min_speed_m_s) == 0.0
    assert slip_ratio(1e-9, 0.0, wp.radius_m, wp.slip_min_speed_m_s) == pytest.approx(1e-9 / wp.slip_min_speed_m_s)
    assert slip_ratio(5.0, 0.0, wp.radius_m, wp.slip_min_speed_m_s) == 1.0


def test_standstill_no_chatter_and_gentle_return_to_cruise(cfg):
    """Braked to rest the car stays at rest (no creep, no chatter); released, it accelerates
    monotonically and gently back to 100 km/h (sec. 4.1: no gas pedal)."""
    dt = cfg.dt
    tyre = Burckhardt.from_config(cfg.vehicle.surfaces["dry"])
    wp = WheelParams.from_config(cfg.vehicle)
    cruise = Cruise.from_config(cfg.vehicle)
    chain = BrakeChain.from_config(cfg.brake, dt, abs_enabled=True)
    w = WheelState.rolling(5.0, wp.radius_m)
    b = BrakeState()
    for _ in range(4000):
        b = chain.step(b, 0.03, w.slip, w.v_m_s)
        w = step_wheel(wp, tyre, w, b.brake_torque_nm, cruise.drive_torque(w.v_m_s, 0.03), dt)
    assert w.v_m_s == 0.0 and w.omega_rad_s == 0.0
    x_rest = w.x_m
    for _ in range(2000):  # held at rest
        b = chain.step(b, 0.03, w.slip, w.v_m_s)
        w = step_wheel(wp, tyre, w, b.brake_torque_nm, cruise.drive_torque(w.v_m_s, 0.03), dt)
        assert w.v_m_s == 0.0 and w.omega_rad_s == 0.0 and w.x_m == x_rest
    speeds = []
    for _ in range(120_000):  # released: 120 s
        b = chain.step(b, 0.0, w.slip, w.v_m_s)
        w = step_wheel(wp, tyre, w, b.brake_torque_nm, cruise.drive_torque(w.v_m_s, 0.0), dt)
        speeds.append(w.v_m_s)
        assert math.isfinite(w.slip) and abs(w.slip) < 0.05
    sp = np.array(speeds)
    assert np.all(np.diff(sp) >= -1e-9), "the return to cruise speed must be monotonic"
    accel = np.diff(sp) / dt
    assert accel.max() <= cfg.vehicle.cruise.max_accel_m_s2 * 1.01
    assert sp[-1] == pytest.approx(cfg.vehicle.cruise.reference_speed_m_s, rel=0.01)


def test_lead_car_deceleration_limited_by_road(cfg):
    for road in ("dry", "wet"):
        system = brake_system(cfg.models, cfg.pedal, 2, cfg.control_rate_hz)
        w = VehicleWorld(cfg, system, f"emergency-{road}", np.random.default_rng(0))
        limit = cfg.vehicle.lead_car.road_use_fraction * w.tyre.mu_peak * cfg.vehicle.gravity_m_s2
        assert w.lead.decel_m_s2 == pytest.approx(min(cfg.scenario.behaviours["emergency"].decel_m_s2, limit))
        # drive the lead to its stop and check its stopping distance v^2/(2a)
        l0 = lead = w.l
        t = 0.0
        while lead.v_m_s > 0:
            lead = w.lead.step(lead, t, cfg.dt)
            t += cfg.dt
        cruise_dist = l0.v_m_s * w.lead.brake_time_s
        assert lead.x_m - l0.x_m == pytest.approx(cruise_dist + l0.v_m_s**2 / (2 * w.lead.decel_m_s2), rel=1e-6)


def test_a_dump_that_ends_above_the_rebuild_target_ramps_on_never_down(cfg):
    """A short dump (slip recovered while P is still above rebuild_fraction * P_lock): the inlet
    valve never lowers the pressure on reapply; it ramps on from where the dump left it."""
    from bbw_sim.models.brake import ABS_DUMP, ABS_RAMP

    chain = BrakeChain.from_config(cfg.brake, cfg.dt, True)
    p_lock = 60e5
    p = 0.95 * p_lock  # above the rebuild target
    s = BrakeState(
        booster_force_n=1e5,
        master_pressure_pa=1e8,
        wheel_pressure_pa=p,
        brake_torque_nm=0.0,
        abs_dumping=True,
        abs_active=True,
        abs_cycles=1,
        abs_phase=ABS_DUMP,
        lock_pressure_pa=p_lock,
    )
    s2 = chain.step(s, FULL_STROKE_M, 0.0, V0)  # slip below reapply: the dump ends
    assert s2.abs_phase == ABS_RAMP
    assert s2.wheel_pressure_pa >= p
