"""The virtual study: N simulated subjects, each through the whole protocol in simulated time.

* :mod:`.runner`    -- ``bbw-sim study``: the orchestration (the set-up, the chunks handed to an
  executor, the end of the study and the analysis) and what the command prints;
* :mod:`.subjects`  -- the study's subjects: their labels, population indices and seeds;
* :mod:`.vary`      -- ``--vary``: config overrides from a YAML, merged and validated again;
* :mod:`.disk`      -- the logs' size, estimated, and the disk check before a study starts;
* :mod:`.files`     -- the study's folder: study.json (the manifest), study.jsonl (the events), a
  study opened anew or resumed, and what a subject's session folder says (status, rows);
* :mod:`.chunks`    -- a chunk of subjects run in a worker (or in this process): one subject's
  session, staged then moved into sessions/ once complete;
* :mod:`.executors` -- where the chunks run: in this process, a local pool of worker processes
  (rebuilt when a worker dies), Dask; stop requests;
* :mod:`.progress`  -- the progress display's watch over the folders, and the run's report;
* :mod:`.workers`   -- where the worker processes come from (one server, forked per worker);
* :mod:`.preload`   -- what that server imports and warms before it forks.
"""
