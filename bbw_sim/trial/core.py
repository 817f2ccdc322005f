"""What the simulator PC computes every control tick: :class:`SimCore`.

Input: the measured stroke (and, in real time, whether the link is healthy).
Output: the motor torque, the visual cue and one :class:`~.row.LogRow`.
The impedance control law (:mod:`bbw_sim.models.impedance`) renders the active
model's pedal feel; the :class:`~.world.VehicleWorld` steps the brake chain,
ABS, wheel, vehicle and lead car.  Pure and deterministic for a given seed:
no clock, no I/O.
"""

from __future__ import annotations

import math
from typing import Any

from ..models.impedance import ControllerState, ImpedanceController
from ..models.systems import brake_system
from .row import LogRow
from .settings import SimConfig
from .spec import TrialSpec, trial_rngs
from .world import VehicleWorld

NAN = math.nan


class SimCore:
    """One control tick of the simulator PC: controller + world + cue + log row."""

    def __init__(self, cfg: SimConfig, spec: TrialSpec) -> None:
        spec.validate(cfg)
        self.cfg = cfg
        self.spec = spec
        self.system = brake_system(cfg.models, cfg.pedal, spec.model, cfg.control_rate_hz)
        world_rng, _ = trial_rngs(spec.seed)
        self.world = VehicleWorld(cfg, self.system, spec.situation, world_rng)
        self.controller = ImpedanceController.from_config(self.system, cfg.controller, cfg.dt)
        self.cs = ControllerState()
        self.torque_nm = 0.0

    def tick(self, t: float, stroke_m: float, enabled: bool = True, pad_force_n: float = NAN,
             cns_command_m: float = NAN, state_age_s: float = 0.0, torque_applied_nm: float = NAN,
             wall_s: float = NAN) -> LogRow:
        """Read stroke -> torque; step the world from t to t + dt; return the log row for t.
        ``torque_applied_nm`` (what the rig reports applying) and ``wall_s`` (the wall clock)
        are logged, never used: the core stays deterministic."""
        w = self.world
        # the BrakeState of the last world step: ABS state and the pressures the ABS pulsation follows
        self.cs, out = self.controller.step(self.cs, stroke_m, t, w.b.abs_active, w.road_wet_icy, enabled,
                                            w.b.wheel_pressure_pa, w.b.lock_pressure_pa)
        self.torque_nm = out.torque_nm
        b, wh, ld = w.b, w.w, w.l
        # positional, in LogRow's field order (keywords cost ~1 us a tick): the field names are the columns
        row = LogRow(
            t, stroke_m, out.velocity_m_s, out.force_n, out.torque_nm, wh.omega_rad_s, wh.v_m_s, wh.slip,
            b.wheel_pressure_pa, int(b.abs_active), w.gap_m, ld.v_m_s, b.master_pressure_pa, b.brake_torque_nm,
            wh.friction_n, wh.x_m, w.visual_angle_rad, out.stiffness_scale, out.vibration_n, pad_force_n,
            cns_command_m, int(w.phase), state_age_s, torque_applied_nm, wall_s, int(enabled),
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
        from .. import __version__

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
            "driver": self.spec.driver,
            "config_sha256": self.cfg.digest,
            # every value the trial ran with: bbw-sim replay rebuilds the very same core from it
            "config_resolved": self.cfg.resolved,
        }
