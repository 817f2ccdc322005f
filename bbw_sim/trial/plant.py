"""The rig's side of one tick, for the virtual rig: :class:`PlantCore`.

The pedal-motor mechanics with the simulated driver's leg on them, the driver
braking on what it sees in the visual cue.  Input: the motor torque.  Output:
the stroke.  Pure: the tick time is passed in.
"""

from __future__ import annotations

from ..config import SimConfig
from ..kernel import kernel
from ..models.driver import SimulatedDriver, Table, driver_command
from ..models.pedal_plant import PedalPlant, PlantState, plant_step
from ..models.population import draw_driver, draw_trial
from ..models.systems import brake_system
from .spec import TrialSpec, trial_rngs


class PlantCore:
    """The pedal-motor plant with the simulated driver's leg on it."""

    def __init__(self, cfg: SimConfig, spec: TrialSpec) -> None:
        self.cfg = cfg
        system = brake_system(cfg.models, cfg.pedal, spec.model, cfg.control_rate_hz)
        self.traits = traits = draw_driver(cfg.driver, spec.driver)  # the same leg in every trial of this driver
        leg = traits.leg
        self.plant = PedalPlant.from_config(cfg.plant, leg, cfg.controller.lever_arm_m, cfg.pedal.max_stroke_m)
        _, driver_rng = trial_rngs(spec.seed)
        self.noise = draw_trial(cfg.driver, traits, driver_rng)  # this trial's motor noise and reaction time
        self.driver = SimulatedDriver(
            cfg.driver, traits, self.noise, system.feel.surface, cfg.vehicle.lead_car.width_m, cfg.pedal.max_stroke_m
        )
        self.state = PlantState.at_rest(leg)
        self.x0_m = leg.rest_position_m

    def see(self, t: float, visual_angle_rad: float, speed_m_s: float) -> None:
        self.driver.perceive(t, visual_angle_rad, speed_m_s)

    def tick(self, t: float, torque_nm: float, dt: float) -> float:
        """Advance from t to t + dt with the motor torque held; return the stroke at t + dt."""
        d = self.driver
        self.state, x0 = plant_tick(self.plant, self.state, d.s, d.subs, t, torque_nm, dt)
        self.x0_m = float(x0)
        return self.state.pedal_m


@kernel
def plant_tick(
    plant: PedalPlant, ps: PlantState, ds: Table, subs: Table, t: float, torque_nm: float, dt: float
) -> tuple[PlantState, float]:
    """The rig's side of one tick: the driver's CNS command at t, the pedal and foot stepped to t + dt
    with the torque held.  Returns the new state and the command x0."""
    x0, xd0 = driver_command(ds, subs, t)
    return plant_step(plant, ps, torque_nm, x0, xd0, dt), x0
