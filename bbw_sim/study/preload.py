"""Imported by the study's worker server only (:mod:`bbw_sim.study.workers`), before it forks a
worker: it ties the server to the study's process, then imports and loads what every worker would
otherwise import and load on its own.  Nothing here changes a result; a failure in the warm-up only
loses the head start (a worker then imports what it needs itself)."""

from __future__ import annotations

import gc
import os

from .workers import die_with_parent

#: this process's id: a worker forked from it checks that its parent is still this process
SERVER_PID = os.getpid()

# SIGKILL when the study's process dies.  Had it died already, no worker holds the server's "alive"
# pipe open, so multiprocessing's server leaves by itself once this import is done.
die_with_parent()


def _warm() -> None:
    import pyarrow.parquet  # noqa: F401  (the trial logs)
    import scipy.signal  # noqa: F401  (the judgement's band-pass, Model 5's low-pass: 1.0 s to import)

    from ..analysis import phaseplane  # noqa: F401
    from ..kernel import jit_enabled
    from ..session import runner  # noqa: F401
    from . import chunks, executors  # noqa: F401  (what a worker unpickles: run_chunk, the pool's initializer)

    if not jit_enabled():
        return
    from ..config import load_config
    from ..trial import PlantCore, SimCore, TrialSpec
    from ..trial.fastloop import run_compiled

    cfg = load_config()
    spec = TrialSpec(next(iter(cfg.models.models)), next(iter(cfg.scenario.situations)), 0)
    run_compiled(SimCore(cfg, spec), PlantCore(cfg, spec), 1)  # loads the compiled trial from numba's cache


# No collections while warming up: the imports make some 270 000 objects and almost no garbage (1 500
# objects left for the cycle collector), yet its passes over them are a noticeable share of the warm-up.
# Python's documentation for gc.freeze gives this recipe for a process
# that forks: disable early, freeze before the fork, enable for the children.
gc.disable()
try:
    _warm()
except Exception:  # noqa: BLE001 - only a head start
    pass
finally:
    gc.freeze()  # what is loaded stays shared: a worker's collections do not write to (so copy) its pages
    gc.enable()  # for the workers (they make and drop objects for as long as the study runs)
