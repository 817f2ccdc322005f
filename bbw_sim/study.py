"""The study's core, composed: one trial of the paper's protocol (sec. 4.3).

Two halves that meet at the pedal, as on the real rig:

* :class:`SimCore` is what the PC computes every control tick: the impedance
  controller (the pedal feel of the active model) and the :class:`VehicleWorld`
  (booster, hydraulics, ABS, wheel, vehicle, lead car, scenario events).
  Input: the measured stroke.  Output: the motor torque, the visual cue, a log row.
* :class:`PlantCore` is the rig's side: the pedal-motor mechanics with the
  simulated driver's leg on it, braking on what it sees in the visual cue.
  Input: the motor torque.  Output: the stroke.

:func:`run_trial` runs both in one process in simulated time, as fast as
possible; the real-time shell (``bbw_sim.rig.loop``) runs the same SimCore
against a rig or a plant process over CAN.  Everything here is deterministic
for a given seed: no clock, no I/O.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Callable

import numpy as np

from . import config as C
from .errors import UserError
from .models.brake import BrakeChain, BrakeState
from .models.driver import Mode, SimulatedDriver
from .models.lead_car import LeadCar, LeadState, visual_angle
from .models.leg import LegParams
from .models.pedal_plant import PedalPlant, PlantState
from .models.systems import BrakeSystem, brake_system
from .models.tyre import Burckhardt
from .models.vehicle import Cruise, WheelParams, WheelState, step_wheel
from .phases import Phase
from .rig.controller import ControllerState, ImpedanceController

NAN = math.nan


# --------------------------------------------------------------------------- configuration
@dataclass(frozen=True)
class StudyConfig:
    vehicle: C.VehicleConfig
    brake: C.BrakeConfig
    pedal: C.PedalConfig
    models: C.ModelsConfig
    driver: C.DriverConfig
    plant: C.PlantConfig
    rig: C.RigConfig
    scenario: C.ScenarioConfig
    files: dict[str, Path] = field(default_factory=dict)

    @property
    def dt(self) -> float:
        return 1.0 / self.rig.control_rate_hz

    @property
    def display_every(self) -> int:
        return max(1, int(round(self.rig.control_rate_hz / self.rig.display_rate_hz)))

    @cached_property
    def digest(self) -> dict[str, str]:
        """SHA-256 (first 16 hex) of every config file used: logged with each trial (read once)."""
        return {k: hashlib.sha256(p.read_bytes()).hexdigest()[:16] for k, p in sorted(self.files.items())}


def load_study(config_dir: str | Path | None = None, scenario: str | Path | None = None,
               rig: str | Path | None = None) -> StudyConfig:
    """Load and validate every config file; one ConfigError line on the first problem."""
    d = Path(config_dir) if config_dir else C.DEFAULT_CONFIG_DIR
    files = {
        "vehicle": d / "vehicle.yaml",
        "brake": d / "brake.yaml",
        "pedal": d / "pedal.yaml",
        "models": d / "models.yaml",
        "driver": d / "driver.yaml",
        "plant": d / "plant.yaml",
        "rig": Path(rig) if rig else d / "rig-ci.yaml",
        "scenario": Path(scenario) if scenario else C.DEFAULT_SCENARIO_DIR / "paper.yaml",
    }
    kinds = {
        "vehicle": C.VehicleConfig, "brake": C.BrakeConfig, "pedal": C.PedalConfig, "models": C.ModelsConfig,
        "driver": C.DriverConfig, "plant": C.PlantConfig, "rig": C.RigConfig, "scenario": C.ScenarioConfig,
    }
    loaded = {k: C.load(kinds[k], p) for k, p in files.items()}
    cfg = StudyConfig(**loaded, files=files)
    for name, s in cfg.scenario.situations.items():
        if s.road not in cfg.vehicle.surfaces:
            raise C.ConfigError(files["scenario"], f"situations.{name}.road", s.road,
                                f"not a surface of {files['vehicle']}; known: {', '.join(sorted(cfg.vehicle.surfaces))}")
    return cfg


@dataclass(frozen=True)
class TrialSpec:
    model: int
    situation: str
    seed: int

    def validate(self, cfg: StudyConfig) -> None:
        if self.model not in cfg.models.models:
            raise UserError(f"unknown model {self.model}; choose one of {', '.join(map(str, sorted(cfg.models.models)))}")
        if self.situation not in cfg.scenario.situations:
            raise UserError(f"unknown situation '{self.situation}'; choose one of {', '.join(cfg.scenario.situations)}")
        if not (0 <= self.seed < 2**63):
            raise UserError(f"bad seed {self.seed}: a seed is an integer from 0 to 2^63-1")


def trial_rngs(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    """Two independent generators from the trial's seed: the world's (lead car) and the driver's."""
    a, b = np.random.SeedSequence(seed).spawn(2)
    return np.random.default_rng(a), np.random.default_rng(b)


# --------------------------------------------------------------------------- the PC side
@dataclass
class TrialEvent:
    name: str
    t_s: float
    fields: dict[str, Any]


class VehicleWorld:
    """Brake chain, ABS, wheel, vehicle, lead car and the scenario's events (eqs. 11-16)."""

    def __init__(self, cfg: StudyConfig, system: BrakeSystem, situation: str, rng: np.random.Generator) -> None:
        sc = cfg.scenario
        sit = sc.situations[situation]
        v = cfg.vehicle
        self.road = sit.road
        self.road_wet_icy = v.surfaces[sit.road].wet_icy
        self.tyre = Burckhardt.from_config(v.surfaces[sit.road])
        self.wheel = WheelParams.from_config(v)
        self.cruise = Cruise.from_config(v)
        self.brakes = BrakeChain.from_config(cfg.brake, cfg.dt, system.abs_enabled)
        lo, hi = sc.lead_brake_time_s
        brake_t = float(rng.uniform(lo, hi)) if hi > lo else lo
        self.lead = LeadCar.make(v.lead_car.width_m, brake_t, sc.behaviours[sit.lead].decel_m_s2,
                                 v.lead_car.road_use_fraction, self.tyre.mu_peak, v.gravity_m_s2)
        self.stop_speed = v.stop_speed_m_s
        self.max_t = sc.max_trial_s
        self.hold_s = sc.stopped_hold_s
        self.initial_gap_m = sc.headway_s * sc.initial_speed_m_s
        self.dt = cfg.dt
        # state
        self.b = BrakeState()
        self.w = WheelState.rolling(sc.initial_speed_m_s, self.wheel.radius_m)
        self.l = LeadState(self.initial_gap_m, sc.initial_speed_m_s)
        self.phase = Phase.FOLLOWING
        self.events: list[TrialEvent] = []
        self.outcome: str | None = None
        self.stop_t: float | None = None
        self.stop_gap_m = NAN
        self.collision_speed_m_s = NAN
        self.collision_rel_speed_m_s = NAN
        self.peak_stroke_m = 0.0
        self.done = False

    @property
    def gap_m(self) -> float:
        return self.l.x_m - self.w.x_m

    @property
    def visual_angle_rad(self) -> float:
        return visual_angle(self.lead.width_m, self.gap_m)

    def _event(self, name: str, t: float, **fields: Any) -> None:
        self.events.append(TrialEvent(name, t, fields))

    def step(self, stroke_m: float, t: float) -> None:
        """Advance from t to t + dt with the pedal stroke held."""
        dt = self.dt
        if stroke_m > self.peak_stroke_m:
            self.peak_stroke_m = stroke_m
        was_active = self.b.abs_active
        self.b = self.brakes.step(self.b, stroke_m, self.w.slip, self.w.v_m_s)
        if self.b.abs_active != was_active:
            self._event("abs_on" if self.b.abs_active else "abs_off", t + dt, speed_m_s=self.w.v_m_s)
        drive = self.cruise.drive_torque(self.w.v_m_s, stroke_m)
        self.w = step_wheel(self.wheel, self.tyre, self.w, self.b.brake_torque_nm, drive, dt)
        was_braking = self.l.braking
        self.l = self.lead.step(self.l, t, dt)
        t1 = t + dt
        if self.l.braking and not was_braking:
            self._event("lead_brake", self.lead.brake_time_s, decel_m_s2=self.lead.decel_m_s2)
            self.phase = Phase.BRAKING
        if self.done:
            return
        gap = self.gap_m
        if gap <= 0.0:
            self.outcome = "collision"
            self.collision_speed_m_s = self.w.v_m_s
            self.collision_rel_speed_m_s = self.w.v_m_s - self.l.v_m_s
            self.phase = Phase.COLLISION
            self._event("collision", t1, speed_m_s=self.w.v_m_s, relative_speed_m_s=self.collision_rel_speed_m_s)
            self.done = True
        elif self.stop_t is None and self.l.braking and self.w.v_m_s < self.stop_speed:
            self.stop_t = t1
            self.outcome = "stopped"
            self.stop_gap_m = gap
            self.phase = Phase.STOPPED
            self._event("stop", t1, gap_m=gap)
        elif self.stop_t is not None and t1 >= self.stop_t + self.hold_s:
            self.done = True
        if not self.done and t1 >= self.max_t - 0.5 * dt:
            self.outcome = self.outcome or "timeout"
            self.done = True


class SimCore:
    """One control tick of the simulator PC: controller + world + cue + log row."""

    def __init__(self, cfg: StudyConfig, spec: TrialSpec) -> None:
        spec.validate(cfg)
        self.cfg = cfg
        self.spec = spec
        self.system = brake_system(cfg.models, cfg.pedal, spec.model, cfg.rig.control_rate_hz)
        world_rng, _ = trial_rngs(spec.seed)
        self.world = VehicleWorld(cfg, self.system, spec.situation, world_rng)
        self.controller = ImpedanceController.from_config(self.system, cfg.rig.controller, cfg.dt)
        self.cs = ControllerState()
        self.torque_nm = 0.0

    def tick(self, t: float, stroke_m: float, enabled: bool = True, pad_force_n: float = NAN,
             cns_command_m: float = NAN, state_age_s: float = 0.0) -> tuple:
        """Read stroke -> torque; step the world from t to t + dt; return the log row for t."""
        w = self.world
        self.cs, out = self.controller.step(self.cs, stroke_m, t, w.b.abs_active, w.road_wet_icy, enabled)
        self.torque_nm = out.torque_nm
        b, wh, ld = w.b, w.w, w.l
        row = (
            t, stroke_m, out.velocity_m_s, out.force_n, out.torque_nm, wh.omega_rad_s, wh.v_m_s, wh.slip,
            b.wheel_pressure_pa, int(b.abs_active), w.gap_m, ld.v_m_s, b.master_pressure_pa, b.brake_torque_nm,
            wh.friction_n, wh.x_m, w.visual_angle_rad, out.stiffness_scale, out.vibration_n, pad_force_n,
            cns_command_m, int(w.phase), state_age_s,
        )
        w.step(stroke_m, t)
        return row

    def cue(self) -> tuple[float, float, int]:
        """What the subject sees (VisualCue): lead car visual angle, own speed, phase."""
        w = self.world
        return w.visual_angle_rad, w.w.v_m_s, int(w.phase)

    def summary(self) -> dict[str, Any]:
        w = self.world
        return {
            "outcome": w.outcome,
            "stop_gap_m": w.stop_gap_m,
            "collision_speed_m_s": w.collision_speed_m_s,
            "collision_relative_speed_m_s": w.collision_rel_speed_m_s,
            "abs_cycles": w.b.abs_cycles,
            "peak_stroke_m": w.peak_stroke_m,
        }

    def metadata(self) -> dict[str, Any]:
        from . import __version__

        w = self.world
        sit = self.cfg.scenario.situations[self.spec.situation]
        return {
            "model": self.spec.model,
            "model_description": self.system.description,
            "situation": self.spec.situation,
            "lead_behaviour": sit.lead,
            "road": w.road,
            "road_wet_icy": w.road_wet_icy,
            "seed": self.spec.seed,
            "abs": self.system.abs_enabled,
            "dt_s": self.cfg.dt,
            "initial_gap_m": w.initial_gap_m,
            "lead_brake_time_s": w.lead.brake_time_s,
            "lead_decel_m_s2": w.lead.decel_m_s2,
            "mu_peak": w.tyre.mu_peak,
            "mu_locked": w.tyre.mu_locked,
            "bbw_sim_version": __version__,
            "config_sha256": self.cfg.digest,
        }


# --------------------------------------------------------------------------- the rig side
class PlantCore:
    """The pedal-motor plant with the simulated driver's leg on it."""

    def __init__(self, cfg: StudyConfig, spec: TrialSpec) -> None:
        self.cfg = cfg
        system = brake_system(cfg.models, cfg.pedal, spec.model, cfg.rig.control_rate_hz)
        leg = LegParams.from_config(cfg.driver.leg)
        self.plant = PedalPlant.from_config(cfg.plant, leg, cfg.rig.controller.lever_arm_m, cfg.pedal.max_stroke_m)
        _, driver_rng = trial_rngs(spec.seed)
        self.driver = SimulatedDriver(cfg.driver, leg, system.feel.surface, cfg.vehicle.lead_car.width_m,
                                      cfg.pedal.max_stroke_m, driver_rng)
        self.state = PlantState.at_rest(leg)
        self.x0_m = leg.rest_position_m

    def see(self, t: float, visual_angle_rad: float, speed_m_s: float) -> None:
        self.driver.perceive(t, visual_angle_rad, speed_m_s)

    def tick(self, t: float, torque_nm: float, dt: float) -> float:
        """Advance from t to t + dt with the motor torque held; return the stroke at t + dt."""
        x0, xd0 = self.driver.command(t)
        self.x0_m = x0
        self.state = self.plant.step(self.state, torque_nm, x0, xd0, dt)
        return self.state.pedal_m


# --------------------------------------------------------------------------- simulated time
@dataclass
class TrialResult:
    metadata: dict[str, Any]
    summary: dict[str, Any]
    events: list[TrialEvent]
    rows: int
    duration_s: float


def run_trial(cfg: StudyConfig, spec: TrialSpec, on_row: Callable[[tuple], None] | None = None,
              on_event: Callable[[TrialEvent], None] | None = None,
              on_display: Callable[[SimCore, float], None] | None = None) -> TrialResult:
    """One trial with the simulated driver in simulated time (as fast as possible).

    Tick k at t = k dt: the driver looks at the display every ``display_every``
    ticks; the simulator reads the stroke, commands torque and steps the
    world; the plant steps with that torque to t + dt.
    """
    sim = SimCore(cfg, spec)
    plant = PlantCore(cfg, spec)
    dt = cfg.dt
    every = cfg.display_every
    n_max = int(math.ceil(cfg.scenario.max_trial_s / dt)) + 1
    stroke = plant.state.pedal_m
    cue = sim.cue()
    emitted = 0
    k = 0
    for k in range(n_max):
        t = k * dt
        if k % every == 0:
            cue = sim.cue()
            plant.see(t, cue[0], cue[1])
            if on_display is not None:
                on_display(sim, t)
        row = sim.tick(t, stroke, True, plant.state.contact_force_n, plant.x0_m)
        if on_row is not None:
            on_row(row)
        stroke = plant.tick(t, sim.torque_nm, dt)
        ev = sim.world.events
        while emitted < len(ev):
            if on_event is not None:
                on_event(ev[emitted])
            emitted += 1
        if sim.world.done:
            break
    return TrialResult(sim.metadata(), sim.summary() | {"driver_reaction_time_s": plant.driver.reaction_time_s,
                                                        "driver_mode": Mode(plant.driver.mode).name},
                       list(sim.world.events), k + 1, (k + 1) * dt)
