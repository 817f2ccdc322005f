"""Drivers of the trial core, one per time base (Gymnasium's one env, many wrappers):

* :mod:`.simulated` -- simulated time, the virtual rig in-process, as fast as the core goes;
* :mod:`.live`      -- real time over CAN, against a rig or the virtual plant process;
* :mod:`.bench`     -- the live driver's timing figures (``bbw-sim bench``);
* :mod:`.microbench` -- in-process costs of the tick's pieces (codec, display hand-over, physics),
  printed by ``bbw-sim bench`` or alone (``python -m bbw_sim.run.microbench``).

Replay and the vectorised study will sit beside them.  Only this package (and
the plant process) imports the edges: :mod:`bbw_sim.rig`, :mod:`bbw_sim.rt`,
:mod:`bbw_sim.io` and :mod:`bbw_sim.display`.
"""
