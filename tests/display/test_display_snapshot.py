"""SharedSnapshot: the lock-free hand-over from the 1 kHz loop to the display process.

Behaviour only; what a write costs is measured by ``bbw_sim.bench.micro``.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import time

import pytest

from bbw_sim.display import Phase, SharedSnapshot, Snapshot, visual_angle_rad

SPAWN = mp.get_context("spawn")
WRITE_PERIOD_S = 10e-6
N_STRESS = 50_000


def _consistent(i: int) -> Snapshot:
    """Snapshot number ``i``: every field is a known function of i, so a torn read shows."""
    return Snapshot(
        t_s=float(i),
        gap_m=2.0 * i,
        lead_visual_angle_rad=3.0 * i,
        speed_m_s=4.0 * i,
        phase=Phase(i % len(Phase)),
        abs_active=bool(i % 2),
        estop=bool(i % 3 == 0),
        message=i % 7,
        trial=i,
    )


def _is_consistent(s: Snapshot) -> bool:
    i = s.trial
    return s == _consistent(i)


def _reader_child(shared: SharedSnapshot, conn) -> None:
    conn.send(shared.read_with_seq())
    conn.close()


def _writer_child(shared: SharedSnapshot, n: int, go) -> None:
    """Write ``n`` snapshots, one every WRITE_PERIOD_S (busy-waiting: 5000 x the real 20 Hz)."""
    go.wait(10)
    clock = time.perf_counter
    for i in range(1, n + 1):
        t0 = clock()
        shared.write(_consistent(i))
        while clock() - t0 < WRITE_PERIOD_S:
            pass


def test_round_trip_in_process() -> None:
    shared = SharedSnapshot()
    assert shared.read() is None and shared.sequence == 0
    snap = Snapshot(12.5, 20.0, visual_angle_rad(1.8, 20.0), 20.0, Phase.BRAKING, True, False, 2, 7)
    shared.write(snap)
    got = shared.read()
    assert got == snap
    assert isinstance(got.phase, Phase) and got.phase is Phase.BRAKING
    assert isinstance(got.abs_active, bool) and isinstance(got.trial, int)
    shared.write(snap._replace(t_s=13.0))
    assert shared.sequence == 4


def test_round_trip_across_processes() -> None:
    shared = SharedSnapshot()
    snap = Snapshot(3.25, 41.5, visual_angle_rad(1.8, 41.5), 27.7, Phase.FOLLOWING, False, True, 1, 4)
    shared.write(snap)
    here, there = SPAWN.Pipe()
    p = SPAWN.Process(target=_reader_child, args=(shared, there))
    p.start()
    assert here.poll(20), "reader child sent nothing"
    seq, got = here.recv()
    p.join(5)
    assert p.exitcode == 0
    assert seq == 2 and got == snap


def test_no_torn_reads_under_a_concurrent_writer() -> None:
    """A writer in another process writes every 10 us; every read must be one whole snapshot.

    Only the reader's give-up (``(-1, None)``, no snapshot at all) is allowed
    instead, and only rarely.

    (Back-to-back writes, one per 0.5 us, can starve a reader: its copy takes
    about as long.  The real writer publishes every 50 ms.)
    """
    shared = SharedSnapshot()
    go = SPAWN.Event()
    p = SPAWN.Process(target=_writer_child, args=(shared, N_STRESS, go))
    p.start()
    go.set()
    reads, distinct, gave_up, last = 0, 0, 0, None
    deadline = time.monotonic() + 15
    while p.is_alive() and time.monotonic() < deadline:
        seq, s = shared.read_with_seq()
        if s is None:
            # -1: the writer sat mid-write for READ_TIMEOUT_S (descheduled on a busy machine);
            # legal, the display then keeps its previous snapshot.  It must stay rare.
            gave_up += seq == -1
            continue
        assert _is_consistent(s), f"torn read: {s}"
        reads += 1
        distinct += s.trial != last
        last = s.trial
    p.join(5)
    assert p.exitcode == 0
    assert shared.read() == _consistent(N_STRESS)
    assert reads > 1000 and distinct > 10  # the reader really raced the writer
    assert gave_up <= max(3, reads // 1000), f"reader gave up {gave_up} times in {reads} reads"


def test_reader_gives_up_on_a_writer_that_died_mid_write() -> None:
    shared = SharedSnapshot()
    shared.write(Snapshot(t_s=1.0))
    shared._seq_view[0] = 3.0  # odd: as if the writer died between its two counter stores
    assert shared.read_with_seq() == (-1, None)
    shared._seq = 2
    shared.write(Snapshot(t_s=2.0))
    assert shared.read().t_s == 2.0


def test_visual_angle() -> None:
    assert visual_angle_rad(1.8, 20.0) == pytest.approx(2 * math.atan(0.045))
    assert visual_angle_rad(1.8, 0.0) == math.pi
    assert visual_angle_rad(1.8, math.inf) == 0.0
