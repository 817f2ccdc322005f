"""The subject's display: snapshot hand-over, pygame renderer, 20 Hz display process.

The control loop needs only the pygame-free part, importable from here:
:class:`Snapshot`, :class:`Phase`, :class:`SharedSnapshot`, :func:`visual_angle_rad`
(:mod:`.snapshot`) and :class:`EStopFlag`, :class:`EventChannel`,
:class:`DisplayEvent`, :class:`EventKind`, :data:`RESPONSES` (:mod:`.channels`).
Drawing is in :mod:`.renderer`, keys in :mod:`.keys`, the process in :mod:`.runner`.
"""

import os as _os

_os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

from .channels import RESPONSES, DisplayEvent, EStopFlag, EventChannel, EventKind, Response  # noqa: E402
from .snapshot import Phase, SharedSnapshot, Snapshot, visual_angle_rad  # noqa: E402

__all__ = [
    "Snapshot",
    "Phase",
    "SharedSnapshot",
    "visual_angle_rad",
    "EStopFlag",
    "EventChannel",
    "DisplayEvent",
    "EventKind",
    "Response",
    "RESPONSES",
]
