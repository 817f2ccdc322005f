"""Every config file one run reads, loaded and validated once: :class:`SimConfig`.

The physics needs no rig file: the time step comes from ``timing.yaml`` and the
controller from ``controller.yaml``.  A rig config (``--rig``) adds the bus and
the DBC, and may override the controller with that rig's own values.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

from .. import config as C


@dataclass(frozen=True)
class SimConfig:
    vehicle: C.VehicleConfig
    brake: C.BrakeConfig
    pedal: C.PedalConfig
    models: C.ModelsConfig
    driver: C.DriverConfig
    plant: C.PlantConfig
    controller: C.ControllerConfig  # controller.yaml with the rig's overrides applied
    timing: C.TimingConfig
    scenario: C.ScenarioConfig
    rig: C.RigConfig | None = None  # None: simulated time, no bus
    files: dict[str, Path] = field(default_factory=dict)

    @property
    def dt(self) -> float:
        """s, the control tick (1 / timing.control_rate_hz)."""
        return self.timing.dt_s

    @property
    def control_rate_hz(self) -> float:
        return self.timing.control_rate_hz

    @property
    def display_every(self) -> int:
        """Ticks per display frame (control rate / display rate)."""
        return self.timing.display_every

    @cached_property
    def digest(self) -> dict[str, str]:
        """SHA-256 (first 16 hex) of every config file used: logged with each trial (read once)."""
        return {k: hashlib.sha256(p.read_bytes()).hexdigest()[:16] for k, p in sorted(self.files.items())}


_SCHEMAS = {
    "vehicle": C.VehicleConfig, "brake": C.BrakeConfig, "pedal": C.PedalConfig, "models": C.ModelsConfig,
    "driver": C.DriverConfig, "plant": C.PlantConfig, "controller": C.ControllerConfig,
    "timing": C.TimingConfig,
}


def load_config(config_dir: str | Path | None = None, scenario: str | Path | None = None,
                rig: str | Path | None = None) -> SimConfig:
    """Load and validate every config file; one ConfigError line on the first problem.

    ``config_dir`` defaults to the packaged defaults, ``scenario`` to the packaged
    ``paper.yaml``; ``rig`` (a path or a packaged name: lab, ci, ci-vcan) is optional.
    """
    d = C.config_dir_or_default(config_dir)
    files = {name: d / f"{name}.yaml" for name in C.CONFIG_FILES}
    files["scenario"] = Path(scenario) if scenario is not None else C.default_path(C.SCENARIO_SUBDIR,
                                                                                     C.DEFAULT_SCENARIO)
    loaded = {k: C.load(_SCHEMAS[k], files[k]) for k in C.CONFIG_FILES}
    sc = C.load(C.ScenarioConfig, files["scenario"])
    rig_cfg = None
    if rig is not None:
        files["rig"] = C.resolve_rig_path(rig)
        rig_cfg = C.load(C.RigConfig, files["rig"])
        files["dbc"] = C.resolve_relative(rig_cfg.dbc, files["rig"])
        loaded["controller"] = rig_cfg.controller.apply(loaded["controller"])
    cfg = SimConfig(**loaded, scenario=sc, rig=rig_cfg, files=files)
    for name, s in cfg.scenario.situations.items():
        if s.road not in cfg.vehicle.surfaces:
            raise C.ConfigError(files["scenario"], f"situations.{name}.road", s.road,
                                f"not a surface of {files['vehicle']}; known: {', '.join(sorted(cfg.vehicle.surfaces))}")
    return cfg
