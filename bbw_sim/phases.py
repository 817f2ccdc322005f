"""Trial phases: what the subject is doing; logged, shown and sent in VisualCue."""

from __future__ import annotations

import enum


class Phase(enum.IntEnum):
    IDLE = 0
    PRACTICE = 1
    FOLLOWING = 2  # the lead car cruises
    BRAKING = 3  # the lead car has started to brake
    STOPPED = 4  # our car has stopped
    COLLISION = 5
    RATING = 6  # the subject rates the road surface
    BREAK = 7
    END = 8
