"""The two time bases that drive the trial core (Gymnasium's one env, many wrappers):

* :mod:`.simulated` -- simulated time, the virtual rig in-process, as fast as the core goes;
* :mod:`.live`      -- real time over CAN, against a rig or the virtual plant process;
* :mod:`.single`    -- ``bbw-sim trial``: one trial in either time base, printed;
* :mod:`.stopping`  -- the signals every run handles alike, and its exit status then.

The session, study, replay and bench packages use these; the edges (:mod:`bbw_sim.rig`,
:mod:`bbw_sim.rt`, :mod:`bbw_sim.io`, :mod:`bbw_sim.display`) are imported from here
and from those packages, never from the core.
"""
