"""CPU time of a process, for the bench's per-process CPU figures (Linux /proc)."""

from __future__ import annotations

import math
import os
from pathlib import Path


def usable_cpus() -> int:
    """The processors this process may run on (its affinity where the system has one), at least 1."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return os.cpu_count() or 1


def cpu_seconds(pid: int) -> float:
    """utime + stime of process ``pid`` in seconds; NaN if it cannot be read."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return math.nan
