"""Faults the virtual rig makes on purpose: ``bbw-sim plant --inject KIND[=VALUE]@T[,KIND[=VALUE]@T...]``.

A lab rehearses a new rig's failure handling with these before a subject sits down, and the test
suite measures the simulator's reaction to each from outside (hw/README.md, "Faults on purpose").
``T`` is in seconds from the start of the first trial the plant sees (the VisualCue phase turning to
``following``): for ``bbw-sim trial`` the trial time.  Each fault starts once, at its ``T``, and lasts
for the rest of the run unless its value says how long.

Kinds (what a real rig does when it fails that way; the plant's log keeps the truth beside it):

``torque-stuck``       the drive's torque sticks at what it applies at ``T`` while the rig keeps
                       applying torque (the drive's enable still works: enable=0 or a latch drops it)
``torque-inverted``    the drive applies the negative of the torque the rig's rules allow (a sign error
                       in the drive's set-up); MotorFeedback reports what it applies
``pedal-drop[=N|=D]``  PedalState frames lost on the way: ``N`` frames, or for a duration ``D``
                       (``12ms``, ``0.5s``); without a value, for good
``pedal-delay=N|D``    each PedalState leaves ``N`` periods (or ``D``) after it was made, from ``T`` on
                       (a transport delay: a gap at the onset, then every frame that late)
``stroke-freeze``      the stroke sensor's reading freezes at its value at ``T``
``stroke-jump=Xmm``    the stroke sensor's reading steps by ``X`` mm at ``T`` and stays offset
``force-offset=FN``    the pad force sensor's offset steps by ``F`` newtons at ``T``
``feedback-drop[=N|=D]`` MotorFeedback frames missing: ``N`` frames, or for ``D``; without a value, for good
``estop``              the rig's own E-stop is pressed at ``T`` (and stays pressed): torque off in
                       hardware, PedalState ``estop_pressed``, RigFault ``estop`` latched

Pure: no clock and no bus; :class:`~.plant.VirtualRig` asks it each tick.
"""

from __future__ import annotations

import math
import re
from collections import deque
from dataclasses import dataclass
from typing import Any

from ..errors import UserError

MS_PER_S = 1000.0
M_PER_MM = 1e-3

#: kind -> what its value is: None (no value), "count-or-duration" (optional), "delay" (required),
#: "stroke" (mm, required), "force" (N, required)
KINDS: dict[str, str | None] = {
    "torque-stuck": None,
    "torque-inverted": None,
    "pedal-drop": "count-or-duration",
    "pedal-delay": "delay",
    "stroke-freeze": None,
    "stroke-jump": "stroke",
    "force-offset": "force",
    "feedback-drop": "count-or-duration",
    "estop": None,
}
#: kind -> its bit in the plant log's ``injected`` column (the sum of the active kinds' bits)
BITS = {kind: 1 << i for i, kind in enumerate(KINDS)}

_SPEC = re.compile(r"^(?P<kind>[a-z-]+)(=(?P<value>[^@]+))?@(?P<at>[^@]+)$")
_NUMBER_UNIT = re.compile(r"^(?P<number>[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?)(?P<unit>[a-zA-Z]*)$")
FORMAT = "KIND[=VALUE]@T, T in seconds of trial time, several separated by commas"


@dataclass(frozen=True)
class Injection:
    """One fault: ``kind`` from ``at_s`` on (trial time), for ``frames`` or ``duration_s`` if given."""

    kind: str
    at_s: float
    frames: int | None = None  # pedal-drop, feedback-drop, pedal-delay: a count of periods
    duration_s: float | None = None  # the same kinds: a duration instead
    stroke_m: float | None = None  # stroke-jump
    force_n: float | None = None  # force-offset

    def text(self) -> str:
        value = (
            f"={self.frames}"
            if self.frames is not None
            else f"={self.duration_s * MS_PER_S:g}ms"
            if self.duration_s is not None
            else f"={self.stroke_m / M_PER_MM:g}mm"
            if self.stroke_m is not None
            else f"={self.force_n:g}N"
            if self.force_n is not None
            else ""
        )
        return f"{self.kind}{value}@{self.at_s:g}"


def _bad(spec: str, why: str) -> UserError:
    return UserError(f"'{spec}': {why} (the form is {FORMAT}; kinds: {', '.join(KINDS)})")


def _number(spec: str, text: str, units: dict[str, float], what: str) -> tuple[float, str]:
    m = _NUMBER_UNIT.match(text.strip())
    if m is None or m["unit"] not in units:
        raise _bad(spec, f"'{text}' is not {what}")
    value = float(m["number"]) * units[m["unit"]]
    if not math.isfinite(value):
        raise _bad(spec, f"'{text}' is not finite")
    return value, m["unit"]


def parse_injections(text: str) -> tuple[Injection, ...]:
    """``KIND[=VALUE]@T[,...]`` -> the injections, in the order given; a bad one is one UserError line."""
    out = []
    for spec in (s.strip() for s in text.split(",")):
        m = _SPEC.match(spec)
        if m is None:
            raise _bad(spec, "not KIND[=VALUE]@T")
        kind, value = m["kind"], m["value"]
        if kind not in KINDS:
            raise _bad(spec, f"unknown kind '{kind}'")
        at_s, _ = _number(spec, m["at"], {"": 1.0, "s": 1.0}, "a trial time in seconds")
        if at_s < 0.0:
            raise _bad(spec, "the time must not be negative")
        takes = KINDS[kind]
        if takes is None:
            if value is not None:
                raise _bad(spec, f"'{kind}' takes no value")
            out.append(Injection(kind, at_s))
            continue
        if value is None:
            if takes == "count-or-duration":
                out.append(Injection(kind, at_s))
                continue
            raise _bad(spec, f"'{kind}' needs a value")
        if takes in ("count-or-duration", "delay"):
            amount, unit = _number(
                spec,
                value,
                {"": 1.0, "ms": 1.0 / MS_PER_S, "s": 1.0},
                "a count of frames (8) or a duration (12ms, 0.5s)",
            )
            if amount <= 0.0 or (unit == "" and amount != int(amount)):
                raise _bad(spec, f"'{value}' must be a positive whole count or a positive duration")
            out.append(
                Injection(kind, at_s, frames=int(amount)) if unit == "" else Injection(kind, at_s, duration_s=amount)
            )
        elif takes == "stroke":
            amount, _ = _number(spec, value, {"mm": M_PER_MM}, "a stroke step in mm (20mm)")
            out.append(Injection(kind, at_s, stroke_m=amount))
        else:
            amount, _ = _number(spec, value, {"N": 1.0}, "a force step in N (50N)")
            out.append(Injection(kind, at_s, force_n=amount))
    return tuple(out)


class FaultInjector:
    """Which injected faults act at trial time ``t`` and what they do to one rig tick.

    The rig calls :meth:`torque` with the torque its rules allow, :meth:`sensors` with the true
    stroke and pad force, and :meth:`pedal_state` / :meth:`feedback` with each frame it is about to
    send (they return the frames to send now: none, or one that an earlier tick made)."""

    def __init__(self, injections: tuple[Injection, ...], dt_s: float) -> None:
        self.injections = injections
        self.dt_s = dt_s
        self.t_s: float | None = None  # trial time of the tick, None before the first trial
        self._active = [False] * len(injections)
        self._ticks = [0] * len(injections)  # ticks since each one's onset
        self.onsets: list[tuple[str, float]] = []  # (kind, trial time) of each fault's onset, in order
        self._stuck_nm: float | None = None
        self._frozen_m: float | None = None
        self._delayed: deque[tuple[int, Any, int]] = deque()  # (tick due, PedalState, its counter)
        self._tick = 0

    # ------------------------------------------------------------------ the clock
    def _lasts(self, i: int) -> bool:
        inj = self.injections[i]
        n = self._ticks[i]
        if inj.frames is not None and inj.kind != "pedal-delay":
            return n < inj.frames
        if inj.duration_s is not None and inj.kind != "pedal-delay":
            return n * self.dt_s < inj.duration_s - 1e-12
        return True

    def advance(self, t_s: float | None) -> None:
        """A new rig tick at trial time ``t_s`` (None: no trial has started yet)."""
        self._tick += 1
        self.t_s = t_s
        for i, inj in enumerate(self.injections):
            if self._active[i]:
                self._ticks[i] += 1
            elif t_s is not None and t_s >= inj.at_s - 1e-12 and self._ticks[i] == 0:
                self._active[i] = True
                self.onsets.append((inj.kind, t_s))

    def active(self, kind: str) -> Injection | None:
        for i, inj in enumerate(self.injections):
            if inj.kind == kind and self._active[i] and self._lasts(i):
                return inj
        return None

    @property
    def bits(self) -> int:
        """The active kinds as the plant log's ``injected`` value (:data:`BITS`)."""
        return sum({BITS[inj.kind] for i, inj in enumerate(self.injections) if self._active[i] and self._lasts(i)})

    # ------------------------------------------------------------------ what they do
    @property
    def estop(self) -> bool:
        return self.active("estop") is not None

    def torque(self, allowed_nm: float) -> float:
        """The torque the drive applies when the rig's rules allow ``allowed_nm``."""
        if self.estop:
            return 0.0  # the E-stop cuts the drive in hardware
        if self.active("torque-stuck") is not None:
            if self._stuck_nm is None:
                self._stuck_nm = allowed_nm  # what the drive applies at the onset
            return self._stuck_nm if allowed_nm != 0.0 else 0.0  # its enable still cuts it
        if self.active("torque-inverted") is not None:
            return -allowed_nm
        return allowed_nm

    def sensors(self, stroke_m: float, force_n: float) -> tuple[float, float]:
        """(stroke, pad force) the rig's sensors report for the true ones."""
        if self.active("stroke-freeze") is not None:
            if self._frozen_m is None:
                self._frozen_m = stroke_m
            stroke_m = self._frozen_m
        jump = self.active("stroke-jump")
        if jump is not None:
            stroke_m += jump.stroke_m
        offset = self.active("force-offset")
        if offset is not None:
            force_n += offset.force_n
        return stroke_m, force_n

    def pedal_state(self, msg: Any, counter: int) -> list[tuple[Any, int]]:
        """The PedalStates (frame, counter) to send this tick, given the one this tick made."""
        delay = self.active("pedal-delay")
        out: list[tuple[Any, int]] = []
        if delay is not None:
            periods = delay.frames if delay.frames is not None else int(round(delay.duration_s / self.dt_s))
            self._delayed.append((self._tick + periods, msg, counter))
        else:
            self._delayed.append((self._tick, msg, counter))
        while self._delayed and self._delayed[0][0] <= self._tick:
            _, m, c = self._delayed.popleft()
            out.append((m, c))
        if self.active("pedal-drop") is not None:
            return []  # lost on the way (their counters are used: the receiver sees the gap)
        return out

    def feedback(self, msg: Any) -> list[Any]:
        return [] if self.active("feedback-drop") is not None else [msg]
