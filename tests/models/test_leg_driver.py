"""The driver's leg (sec. 2.2) on the pedal plant, and the simulated driver."""

import numpy as np
import pytest

from bbw_sim.models.impedance import ControllerState, ImpedanceController
from bbw_sim.models.leg import CNSCommand, minimum_jerk
from bbw_sim.models.pedal_feel import LinearFeel, RenderedFeel
from bbw_sim.models.pedal_plant import PedalPlant, PlantState
from bbw_sim.models.population import mean_driver
from bbw_sim.models.systems import BrakeSystem


def test_minimum_jerk_profile():
    """Smooth point-to-point command: ends at rest, symmetric bell-shaped speed peaking at 1.875/T."""
    assert minimum_jerk(0.0) == (0.0, 0.0) and minimum_jerk(1.0) == (1.0, 0.0)
    tau = np.linspace(0, 1, 1001)
    p, v = np.array([minimum_jerk(t) for t in tau]).T
    assert np.all(np.diff(p) >= 0)
    assert v.max() == pytest.approx(1.875) and tau[np.argmax(v)] == pytest.approx(0.5)
    assert np.allclose(v, v[::-1])
    assert np.allclose(np.gradient(p, tau), v, atol=1e-3)


def test_cns_submovements_superpose_smoothly():
    c = CNSCommand(-0.06).toward(0.0, 0.02, 0.4)
    c = c.toward(0.2, 0.05, 0.4)  # a correction mid-way
    assert c.final_m == pytest.approx(0.05)
    ts = np.arange(0, 1.0, 1e-3)
    x = np.array([c.at(t)[0] for t in ts])
    xd = np.array([c.at(t)[1] for t in ts])
    assert x[0] == pytest.approx(-0.06) and x[-1] == pytest.approx(0.05)
    assert np.max(np.abs(np.diff(xd))) < 0.01  # velocity continuous: no jumps at the correction
    c2 = c.toward(2.0, 0.0, 0.4)  # finished submovements fold into the base
    assert len(c2.subs) == 1 and c2.base_m == pytest.approx(0.05)


def _press(cfg, feel_c1, x0_final, seconds=3.0, movement_s=0.4):
    """The leg, driven by one CNS command, on the plant whose motor renders eq. 10 with C1."""
    leg = mean_driver(cfg.driver).leg
    plant = PedalPlant.from_config(cfg.plant, leg, cfg.controller.lever_arm_m, cfg.pedal.max_stroke_m)
    feel = RenderedFeel(LinearFeel(feel_c1, 30.0), cfg.pedal.max_stroke_m, "none", 0.0, 0.0, None)
    system = BrakeSystem(0, "test", False, feel, "never", 1.0)
    ctrl = ImpedanceController.from_config(system, cfg.controller, cfg.dt)
    cmd = CNSCommand(leg.rest_position_m).toward(0.0, x0_final, movement_s)
    s, cs = PlantState.at_rest(leg), ControllerState()
    peak = 0.0
    for k in range(int(seconds / cfg.dt)):
        t = k * cfg.dt
        cs, out = ctrl.step(cs, s.pedal_m, t, False, False)
        x0, xd0 = cmd.at(t)
        s = plant.step(s, out.torque_nm, x0, xd0, cfg.dt)
        peak = max(peak, s.pedal_m)
    return s, peak, leg


@pytest.mark.parametrize("x0", [0.03, 0.06, 0.09])
def test_same_cns_command_presses_a_softer_pedal_deeper(cfg, x0):
    """Sec. 2.2: the same motor command gives further depression on a softer pedal.
    At rest the leg spring K, the shoe contact k_c and the pedal C1 are in series (plus friction):
    x = K x0 / (K + C1 (1 + K / k_c))."""
    stiff = 2000.0
    s_stiff, _, leg = _press(cfg, stiff, x0)
    s_soft, _, _ = _press(cfg, stiff / 2, x0)
    assert s_soft.pedal_m > s_stiff.pedal_m
    k = leg.stiffness_n_per_m
    friction_band = cfg.plant.coulomb_friction_n / (k + stiff / 2)
    for s, c1 in ((s_stiff, stiff), (s_soft, stiff / 2)):
        kc = leg.contact_stiffness_n_per_m
        assert s.pedal_m == pytest.approx(k * x0 / (k + c1 * (1 + k / kc)), abs=friction_band + 1e-5)


def test_the_leg_force_never_exceeds_the_drivers_capacity(cfg):
    """An emergency command far beyond the stroke on a stiff pedal: the leg pushes at most its
    force capacity (config/driver.yaml leg.max_force_n), however far x0 is."""
    tr = mean_driver(cfg.driver)
    s, _, leg = _press(cfg, 20000.0, 3.0, movement_s=tr.reach_time_s)
    assert s.leg_force_n == pytest.approx(leg.max_force_n)
    assert s.contact_force_n == pytest.approx(leg.max_force_n, rel=0.01)  # at rest the pad gets what the leg gives


def test_free_motion_then_contact(cfg):
    """The foot leaves the rest, moves freely, then meets the pedal: no force before contact."""
    leg = mean_driver(cfg.driver).leg
    plant = PedalPlant.from_config(cfg.plant, leg, cfg.controller.lever_arm_m, cfg.pedal.max_stroke_m)
    cmd = CNSCommand(leg.rest_position_m).toward(0.0, 0.03, 0.4)
    s = PlantState.at_rest(leg)
    contact_t = None
    for k in range(1000):
        t = k * cfg.dt
        x0, xd0 = cmd.at(t)
        s = plant.step(s, 0.0, x0, xd0, cfg.dt)
        if s.foot_m < s.pedal_m:
            assert s.contact_force_n == 0.0
        elif contact_t is None:
            contact_t = t
    assert contact_t is not None and 0.05 < contact_t < 0.4
