"""Figures of speed and timing, printed by commands, never asserted by tests.

* :mod:`.realtime`    -- ``bbw-sim bench``: the live loop against the plant, its lateness and round trips;
* :mod:`.micro`       -- in-process costs of a tick's pieces (``python -m bbw_sim.bench.micro``);
* :mod:`.study`       -- ``make bench-study``: trial-steps/s of a trial and of a study;
* :mod:`.drivercheck` -- does the simulated driver behave like the paper's drivers (Table 1 from simulated trials).
"""
