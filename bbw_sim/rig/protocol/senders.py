"""Signs of a second sender, per received frame: :class:`SenderWatch` (hw/README.md, "Rig rules" R1-R3
and "Simulator rules" 8).  The rig's guard and the simulator's link both decode through one.

For the IDs it *watches* (the frames one trusted peer sends every period: MotorCommand on the
rig, PedalState and MotorFeedback on the simulator) it raises:

* ``rate``: more 11-bit frames of that ID than ``RATE_WINDOW_PERIODS + RATE_SLACK_FRAMES`` within
  ``RATE_WINDOW_PERIODS`` periods, by receive timestamp (a stall of the receiver that queues
  frames does not count; a clock stepping back restarts the window).  A frame the caller's
  ``exempt`` accepts (on the rig: a disable frame of the locked session) that the validator
  accepted with the counter exactly one past the previous one is taken back out of the window:
  the simulator's exit burst (the tick's command, then the disable frame repeated) is no second
  source, and such a frame can only stop the motor;
* ``stale``: a frame with a valid checksum but a stale counter.  After a gap of more than
  ``MAX_COUNTER_STEP - 0.5`` of the ID's periods since its last accepted frame the counter
  reference restarts first (frames may have been lost beyond what the counter can tell);

and for every ID, ``rejected``: ``BAD_FRAME_REJECTS`` rejections within ``BAD_FRAME_WINDOW_S``
(by ``now``; a clock stepping back restarts the window).  The signs are attributes set by each
:meth:`SenderWatch.decode`; the caller decides what they mean.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from .frames import MAX_COUNTER_STEP, Frame
from .validator import FrameValidator

#: More frames of a watched ID than RATE_WINDOW_PERIODS + RATE_SLACK_FRAMES within RATE_WINDOW_PERIODS
#: periods is a second source; the slack covers a sender's jitter.
RATE_WINDOW_PERIODS = 10
RATE_SLACK_FRAMES = 3
#: Rejected frames of one ID that raise bad_frame ...
BAD_FRAME_REJECTS = 3
#: ... within this window, s.
BAD_FRAME_WINDOW_S = 0.1
#: Periods of silence after which the counter reference of an ID restarts (a longer gap may hide a wrap).
RESYNC_GAP_PERIODS = MAX_COUNTER_STEP - 0.5


class SenderWatch:
    """Decodes through ``rx`` and notes the signs above; ``watched`` are the IDs of the trusted peer's
    periodic frames, ``periods`` the DBC period of every ID whose counter restarts after a gap."""

    def __init__(
        self,
        rx: FrameValidator,
        dt_s: float,
        watched: Iterable[int],
        periods: Mapping[int, float],
        exempt: Callable[[Frame], bool] | None = None,
    ) -> None:
        self.rx = rx
        self._exempt = exempt
        self.watched = frozenset(watched)
        self._rate_window_s = RATE_WINDOW_PERIODS * dt_s
        self.rate_max = RATE_WINDOW_PERIODS + RATE_SLACK_FRAMES
        self._stamps: dict[int, deque[float]] = {fid: deque(maxlen=self.rate_max + 1) for fid in self.watched}
        self._resync_gap_s = {fid: RESYNC_GAP_PERIODS * p for fid, p in periods.items()}
        self._accepted_ts: dict[int, float] = {}
        self._rejects: dict[int, deque[float]] = {}
        self.rate = self.stale = self.rejected = False
        self.rate_frames = self.rejections = 0  # for the caller's message

    def accepted_ts(self, fid: int) -> float:
        """Receive timestamp of the last frame of ``fid`` the validator accepted (-inf if none)."""
        return self._accepted_ts.get(fid, -math.inf)

    def decode(self, msg: Any, now: float) -> Frame | None:
        fid = msg.arbitration_id
        self.rate = self.stale = self.rejected = False
        ts = msg.timestamp
        stamps = self._stamps.get(fid)
        if stamps is not None and not msg.is_extended_id:
            if stamps and ts < stamps[-1]:
                stamps.clear()  # the bus clock stepped back (an NTP step): restart the window
            stamps.append(ts)
        else:
            stamps = None
        gap = self._resync_gap_s.get(fid)
        if gap is not None and not msg.is_extended_id and ts - self.accepted_ts(fid) > gap:
            self.rx.resync(fid)
        counts = self.rx.counts
        rejected, stale, lost = counts.rejected, counts.stale_counter, counts.lost
        had_reference = fid in self.rx._last_counter  # noqa: SLF001 - the counter reference (no resync)
        f = self.rx.decode(msg)
        if stamps is not None:
            if f is not None and self._exempt is not None and had_reference and counts.lost == lost and self._exempt(f):
                stamps.pop()  # accepted with the counter exactly last + 1, and exempt: not counted
            while stamps and ts - stamps[0] > self._rate_window_s:
                stamps.popleft()
            if len(stamps) > self.rate_max:
                self.rate = True
                self.rate_frames = len(stamps)
        if counts.rejected != rejected:
            times = self._rejects.get(fid)
            if times is None:
                times = self._rejects[fid] = deque(maxlen=BAD_FRAME_REJECTS)
            elif times and now < times[-1]:
                times.clear()  # the clock stepped back: restart this ID's window
            times.append(now)
            while times and now - times[0] > BAD_FRAME_WINDOW_S:
                times.popleft()
            if len(times) >= BAD_FRAME_REJECTS:
                self.rejected = True
                self.rejections = len(times)
            if fid in self.watched and counts.stale_counter != stale:
                self.stale = True  # a well-formed frame with a counter already had
            return None
        if f is not None:
            self._accepted_ts[fid] = ts
        return f


#: Frames sent, per ID, kept to recognise the bus's echo of them (a few periods' worth)
ECHO_DEPTH = 32


class EchoMemory:
    """The frames a node sent on its own IDs, to tell the bus's echo of them (udp_multicast loops a
    sender's frames back even with ``receive_own_messages`` false) from a frame another node sent on
    one of those IDs.  Echoes come back in the order they were sent; a frame that matches none of the
    remembered ones is foreign."""

    def __init__(self, ids: Iterable[int], depth: int = ECHO_DEPTH) -> None:
        self.ids = frozenset(ids)
        self._depth = depth
        self._sent: dict[int, deque[bytes]] = {fid: deque() for fid in self.ids}

    def sent(self, msg: Any) -> None:
        q = self._sent.get(msg.arbitration_id)
        if q is not None and not msg.is_extended_id:
            q.append(bytes(msg.data))
            if len(q) > self._depth:
                q.popleft()

    def is_echo(self, msg: Any) -> bool:
        """Whether ``msg`` (on one of ``ids``) is the echo of a frame sent (consumed once)."""
        q = self._sent[msg.arbitration_id]
        d = bytes(msg.data)
        while q:
            if q.popleft() == d:
                return True
        return False
