"""Real time over CAN: the live loop and its parts, one concern per module.

* :mod:`.driver`    -- :class:`LiveLoop`: bus, log writer, scheduler, plant process; arm / tick /
  pause / abort; ``run(specs)`` for any number of trials;
* :mod:`.reasons`   -- :class:`LinkFault`: why the link stops the torque, with its bus code and monitor number;
* :mod:`.link`      -- :class:`SimulatorLink`: the per-tick link decision (watchdog, E-stop, rig
  fault, re-arm), frames in, frames out, no clock or bus;
* :mod:`.phaselock` -- :class:`PhaseLock`: ticks placed just after the rig's PedalState arrivals;
* :mod:`.plantproc` -- starting and stopping the virtual plant process;
* :mod:`.single`    -- ``bbw-sim trial --rig``: one trial, printed.
"""

from .link import SimulatorLink
from .loop import LiveLoop, LiveReport, TrialRecord

__all__ = ["LiveLoop", "LiveReport", "TrialRecord", "SimulatorLink"]
