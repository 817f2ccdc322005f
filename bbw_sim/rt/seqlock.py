"""The reader's side of a seqlock over a shared array of doubles (one writer, any readers).

Slot 0 is the sequence: odd while the writer is in the middle of a write, even (and
grown by 2) once the values are whole.  :func:`read_consistent` retries torn reads,
yielding the CPU now and then in case the writer was preempted mid-write, and gives up
after ``timeout_s`` and at least ``min_spins`` attempts (a reader that was itself
paused is no proof that the writer died).  Used by the display's snapshot
(:mod:`bbw_sim.display.snapshot`) and the experimenter's monitor (:mod:`.monitor`).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import Any

_yield_cpu = getattr(os, "sched_yield", lambda: time.sleep(0))
#: Byte offset of the values after the sequence slot.
VALUES_OFFSET = 8


def read_consistent(
    seq_view: Any,
    buf: Any,
    unpack_from: Callable[[Any, int], tuple],
    timeout_s: float,
    spins_per_yield: int,
    min_spins: int,
) -> tuple[int, tuple | None]:
    """``(sequence, values)``: ``(0, None)`` before the first write, ``(-1, None)`` after giving up."""
    deadline = 0.0
    spins = 0
    while True:
        s1 = seq_view[0]
        if s1 == 0.0:
            return 0, None
        if not int(s1) & 1:
            values = unpack_from(buf, VALUES_OFFSET)
            if seq_view[0] == s1:
                return int(s1), values
        spins += 1
        if spins % spins_per_yield == 0:
            now = time.monotonic()
            if deadline == 0.0:
                deadline = now + timeout_s
            elif now > deadline and spins >= min_spins:
                return -1, None
            _yield_cpu()


class SeqlockArray:
    """One writer's latest record of doubles (``PAYLOAD``, a subclass's ``struct.Struct``) in shared
    memory, readable whole from any process.  Create it before starting the reader process and pass
    it as a ``Process`` argument (it pickles only then, as its RawArray does)."""

    PAYLOAD: Any = None  # struct.Struct of the values ("=" + "d" * n)
    READ_TIMEOUT_S = 0.010  # s, how long a reader retries torn reads before giving up
    _SPINS_PER_YIELD = 32
    _MIN_SPINS = 4096

    def __init__(self) -> None:
        import multiprocessing as mp

        self._array = mp.RawArray("d", 1 + self.PAYLOAD.size // 8)
        self._attach()

    def _attach(self) -> None:
        self._buf = memoryview(self._array).cast("B")
        self._seq_view = self._buf.cast("d")
        self._seq = int(self._seq_view[0])
        self._pack_into = self.PAYLOAD.pack_into  # bound once: a write is a handful of C calls
        self._unpack_from = self.PAYLOAD.unpack_from

    def __getstate__(self) -> dict[str, object]:
        return {"array": self._array}

    def __setstate__(self, state: dict[str, object]) -> None:
        self._array = state["array"]
        self._attach()

    def _write(self, values: Any) -> None:
        """Publish ``values``; never blocks.  One writer only."""
        seq = self._seq + 1
        view = self._seq_view
        view[0] = seq  # odd: write in progress
        self._pack_into(self._buf, VALUES_OFFSET, *values)
        view[0] = seq + 1  # even: consistent
        self._seq = seq + 1

    def _read(self) -> tuple[int, tuple | None]:
        return read_consistent(
            self._seq_view, self._buf, self._unpack_from, self.READ_TIMEOUT_S, self._SPINS_PER_YIELD, self._MIN_SPINS
        )
