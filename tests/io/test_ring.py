"""The shared-memory ring between the 1 kHz loop and the log writer (bbw_sim/io/ring.py)."""

from __future__ import annotations

import multiprocessing as mp

from bbw_sim.io.ring import ShmRing

STRESS_RECORDS = 1_000_000  # about 3 s: at this count the byte-wise index of the old ring broke every run
STRESS_CAPACITY = 30_000  # the rows ring's size at 1 kHz (rtlog.RING_SECONDS)


def test_push_drain_full_and_dropped():
    ring = ShmRing("dd", 3)
    try:
        assert all(ring.push((float(i), -float(i))) for i in range(3))
        assert not ring.push((9.0, 9.0)) and ring.dropped == 1  # full: the newest is dropped, counted
        assert ring.pending == 3
        assert ring.drain(2) == [(0.0, -0.0), (1.0, -1.0)]
        assert ring.push((3.0, -3.0))
        assert ring.drain() == [(2.0, -2.0), (3.0, -3.0)] and ring.pending == 0
    finally:
        ring.close()


def _produce(spec: tuple, n: int) -> None:
    ring = ShmRing(spec[0], spec[1], name=spec[2])
    i = 0
    while i < n:
        if ring.push((float(i),)):
            i += 1
    ring.close()


def test_another_process_reads_every_record_once_in_order():
    """A producer process as fast as it can against the draining consumer: every record arrives
    exactly once, in order (index words read half written would make a trial log's rows run twice)."""
    ring = ShmRing("d", STRESS_CAPACITY)
    try:
        p = mp.get_context("spawn").Process(target=_produce, args=(ring.spec(), STRESS_RECORDS))
        p.start()
        expected = 0
        breaks = []
        while p.is_alive() or ring.pending:
            for (v,) in ring.drain(2000):
                if v != expected and len(breaks) < 5:
                    breaks.append((expected, v))
                expected = int(v) + 1
        p.join(30)
        assert p.exitcode == 0
        assert not breaks, f"records out of order or repeated (expected, got): {breaks}"
        assert expected == STRESS_RECORDS
    finally:
        ring.close()
