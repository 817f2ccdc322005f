"""Closing a trial's logs while the next runs (bbw_sim.io.background) and writing a file from a reused
buffer (bbw_sim.io.triallog.write_new_from)."""

from __future__ import annotations

import hashlib
import os
import threading
import time
from pathlib import Path

import pytest

from bbw_sim.io.background import InOrder
from bbw_sim.io.triallog import write_buffer, write_new_from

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


@pytest.mark.parametrize("n", [0, 1, 4095, 4096, 4097, 3 * 1024 * 1024 + 17])
def test_a_file_written_from_a_reused_buffer_holds_exactly_its_bytes(tmp_path, n):
    data = os.urandom(n)
    buf = write_buffer(n + 16)
    buf[:n] = data
    buf[n:n + 16] = b"x" * 16  # whatever follows in the buffer is not written
    p = tmp_path / f"f{n}"
    write_new_from(p, buf, n)
    assert p.read_bytes() == data
    assert hashlib.sha256(p.read_bytes()).hexdigest() == hashlib.sha256(data).hexdigest()
    with pytest.raises(FileExistsError):  # never overwritten
        write_new_from(p, buf, n)
    assert p.read_bytes() == data
