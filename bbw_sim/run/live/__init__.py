"""Real time over CAN: the live driver and its parts, one concern per module.

* :mod:`.driver`    -- :class:`LiveDriver`: bus, log writer, scheduler, plant process; arm / tick /
  pause / abort; ``run(specs)`` for any number of trials;
* :mod:`.link`      -- :class:`SimulatorLink`: the per-tick link decision (watchdog, E-stop, rig
  fault, re-arm), frames in, frames out, no clock or bus;
* :mod:`.phaselock` -- :class:`PhaseLock`: ticks placed just after the rig's PedalState arrivals;
* :mod:`.plantproc` -- starting and stopping the virtual plant process;
* :mod:`.single`    -- ``bbw-sim trial --rig``: one trial, printed.
"""

from .driver import LiveDriver, LiveReport, TrialRecord
from .link import SimulatorLink

__all__ = ["LiveDriver", "LiveReport", "TrialRecord", "SimulatorLink"]
