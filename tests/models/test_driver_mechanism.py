"""The simulated driver's mechanism: the leg of sec. 2.2 and drivers that differ.

These state the mechanism, not the paper's numbers: the same CNS command on a
softer pedal gives a deeper and faster depression (equilibrium-point control
with a finite leg stiffness); the foot's soft contact bounds the pad force
and does not bounce; drivers differ, and a driver index plus a seed fixes a
trial; the emergency decision comes from what the driver sees.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import optimize, stats

from bbw_sim.config import load_config
from bbw_sim.models.driver import Mode, SimulatedDriver
from bbw_sim.models.lead_car import visual_angle
from bbw_sim.models.leg import CNSCommand
from bbw_sim.models.pedal_feel import surface_from_config
from bbw_sim.models.pedal_plant import PedalPlant, PlantState
from bbw_sim.models.population import DriverTraits, TrialNoise, draw_driver, draw_trial, mean_driver
from bbw_sim.timebase.simulated import run_trial
from bbw_sim.trial import TrialSpec

CFG = load_config()
DRIVERS = range(1, 9)  # drawn drivers (0 is the mean driver), where a test looks across drivers
REACH_S = 1.0  # s simulated after the reach starts
SOFT = 0.5  # the stiffness scale of Models 3 and 4
HELD = slice(int(0.8 * REACH_S / CFG.dt), None)  # the held stroke: the last 0.2 s, after the reach
STROKE_STEP_M = 0.001  # the soft pedal must be ahead at every millimetre of the stiff pedal's reach
FEW_TENTHS_S = (0.1, 0.5)  # "a few tenths of a second"
FREE_AIR_SHARE = (0.4, 0.6)  # "about half": 0.48-0.57 measured over drivers 1-100
N_DRAWS = 10_000  # trials drawn for one driver: a spread within 1/sqrt(2 N) = 0.7 % of the true one
SAMPLING_SE = 5  # a statistic drawn N times may miss its true value by this many standard errors
PLOTS_PER_DRIVER = 4  # sec. 4.4: "four independent plots were estimated for each driver"
DRIVER_EFFECT_P = 1e-3  # the drivers' means differ: chance alone gives such a spread once in 1000 (4e-17 measured)


def _reach(driver: int | DriverTraits, scale: float) -> dict[str, np.ndarray]:
    """Driver ``driver``'s emergency reach (its mean amplitude and duration) on the nominal booster
    feel with its static part scaled by ``scale``, rendered ideally (torque = F L each tick)."""
    tr = driver if isinstance(driver, DriverTraits) else draw_driver(CFG.driver, driver)
    leg = tr.leg
    surf = surface_from_config(CFG.pedal.feels["booster"])
    plant = PedalPlant.from_config(CFG.plant, leg, CFG.controller.lever_arm_m, CFG.pedal.max_stroke_m)
    cmd = CNSCommand(leg.rest_position_m).toward(0.0, tr.reach_command_m, tr.reach_time_s)
    s = PlantState.at_rest(leg)
    out = {k: [] for k in ("x", "v", "pad", "foot")}
    x_max = CFG.pedal.max_stroke_m
    for k in range(int(REACH_S / CFG.dt)):
        t = k * CFG.dt
        xc = min(max(s.pedal_m, 0.0), x_max)
        force = surf.force(xc, s.pedal_m_s) + (scale - 1.0) * surf.force(xc, 0.0)
        x0, xd0 = cmd.at(t)
        s = plant.step(s, force * CFG.controller.lever_arm_m, x0, xd0, CFG.dt)
        out["x"].append(s.pedal_m)
        out["v"].append(s.pedal_m_s)
        out["pad"].append(s.contact_force_n)
        out["foot"].append(s.foot_m)
    return {k: np.array(v) for k, v in out.items()} | {"traits": tr}


def _first_tick_at(x: np.ndarray, levels: np.ndarray) -> np.ndarray:
    """The first tick at which the stroke ``x`` reaches each level (len(x) for one it never reaches)."""
    reached = x[:, None] >= levels
    return np.where(reached.any(axis=0), reached.argmax(axis=0), x.size)


def _static_balance(leg, x0: float, scale: float) -> tuple[float, float]:
    """The strokes at which the pedal, the foot on it and the leg at the final command ``x0`` are at
    rest, with the pad's Coulomb friction f anywhere in +-F_c.  The leg's spring K and the
    contact's k_c in series push with L = min((x0 - x) / (1/K + 1/k_c), F_max) at stroke x; the
    pedal takes its static force F(x) (scaled) plus f, and past the maximum stroke the end stop's
    spring takes the rest."""
    surf = surface_from_config(CFG.pedal.feels["booster"])
    x_max, fc, k_stop = CFG.pedal.max_stroke_m, CFG.plant.coulomb_friction_n, CFG.plant.end_stop_stiffness_n_per_m
    series = 1.0 / leg.stiffness_n_per_m + 1.0 / leg.contact_stiffness_n_per_m

    def excess(x: float, f: float) -> float:  # the leg's push less what the pedal takes, N
        return min((x0 - x) / series, leg.max_force_n) - scale * surf.force(min(x, x_max), 0.0) - f

    def rest(f: float) -> float:
        if excess(x_max, f) > 0.0:
            return x_max + excess(x_max, f) / k_stop
        return optimize.brentq(excess, 0.0, x_max, args=(f,), xtol=1e-9)

    return rest(fc), rest(-fc)


@pytest.mark.parametrize("driver", DRIVERS)
def test_the_same_cns_command_presses_a_softer_pedal_deeper_and_faster(driver):
    """Sec. 2.2: "further pedal depression will be induced with a softer brake pedal with the same
    CNS command".  With a finite leg stiffness the foot settles where K (x0 - x) meets the pedal's
    force, so halving the pedal's stiffness moves that point deeper, and the pedal resists the
    reach less on the way there: the soft pedal passes every stroke of the stiff pedal's reach no
    later, and at a higher peak speed.  The held stroke is that static balance: the leg's spring
    (capped at its force limit) through the contact's spring, against the pedal's static force
    and a Coulomb friction anywhere in +-F_c (the pedal still creeps), or the end stop's spring."""
    stiff, soft = _reach(driver, 1.0), _reach(driver, SOFT)
    levels = np.arange(STROKE_STEP_M, stiff["x"].max(), STROKE_STEP_M)
    assert np.all(_first_tick_at(soft["x"], levels) <= _first_tick_at(stiff["x"], levels))
    assert soft["v"].max() > stiff["v"].max()
    # deeper, unless the nominal pedal already reaches its end stop (then both do)
    x_max = CFG.pedal.max_stroke_m
    if stiff["x"].max() < x_max - 0.002:
        assert soft["x"].max() > stiff["x"].max() + 0.002
    else:
        assert soft["x"].max() >= x_max - 0.002
    # the held stroke, after the reach, is deeper on the soft pedal whatever the driver
    assert soft["x"][HELD].mean() > stiff["x"][HELD].mean()
    for r, scale in ((stiff, 1.0), (soft, SOFT)):
        lo, hi = _static_balance(r["traits"].leg, r["traits"].reach_command_m, scale)
        held = r["x"][HELD]
        settling = 0.5 * np.ptp(held)  # the foot still sways a little: its mean is within this of rest
        assert lo - settling <= held.mean() <= hi + settling, (scale, held.mean(), lo, hi)


def test_the_mean_driver_does_not_bottom_a_nominal_pedal():
    """An emergency reach does not force every pedal to its end stop: the leg's spring, not its
    force limit, sets where the mean driver holds the nominal pedal (a softer pedal then can show
    as a deeper depression)."""
    tr = mean_driver(CFG.driver)
    r = _reach(tr, 1.0)
    held = r["x"][HELD].mean()
    assert held < CFG.pedal.max_stroke_m - 0.005
    assert r["pad"][HELD].mean() < tr.leg.max_force_n  # the force limit is not what holds it there


@pytest.mark.parametrize("driver", DRIVERS)
def test_the_foot_meets_the_pad_softly(driver):
    """Sole and soft tissue: the pad force stays of the order of the leg's own force (no
    kilonewton spikes from a rigid foot: a pedal that reaches its end stop stops the foot's
    momentum through the soft tissue, which at most doubles it) and the foot does not bounce
    off the pad once on it."""
    for scale in (1.0, SOFT):
        r = _reach(driver, scale)
        leg = r["traits"].leg
        assert r["pad"].max() < 2.0 * leg.max_force_n
        first = int(np.argmax(r["pad"] > 0.0))
        gap = r["x"][first:] - r["foot"][first:]  # > 0: the foot has left the pad
        assert gap.max() < 0.001, f"the foot bounced {gap.max() * 1000:.1f} mm off the pad"


@pytest.mark.parametrize("driver", DRIVERS)
def test_an_emergency_reach_takes_a_few_tenths_of_a_second(driver):
    """From the foot's first movement to 90 % of the peak depression: a few tenths of a second,
    within the reach's own duration (0.15-0.40 s by config: the command ends far beyond the
    maximum stroke, so the pedal is near its peak before the command is at its end), about half
    of it in free air before the pad."""
    r = _reach(driver, 1.0)
    moves = int(np.argmax(r["foot"] > r["traits"].leg.rest_position_m))
    meets = int(np.argmax(r["pad"] > 0.0))
    at_90 = int(np.argmax(r["x"] >= 0.9 * r["x"].max()))
    application_s = (at_90 - moves) * CFG.dt
    assert FEW_TENTHS_S[0] < application_s < FEW_TENTHS_S[1]
    assert application_s <= r["traits"].reach_time_s
    assert FREE_AIR_SHARE[0] <= (meets - moves) / (at_90 - moves) <= FREE_AIR_SHARE[1]


def test_drivers_differ_and_a_driver_stays_the_same_driver():
    traits = [draw_driver(CFG.driver, i) for i in range(1, 21)]
    for name in ("body_mass_kg", "reach_command_m", "reach_time_s", "reaction_time_s", "emergency_decel_m_s2"):
        values = [getattr(t, name) for t in traits]
        assert np.std(values) > 0.0, name
    assert len({t.leg.stiffness_n_per_m for t in traits}) == 20
    assert draw_driver(CFG.driver, 3) == draw_driver(CFG.driver, 3)
    assert draw_driver(CFG.driver, 0) == mean_driver(CFG.driver)  # driver 0: every trait at its mean
    # every draw within its documented range
    d = CFG.driver
    for t in traits:
        assert d.leg.stiffness_n_per_m.min <= t.leg.stiffness_n_per_m <= d.leg.stiffness_n_per_m.max
        assert d.leg.max_force_n.min <= t.leg.max_force_n <= d.leg.max_force_n.max
    # the trial's noise comes from the trial's seed: two trials of one driver differ, a little, by
    # the configured trial-to-trial spread about the driver's own means (coefficient of variation
    # trial_cv of the reach's amplitude and duration, reaction_time_trial_sd_s of the reaction)
    tr = traits[0]
    a = draw_trial(d, tr, np.random.default_rng(1))
    b = draw_trial(d, tr, np.random.default_rng(2))
    assert a != b and a == draw_trial(d, tr, np.random.default_rng(1))
    draws = [draw_trial(d, tr, np.random.default_rng(seed)) for seed in range(N_DRAWS)]
    for name, spread, relative in (
        ("reach_command_m", d.emergency.trial_cv, True),
        ("reach_time_s", d.emergency.trial_cv, True),
        ("reaction_time_s", d.decision.reaction_time_trial_sd_s, False),
    ):
        own = getattr(tr, name)
        dev = np.array([getattr(x, name) for x in draws]) - own
        if relative:
            dev /= own
        assert abs(dev.mean()) < SAMPLING_SE * spread / math.sqrt(N_DRAWS), name
        assert dev.std(ddof=1) == pytest.approx(spread, rel=SAMPLING_SE / math.sqrt(2 * (N_DRAWS - 1))), name


def _trial(model: int, situation: str, seed: int, driver: int) -> tuple[dict, np.ndarray]:
    rows: list[tuple[float, float]] = []
    r = run_trial(
        CFG,
        TrialSpec(model, situation, seed, driver),
        on_row=lambda row: rows.append((row.pedal_stroke_m, row.pad_force_n)),
    )
    return r.summary, np.array(rows)


def test_emergency_trials_spread_across_drivers():
    """Table 1's confidence intervals need drivers that differ: emergency trials of different
    drivers do not all give the same depression, and not by the trials' noise alone.  Four trials
    a driver, each with its own seed (the paper's four plots per driver and road): a one-way
    analysis of variance of the peak depression by driver finds the drivers' means apart."""
    peaks = [
        [_trial(2, "emergency-dry", 100 + PLOTS_PER_DRIVER * i + j, i)[1][:, 0].max() for j in range(PLOTS_PER_DRIVER)]
        for i in DRIVERS
    ]
    assert stats.f_oneway(*peaks).pvalue < DRIVER_EFFECT_P


def test_a_trial_is_fixed_by_its_driver_and_seed():
    s1, a = _trial(3, "emergency-wet", 7, 5)
    s2, b = _trial(3, "emergency-wet", 7, 5)
    assert s1 == s2 or all((s1[k] == s2[k]) or (s1[k] != s1[k] and s2[k] != s2[k]) for k in s1)
    assert a.tobytes() == b.tobytes()
    _, c = _trial(3, "emergency-wet", 7, 6)
    assert a.tobytes() != c.tobytes()


def _looks(driver: SimulatedDriver, lead_decel_m_s2: float, seconds: float) -> None:
    """Feed the driver the display of a lead car that brakes at ``lead_decel_m_s2`` from a 2 s
    headway at 100 km/h while its own car keeps its speed: only the visual angle and speedometer."""
    d = CFG.driver.decision
    v = CFG.scenario.initial_speed_m_s
    gap0 = CFG.scenario.headway_s * v
    width = CFG.vehicle.lead_car.width_m
    for k in range(int(seconds / d.perception_period_s)):
        t = k * d.perception_period_s
        closed = 0.5 * lead_decel_m_s2 * t * t
        driver.perceive(t, visual_angle(width, gap0 - closed), v)


def _driver(index: int) -> SimulatedDriver:
    tr = draw_driver(CFG.driver, index)
    noise = TrialNoise(tr.reaction_time_s, tr.reach_command_m, tr.reach_time_s)
    return SimulatedDriver(
        CFG.driver,
        tr,
        noise,
        surface_from_config(CFG.pedal.feels["booster"]),
        CFG.vehicle.lead_car.width_m,
        CFG.pedal.max_stroke_m,
    )


@pytest.mark.parametrize("driver", DRIVERS)
def test_the_emergency_decision_comes_from_what_the_driver_sees(driver):
    """The driver sees only the lead car's size and its own speed: a lead car that brakes hard is
    an emergency, one that brakes gently is not, whatever road it is on (the road is no input)."""
    hard, gentle = _driver(driver), _driver(driver)
    _looks(hard, 8.0, 3.0)
    _looks(gentle, 1.5, 3.0)
    assert hard.mode is Mode.EMERGENCY and hard.t_emergency_s is not None
    assert gentle.mode is Mode.NORMAL and gentle.t_emergency_s is None
    # the emergency decision waits for the reaction time after the driver sees the lead car close
    assert hard.t_emergency_s >= hard.t_detect_s + hard.reaction_time_s - 1e-9
    assert math.isfinite(hard.required_decel_m_s2)
