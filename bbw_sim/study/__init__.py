"""The virtual study: N simulated subjects, each through the whole protocol in simulated time.

* :mod:`.runner`  -- ``bbw-sim study``: the subjects' seeds, the chunks, the executors (in this
  process, a local pool, Dask), the progress display, the manifest and the analysis;
* :mod:`.workers` -- where the worker processes come from (one server, forked per worker);
* :mod:`.preload` -- what that server imports and warms before it forks.
"""
