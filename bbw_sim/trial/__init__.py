"""The one composed core of a trial: pure, deterministic for a given seed, no clock, no I/O.

* :mod:`.spec`     -- :class:`TrialSpec` (model, situation, seed, simulated driver) and the seeding;
* :mod:`.world`    -- :class:`VehicleWorld`: brake chain, ABS, wheel, vehicle, lead car, events;
* :mod:`.core`     -- :class:`SimCore`: the simulator PC's tick (impedance control + world + log row);
* :mod:`.plant`    -- :class:`PlantCore`: the rig side (pedal-motor mechanics + simulated driver);
* :mod:`.row`      -- :class:`LogRow`, whose fields are the columns of trial.csv.

It receives a loaded :class:`~bbw_sim.config.SimConfig` and reads no file.
Nothing here imports the bus, the display, the log writers, the scheduler or
the CLI (``tests/house/test_architecture.py`` checks this).  The drivers that run
the core in some time base live in :mod:`bbw_sim.timebase`.
"""

from ..config import SimConfig
from .core import SimCore
from .plant import PlantCore
from .row import COLUMNS, EXACT_COLUMNS, UNITS, LogRow
from .spec import TrialSpec, trial_rngs
from .world import TrialEvent, VehicleWorld

__all__ = [
    "SimCore",
    "PlantCore",
    "LogRow",
    "COLUMNS",
    "EXACT_COLUMNS",
    "UNITS",
    "SimConfig",
    "TrialSpec",
    "trial_rngs",
    "TrialEvent",
    "VehicleWorld",
]
