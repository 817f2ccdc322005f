"""What the display needs from the 1 kHz loop, and a lock-free way to hand it over.

The control loop publishes a :class:`Snapshot` every 50th tick (20 Hz) into a
:class:`SharedSnapshot`; the display process reads the latest one when it draws
a frame.  This is the rule of haptic frameworks such as CHAI3D: the haptic loop
never waits for graphics, graphics reads a snapshot.

:class:`SharedSnapshot` is a *seqlock* over a ``multiprocessing.RawArray`` of
doubles (no lock, no syscall):

* slot 0 is a sequence counter, slots 1.. hold the snapshot's fields in
  :data:`FIELDS` order;
* the (single) writer makes the counter odd, writes the fields, makes it even
  again; it never waits;
* a reader copies the counter, the fields and the counter again and retries
  when the counter was odd or changed (a torn read).

Memory ordering: CPython issues plain stores; x86-64's total store order keeps
them in program order, so the protocol is exact there.  On weakly ordered CPUs
(ARM) a torn read could in principle pass unnoticed; the consequence is one
display frame drawn from two neighbouring snapshots, never anything on the
control side.

A ``write`` costs about a microsecond (``python -m bbw_sim.bench.micro`` prints
the medians; with a live display process reading the same cache line,
``pytest -s tests/display/test_display_runner.py`` prints it).
"""

from __future__ import annotations

import math
import struct
from typing import NamedTuple

from ..rt.seqlock import SeqlockArray

__all__ = ["Phase", "Snapshot", "SharedSnapshot", "FIELDS", "visual_angle_rad"]


# What the session is doing; selects the screen the subject sees.  One enum for the
# whole project (log column "phase", VisualCue.phase in the DBC, the display):
# IDLE text screen, PRACTICE driving + banner, FOLLOWING / BRAKING / STOPPED
# driving scene (the subject is not told the lead car brakes), COLLISION driving
# scene + overlay, RATING the five-response prompt, BREAK and END text screens.
from ..phases import Phase  # noqa: E402


class Snapshot(NamedTuple):
    """The display's view of one control tick (SI units).

    ``lead_visual_angle_rad`` is the angle the lead car subtends at the driver's
    eye, theta = 2 atan(w / 2d) (see :func:`visual_angle_rad`); the renderer
    sizes the car from it.  ``estop`` is the *control loop's* E-stop state
    (torque is off), which the display shows; the display's own request travels
    the other way through :class:`bbw_sim.display.keys.EStopFlag`.
    ``message`` selects an extra text from ``config/display.yaml`` ``messages``
    (0 = none); ``trial`` is the 1-based trial number (0 = none), echoed back in
    rating events so a late key press cannot be filed under the wrong trial.
    """

    t_s: float = 0.0
    gap_m: float = math.inf
    lead_visual_angle_rad: float = 0.0
    speed_m_s: float = 0.0
    phase: Phase = Phase.IDLE
    abs_active: bool = False
    estop: bool = False
    message: int = 0
    trial: int = 0


FIELDS: tuple[str, ...] = Snapshot._fields
"""Field order in the shared array (after the sequence counter)."""

_PAYLOAD = struct.Struct("=" + "d" * len(FIELDS))
_SEQ = struct.Struct("=d")
_NSLOTS = 1 + len(FIELDS)


# The angle subtended by the lead car, 2 atan(w / 2d) (pi at a collision, 0 at an infinite gap):
# one implementation, the physics', for the simulator and the display alike.
from ..models.lead_car import visual_angle as visual_angle_rad  # noqa: E402


def _to_snapshot(v: tuple[float, ...]) -> Snapshot:
    try:
        phase = Phase(int(v[4]))
    except ValueError:
        phase = Phase.IDLE
    return Snapshot(v[0], v[1], v[2], v[3], phase, v[5] != 0.0, v[6] != 0.0, int(v[7]), int(v[8]))


class SharedSnapshot(SeqlockArray):
    """The latest :class:`Snapshot`, shared between one writer and any readers.

    Create it in the parent before starting the display process and pass it to
    the child as a ``Process`` argument (works with fork, spawn and forkserver).

    >>> shared = SharedSnapshot()
    >>> shared.write(Snapshot(t_s=1.0, gap_m=20.0, phase=Phase.BRAKING))   # 1 kHz side
    >>> shared.read().gap_m                                                # display side
    20.0
    """

    PAYLOAD = _PAYLOAD
    READ_TIMEOUT_S = SeqlockArray.READ_TIMEOUT_S

    def write(self, snap: Snapshot) -> None:
        """Publish one record; never blocks.  One writer only (the control loop)."""
        self._write(snap)

    def read_with_seq(self):  # -> (sequence, record or None): (0, None) before the first write, (-1, None) given up
        seq, values = self._read()
        return seq, (None if values is None else _to_snapshot(values))

    def read(self) -> Snapshot | None:
        """The latest consistent snapshot, or ``None`` if none was written yet."""
        return self.read_with_seq()[1]

    @property
    def sequence(self) -> int:
        """The current sequence counter (even when consistent; 2 x number of writes)."""
        return int(self._seq_view[0])
