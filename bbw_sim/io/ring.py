"""A lock-free single-producer, single-consumer ring of fixed-size records in shared memory.

The 1 kHz loop must never wait for a disk, a formatter or the GIL of another
thread.  It writes each log row (and each raw CAN frame) into one of these
rings with one ``struct.pack_into`` (about a microsecond) and moves on; a
separate writer process drains the ring, formats and writes files.

Layout: a 64-byte header (write index, read index, dropped count, all uint64)
then ``capacity`` records.  The producer writes the record, then advances the
write index; the consumer reads up to the write index, then advances the read
index.  The indices are read and written as whole aligned 8-byte words
(``ctypes.c_uint64`` over the shared buffer: one load, one store), never through
``struct``, whose standard-size codes move them a byte at a time: the other
process could then read an index half written, a write index that went back,
and the consumer would re-read old records or skip new ones (seen in CI as
trial logs whose rows ran twice; ``tests/io/test_ring.py`` reproduces it).  On
x86-64 stores are not reordered with other stores, so a record is whole before
the index that publishes it; other architectures would need a fence here.  A full ring drops the newest record and counts it: the loop never
blocks (the README states the capacity in seconds).  A drop is a lost row: the
real-time log reports it (``RealtimeLog.health()``: ``log_ring_dropped``) and
the loop aborts the trial.
"""

from __future__ import annotations

import ctypes
import struct
from multiprocessing import shared_memory

_HEADER_BYTES = 64
_WRITE, _READ, _DROPPED = 0, 8, 16  # byte offsets of the header's three uint64 words


class ShmRing:
    def __init__(self, record_format: str, capacity: int, name: str | None = None) -> None:
        self.fmt = struct.Struct("<" + record_format.lstrip("<"))
        self.capacity = int(capacity)
        if self.capacity < 1:
            raise ValueError(f"a ring needs a capacity of at least 1 record, not {capacity}")
        size = _HEADER_BYTES + self.capacity * self.fmt.size
        if name is None:
            self.shm = shared_memory.SharedMemory(create=True, size=size)
            self.owner = True
        else:
            self.shm = shared_memory.SharedMemory(name=name)
            self.owner = False  # attached from a child process: the owner unlinks
        self.buf = self.shm.buf
        # whole-word views of the header (the shared buffer is page aligned, so these are aligned)
        self._wi = ctypes.c_uint64.from_buffer(self.buf, _WRITE)
        self._ri = ctypes.c_uint64.from_buffer(self.buf, _READ)
        self._di = ctypes.c_uint64.from_buffer(self.buf, _DROPPED)
        if name is None:
            self._wi.value = self._ri.value = self._di.value = 0
        self._w = self._wi.value

    @property
    def name(self) -> str:
        return self.shm.name

    def spec(self) -> tuple[str, int, str]:
        """What another process needs to attach: (format, capacity, name)."""
        return self.fmt.format, self.capacity, self.shm.name

    # ---------------------------------------------------------------- producer
    def push(self, values: tuple) -> bool:
        """Append one record; False (and counted) if the ring is full.  Never blocks."""
        w = self._w
        if w - self._ri.value >= self.capacity:
            self._di.value += 1  # only the producer writes it
            return False
        self.fmt.pack_into(self.buf, _HEADER_BYTES + (w % self.capacity) * self.fmt.size, *values)
        w += 1
        self._w = w
        self._wi.value = w  # one store: the record is published whole
        return True

    # ---------------------------------------------------------------- consumer
    def drain(self, limit: int | None = None) -> list[tuple]:
        """Every record written since the last drain (oldest first), at most ``limit``."""
        w, r = self._wi.value, self._ri.value
        if limit is not None:
            w = min(w, r + limit)
        size = self.fmt.size
        out = [self.fmt.unpack_from(self.buf, _HEADER_BYTES + (i % self.capacity) * size) for i in range(r, w)]
        self._ri.value = w
        return out

    @property
    def pending(self) -> int:
        """Records written and not yet drained."""
        return self._wi.value - self._ri.value

    @property
    def dropped(self) -> int:
        return self._di.value

    def __del__(self) -> None:
        # the word views hold the shared buffer: drop them first, or SharedMemory's own finaliser
        # cannot close it ("cannot close exported pointers exist")
        self._wi = self._ri = self._di = None  # type: ignore[assignment]

    def close(self) -> None:
        self._wi = self._ri = self._di = None  # type: ignore[assignment]  # release their hold on the buffer
        self.buf = None  # type: ignore[assignment]
        try:
            self.shm.close()
        except BufferError:
            pass
        if self.owner:
            try:
                self.shm.unlink()
            except FileNotFoundError:
                pass
