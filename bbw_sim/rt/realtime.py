"""Operating-system measures around a real-time loop, each with a fallback.

:class:`RealtimeSetup` is a context manager that, on entry,

1. runs ``gc.collect(); gc.freeze()`` and disables the garbage collector,
2. optionally locks the process's memory (``mlockall(MCL_CURRENT | MCL_FUTURE)``
   through ctypes),
3. optionally pins the calling thread to a set of CPUs,
4. optionally switches the calling thread to ``SCHED_FIFO`` at a given priority
   (with ``SCHED_RESET_ON_FORK``, so a process forked later, a display for
   instance, does not inherit real-time priority),

and on exit undoes each of them in reverse order, also when the loop raised.
:func:`probe_warnings` takes and undoes them at once, to say before a run what it will not get.
A measure that the system refuses (no permission, not Linux) never raises: it
becomes a line in :attr:`RealtimeSetup.warnings`, so the caller decides how to
show it.  :attr:`RealtimeSetup.lines` says what was done for every measure.

Scheduling policy and affinity apply to the *calling thread* only (Linux
semantics of pid 0); memory locking applies to the whole process.
"""

from __future__ import annotations

import ctypes
import gc
import os
import sys
from dataclasses import dataclass
from types import TracebackType

#: Default SCHED_FIFO priority (1..99).  50 is ros2_control's default; it is
#: not above the kernel's threaded interrupt handlers (also 50 on PREEMPT_RT),
#: so the CAN receive path is not starved by our own loop.
DEFAULT_FIFO_PRIORITY = 50

#: ``mlockall`` flags from <sys/mman.h> for Linux on x86 and ARM (they differ
#: on powerpc, sparc and alpha, which we do not support).
MCL_CURRENT = 1
MCL_FUTURE = 2


@dataclass(frozen=True)
class RealtimeOptions:
    """Which OS measures to take around the loop.

    The default only manages the garbage collector, which is always safe; a
    rig run asks for ``fifo_priority=DEFAULT_FIFO_PRIORITY, lock_memory=True``.

    Attributes:
        fifo_priority: SCHED_FIFO priority 1..99, or None to keep the policy.
        lock_memory: lock all current and future pages of the process in RAM.
        cpus: CPU numbers to pin the loop's thread to, or None to keep them.
        manage_gc: collect, freeze and disable the garbage collector.
    """

    fifo_priority: int | None = None
    lock_memory: bool = False
    cpus: frozenset[int] | None = None
    manage_gc: bool = True


def _libc() -> ctypes.CDLL:
    return ctypes.CDLL(None, use_errno=True)


def _errno_text(what: str) -> str:
    err = ctypes.get_errno()
    return f"{what} failed: errno {err} ({os.strerror(err)})"


class RealtimeSetup:
    """Apply :class:`RealtimeOptions` on ``__enter__``, restore on ``__exit__``.

    Example::

        with RealtimeSetup(RealtimeOptions(fifo_priority=50)) as rt:
            for w in rt.warnings:
                log.warning(w)
            loop()
    """

    def __init__(self, options: RealtimeOptions) -> None:
        prio = options.fifo_priority
        if prio is not None and not isinstance(prio, int):
            raise TypeError(f"fifo_priority must be an int 1..99 or None, got {prio!r}")
        self.options = options
        self.lines: list[str] = []
        self.warnings: list[str] = []
        self._undo: list[tuple[str, object]] = []

    # ------------------------------------------------------------------ reporting
    def _ok(self, line: str) -> None:
        self.lines.append(line)

    def _warn(self, line: str) -> None:
        self.lines.append(line)
        self.warnings.append(line)

    # ------------------------------------------------------------------ measures
    def _gc(self) -> None:
        was_enabled = gc.isenabled()
        frozen_before = gc.get_freeze_count()
        collected = gc.collect()
        gc.freeze()
        gc.disable()
        self._undo.append(("gc", (was_enabled, frozen_before)))
        self._ok(f"gc: collected {collected} objects, froze {gc.get_freeze_count()}, disabled during the loop")

    def _mlock(self) -> None:
        if not sys.platform.startswith("linux"):
            self._warn(f"mlockall: not supported on {sys.platform}; pages may be swapped out")
            return
        try:
            libc = _libc()
            rc = libc.mlockall(MCL_CURRENT | MCL_FUTURE)
        except (OSError, AttributeError) as exc:
            self._warn(f"mlockall: unavailable ({exc}); pages may be swapped out")
            return
        if rc != 0:
            self._warn(_errno_text("mlockall(MCL_CURRENT|MCL_FUTURE)") + "; pages may be swapped out")
            return
        self._undo.append(("mlock", libc))
        self._ok("mlockall(MCL_CURRENT|MCL_FUTURE): memory locked")

    def _affinity(self, cpus: frozenset[int]) -> None:
        try:
            before = os.sched_getaffinity(0)
            os.sched_setaffinity(0, cpus)
        except (OSError, AttributeError, ValueError) as exc:
            self._warn(f"CPU affinity {sorted(cpus)}: refused ({exc}); the loop may migrate")
            return
        self._undo.append(("affinity", before))
        self._ok(f"CPU affinity: thread pinned to CPUs {sorted(cpus)}")

    def _fifo(self, prio: int) -> None:
        try:
            before = (os.sched_getscheduler(0), os.sched_getparam(0))
            policy = os.SCHED_FIFO | getattr(os, "SCHED_RESET_ON_FORK", 0)
            os.sched_setscheduler(0, policy, os.sched_param(prio))
        except (OSError, AttributeError) as exc:
            self._warn(
                f"SCHED_FIFO priority {prio}: refused ({exc}); running under the normal "
                "scheduler, expect lateness spikes of hundreds of microseconds"
            )
            return
        self._undo.append(("fifo", before))
        self._ok(f"SCHED_FIFO priority {prio}: on (calling thread, reset on fork)")

    # ------------------------------------------------------------------ protocol
    def __enter__(self) -> RealtimeSetup:
        opts = self.options
        try:
            if opts.manage_gc:
                self._gc()
            else:
                self._ok("gc: left alone")
            if opts.lock_memory:
                self._mlock()
            else:
                self._ok("mlockall: not requested")
            if opts.cpus is not None:
                self._affinity(frozenset(opts.cpus))
            else:
                self._ok("CPU affinity: not requested")
            if opts.fifo_priority is not None:
                self._fifo(opts.fifo_priority)
            else:
                self._ok("SCHED_FIFO: not requested (normal scheduler)")
        except BaseException:
            self.restore()
            raise
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.restore()

    def restore(self) -> None:
        """Undo every measure taken, newest first.  Safe to call twice; never raises
        ``OSError`` (a failure to restore is appended to :attr:`warnings`)."""
        while self._undo:
            kind, state = self._undo.pop()
            try:
                if kind == "fifo":
                    policy, param = state  # type: ignore[misc]
                    os.sched_setscheduler(0, policy, param)
                elif kind == "affinity":
                    os.sched_setaffinity(0, state)  # type: ignore[arg-type]
                elif kind == "mlock":
                    state.munlockall()  # type: ignore[attr-defined]
                elif kind == "gc":
                    was_enabled, frozen_before = state  # type: ignore[misc]
                    if frozen_before == 0:
                        gc.unfreeze()
                    if was_enabled:
                        gc.enable()
            except OSError as exc:
                self.warnings.append(f"restoring {kind} failed: {exc}")


def probe_warnings(options: RealtimeOptions) -> tuple[str, ...]:
    """Take the OS measures of ``options`` and undo them at once (the garbage collector left alone):
    the warnings a loop run with them will get, known before it starts, so a caller can show them
    before the first trial instead of only logging them after it."""
    from dataclasses import replace

    setup = RealtimeSetup(replace(options, manage_gc=False))
    with setup:
        pass
    return tuple(setup.warnings)
