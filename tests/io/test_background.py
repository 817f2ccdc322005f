"""Closing a trial's logs while the next runs (bbw_sim.io.background), and the Parquet writer's reused
buffer (bbw_sim.io.files.write_buffer)."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from bbw_sim.io.background import InOrder
from bbw_sim.io.marker import check_complete
from bbw_sim.io.triallog import TrialLogWriter, read_rows
from bbw_sim.trial import COLUMNS, UNITS

JOB_S = 0.02  # s, how long a test job takes (only to let the next one queue up behind it)


def test_jobs_run_one_at_a_time_in_the_order_given():
    done, running = [], []
    q = InOrder("test")

    def job(k: int):
        def run():
            running.append(k)
            assert len(running) == 1, running  # never two at once
            time.sleep(JOB_S)
            done.append(k)
            running.remove(k)

        return run

    for k in range(5):
        q.submit(job(k))
    q.wait()
    assert done == list(range(5))


def test_a_failed_job_is_raised_by_the_next_submit_and_that_job_does_not_run():
    ran = []
    q = InOrder("test")

    def fail():
        raise OSError(28, "No space left on device")

    q.submit(fail)
    with pytest.raises(OSError, match="No space"):
        q.submit(lambda: ran.append(1))
    q.wait()  # raised once only
    assert ran == []


def test_a_job_runs_in_another_thread_while_the_caller_goes_on():
    started, release = threading.Event(), threading.Event()
    q = InOrder("test")
    q.submit(lambda: (started.set(), release.wait(5)))
    assert started.wait(5) and q.busy  # the caller is here while the job waits
    release.set()
    q.wait()
    assert not q.busy


def test_parquet_logs_written_one_after_another_from_the_reused_buffer_read_back_exactly(tmp_path):
    """A thread's write buffer is reused: a smaller file after a larger one must not carry its bytes, and
    each marker's SHA-256 (taken from the buffer, not the disk) must be the file's."""
    rng = np.random.default_rng(7)
    for k, n in enumerate((20_000, 300, 5_000)):
        data = rng.standard_normal((n, len(COLUMNS)))
        log = TrialLogWriter(tmp_path / f"t{k}", columns=COLUMNS, rows_name="trial.parquet", units=UNITS)
        log.row_block(data)
        log.event("end", t_s=0.0)
        log.close()
        assert check_complete(tmp_path / f"t{k}") is None  # sizes and SHA-256 against the files on disk
        rows = read_rows(tmp_path / f"t{k}" / "trial.parquet")
        assert all(np.array_equal(rows[c], data[:, j]) for j, c in enumerate(COLUMNS))
