"""The control loop's side of the display: publish a snapshot every 50th tick, poll the E-stop.

The loop never waits for graphics (the haptic-loop rule, as in CHAI3D): :meth:`LoopDisplay.publish`
writes a seqlock snapshot in shared memory (about a microsecond) and the
display process draws it at its own 20 Hz.  :attr:`LoopDisplay.estop` is the
lock-free flag the display's E-stop key sets; the loop reads it every tick.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from ..errors import UserError
from ..rt.procstat import cpu_seconds
from .snapshot import SharedSnapshot, Snapshot

READY_TIMEOUT_S = 15.0  # s, for the display process to open its window (or SDL's dummy driver)


def snapshot_of(sim: Any, t_s: float, estop: bool, trial: int = 0, message: int = 0) -> Snapshot:
    """The display's view of a :class:`bbw_sim.trial.SimCore` at tick time t_s."""
    w = sim.world
    return Snapshot(t_s, w.gap_m, w.visual_angle_rad, w.w.v_m_s, w.phase, bool(w.b.abs_active), estop, message, trial)


class LoopDisplay:
    def __init__(self, shared: SharedSnapshot, proc: Any) -> None:
        self.shared = shared
        self.proc = proc
        self.estop = proc.estop
        self.events = proc.events
        self._cpu0 = cpu_seconds(proc.pid) if proc.pid else math.nan
        self._t0 = _now()

    @classmethod
    def start(
        cls,
        look: Any,
        lead_width_m: float,
        frame_rate_hz: float,
        record_frames_dir: str | Path | None = None,
        driver: str | None = None,
    ) -> LoopDisplay:
        """The display process, started: ``look`` is the run's DisplayConfig, the lead car ``lead_width_m`` wide
        (m), frames at ``frame_rate_hz`` (Hz) (:func:`bbw_sim.config.display.display_parts` gives all three)."""
        from .runner import DisplayProcess

        shared = SharedSnapshot()
        proc = DisplayProcess(
            shared,
            look,
            lead_width_m=lead_width_m,
            driver=driver,
            record_frames_dir=record_frames_dir,
            frame_rate_hz=frame_rate_hz,
        ).start()
        if not proc.wait_ready(READY_TIMEOUT_S):
            proc.stop()
            raise UserError(
                f"the display did not open within {READY_TIMEOUT_S:.0f} s "
                f"(set BBW_DISPLAY=dummy to run without a screen)"
            )
        return cls(shared, proc)

    def publish(self, sim: Any, t_s: float, estop: bool, trial: int = 0, message: int = 0) -> None:
        self.shared.write(snapshot_of(sim, t_s, estop, trial, message))

    def show(self, phase: Any, trial: int = 0, message: int = 0, t_s: float = 0.0) -> None:
        """A screen between trials (the rating prompt, practice, break, end): no driving scene.
        For a break, ``t_s`` is the time left (the renderer counts it down)."""
        self.shared.write(Snapshot(t_s=t_s, phase=phase, message=message, trial=trial))

    def alive(self) -> bool:
        return self.proc.is_alive()

    def cpu_fraction(self) -> float:
        wall = _now() - self._t0
        return (cpu_seconds(self.proc.pid) - self._cpu0) / wall if wall > 0 and self.proc.pid else math.nan

    def stop(self) -> None:
        self.proc.stop()


def _now() -> float:
    import time

    return time.perf_counter()
