"""The independent listener of the safety tests: what was on the bus, judged from outside the simulator.

A plain ``can.Bus`` in a process of its own on the CI bus (no bbw_sim code in it: the rig YAML is read
with yaml, the bus opened with python-can), every frame kept with the bus's kernel receive stamp
(SO_TIMESTAMPNS on SocketCAN and udp_multicast alike) and written as JSON when SIGTERM ends it.  The
frames are decoded here with cantools from the DBC, never with the simulator's codec.

Bounds are frame counts, never durations: a busy machine delays a frame, not the order of frames.
The listener itself may miss a frame when the machine stalls it; every sender's 4-bit counter adds
one per frame, so :meth:`Frames.commands_after` counts the MotorCommands a gap in that counter hides
as commands too, and as enable=1 ones (the worst case), so that a lost frame can only make a bound
harder to meet, never easier.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap
import time
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

from conftest import CI_BUS, DBC_PATH, REPO_ROOT

RECORD_MAX_S = 300.0  # s, the listener's own limit (it is stopped with SIGTERM long before)
STOP_TIMEOUT_S = 60.0  # s, for the listener to write its record after SIGTERM
RCVBUF_BYTES = 16 << 20  # the listener's socket buffer: a listener the machine stalls must not drop frames
COUNTER_MODULO = 16  # every frame's rolling counter (the DBC's 4-bit `counter`)

MOTOR_COMMAND_ID, PEDAL_STATE_ID, MOTOR_FEEDBACK_ID = 0x010, 0x011, 0x012
SIM_FAULT_ID, RIG_FAULT_ID, VISUAL_CUE_ID, RIG_STATUS_ID = 0x020, 0x021, 0x030, 0x040
FAULT_SHUTDOWN = 9  # the DBC's fault code "shutdown" (VAL_ 32 code)

LISTENER = textwrap.dedent("""
    import json, signal, socket, sys, time
    import can, yaml
    b = yaml.safe_load(open(sys.argv[1]))["bus"]
    kw = dict(b.get("extra") or {})
    if b["interface"] != "udp_multicast":
        kw["bitrate"] = b.get("bitrate")
    bus = can.Bus(interface=b["interface"], channel=b["channel"], **kw)
    sock = getattr(getattr(bus, "_multicast", None), "_socket", None) or getattr(bus, "socket", None)
    if sock is not None:  # a big receive buffer: a listener the machine stalls must not lose frames
        try:
            sock.setsockopt(socket.SOL_SOCKET, getattr(socket, "SO_RCVBUFFORCE", 33), int(sys.argv[4]))
        except OSError:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, int(sys.argv[4]))
    end = [time.monotonic() + float(sys.argv[3])]
    signal.signal(signal.SIGTERM, lambda *_: end.__setitem__(0, 0.0))
    print("ready", flush=True)
    seen = []
    while time.monotonic() < end[0]:
        m = bus.recv(0.05)
        if m is not None:
            seen.append([m.timestamp, m.arbitration_id, bytes(m.data).hex()])
    bus.shutdown()
    with open(sys.argv[2], "w") as f:
        json.dump(seen, f)
""")


def on_bus(*cmd: str) -> list[str]:
    """``cmd`` on the CI bus (tools/ci-bus run: inside the bbw-ci namespace where that is the bus)."""
    return [str(CI_BUS), "run", "--", *cmd]


_DB = []


def dbc():
    """The packaged DBC, loaded once with cantools."""
    if not _DB:
        import cantools

        _DB.append(cantools.database.load_file(str(DBC_PATH)))
    return _DB[0]


@dataclass(frozen=True)
class Frame:
    index: int  # position in the record
    t: float  # s, the listener's kernel receive stamp (epoch)
    frame_id: int
    data: bytes

    @cached_property
    def signals(self) -> dict | None:
        """The frame decoded with cantools (scaled, no choice names); None if the DBC refuses it."""
        try:
            return dbc().get_message_by_frame_id(self.frame_id).decode(self.data, decode_choices=False)
        except Exception:  # noqa: BLE001 - a forged or garbage frame
            return None

    def __getitem__(self, name: str):
        s = self.signals
        return None if s is None else s[name]


class Frames(list):
    """The listener's record, in receive order, with a few questions a safety test asks of it."""

    def of(self, frame_id: int, start: int = 0) -> list[Frame]:
        return [f for f in self[start:] if f.frame_id == frame_id]

    def first(self, pred: Callable[[Frame], bool], start: int = 0) -> Frame | None:
        return next((f for f in self[start:] if pred(f)), None)

    def last(self, pred: Callable[[Frame], bool]) -> Frame | None:
        return next((f for f in reversed(self) if pred(f)), None)

    def index_at(self, t: float) -> int:
        """The record position just before the first frame received after epoch time ``t`` (-1: all
        were): ``commands_after(index_at(t))`` are the commands after ``t``, a moment the test took
        itself (a signal sent, a process it stopped).  Everything from the first later stamp on counts
        as after, so a stamp out of order can only add frames to a bound, never hide one."""
        return next((f.index for f in self if f.t > t), len(self)) - 1

    def numbered(
        self, frame_id: int, keep: Callable[[Frame], bool] | None = None, start: int = -1
    ) -> list[tuple[int, Frame]]:
        """(n, frame) for each frame on ``frame_id`` after record position ``start`` (``keep``: of one
        sender): n is its place in that sender's sequence from the first of them recorded, counting
        the frames a gap in the counter says the listener missed, so that frame n lines up with row n
        of a log the sender writes a row to per frame (the plant's plant.csv, one per MotorFeedback).
        Undecodable frames are left out."""
        out: list[tuple[int, Frame]] = []
        n = prev = None
        for f in self.of(frame_id, start + 1):
            if keep is not None and not keep(f):
                continue
            s = f.signals
            if s is None:
                continue
            n = 0 if n is None else n + (s["counter"] - prev - 1) % COUNTER_MODULO + 1
            prev = s["counter"]
            out.append((n, f))
        return out

    def command_stream(
        self, index: int, keep: Callable[[Frame], bool] | None = None
    ) -> list[tuple[Frame | None, bool]]:
        """(frame, enable) of every MotorCommand after record position ``index``, in order: the frames
        recorded, plus ``(None, True)`` for each command a gap in their counter says the listener
        missed.  ``keep`` selects which MotorCommands are the simulator's (default: all of them)."""
        out: list[tuple[Frame | None, bool]] = []
        prev = None
        for f in self.of(MOTOR_COMMAND_ID, index + 1):
            if keep is not None and not keep(f):
                continue
            s = f.signals
            if s is None:
                out.append((f, True))  # undecodable on the simulator's ID: count it as the worst case
                continue
            if prev is not None:
                missed = (s["counter"] - prev - 1) % COUNTER_MODULO
                out.extend([(None, True)] * missed)
            prev = s["counter"]
            out.append((f, bool(s["enable"])))
        return out

    def commands_after(self, index: int, keep: Callable[[Frame], bool] | None = None) -> list[bool]:
        """The enable bit of every MotorCommand after record position ``index``, in order: frames
        recorded, plus one ``True`` for each command a gap in their counter says the listener missed.
        ``keep`` selects which MotorCommands are the simulator's (default: all of them)."""
        return [e for _, e in self.command_stream(index, keep)]

    def enabled_until_off(self, index: int, keep: Callable[[Frame], bool] | None = None) -> tuple[int, int]:
        """(commands after ``index`` up to and including the last one with enable=1, commands after it):
        the first number is the reaction in frames; after those, every command is enable=0."""
        en = self.commands_after(index, keep)
        last_on = max((i for i, e in enumerate(en) if e), default=-1)
        return last_on + 1, len(en) - last_on - 1

    def commands_before(self, index: int, keep: Callable[[Frame], bool] | None = None) -> list[bool]:
        """:meth:`commands_after` of the record up to and including position ``index``."""
        return Frames(self[: index + 1]).commands_after(-1, keep)

    def stop_after(self, index: int, keep: Callable[[Frame], bool] | None = None) -> Stop:
        """How the simulator's MotorCommands after record position ``index`` went to enable=0 (:class:`Stop`)."""
        stream = self.command_stream(index, keep)
        first_off = next((i for i, (_, e) in enumerate(stream) if not e), None)
        last_on = max((i for i, (_, e) in enumerate(stream) if e), default=-1)
        # after the last enable=1 every command was recorded (a missed one counts as enable=1)
        disable = stream[last_on + 1][0] if last_on + 1 < len(stream) else None
        return Stop(
            commands=len(stream),
            until_off=last_on + 1,
            before_first_off=len(stream) if first_off is None else first_off,
            on_after_first_off=0 if first_off is None else sum(e for _, e in stream[first_off + 1 :]),
            last_on=stream[last_on][0] if last_on >= 0 else None,
            disable=disable,
            last_command=stream[-1][0] if stream else None,
            shutdown=self.first(is_shutdown, index + 1),
        )

    def off_runs(self, keep: Callable[[Frame], bool] | None = None) -> list[list[Frame]]:
        """The runs of consecutive disable frames (enable=0, torque 0) with an enable=1 MotorCommand
        before and after each (a command the listener missed counts as enable=1 and ends a run)."""
        runs: list[list[Frame]] = []
        cur: list[Frame] | None = None  # None until the first enable=1 command
        for f, e in self.command_stream(-1, keep):
            if f is not None and not e and f["torque_nm"] == 0.0:
                if cur is not None:
                    cur.append(f)
                continue
            if not e:  # enable=0 with torque: no disable frame, and not enable=1 either
                cur = None if cur is None else []
                continue
            if cur:
                runs.append(cur)
            cur = []
        return runs

    def sent_by(self, sent: Iterable[tuple[int, bytes]]) -> frozenset[int]:
        """The record positions of the frames a sender says it sent (``sent``: its own list of (ID,
        payload)), matched in receive order, each sent frame to at most one recorded frame."""
        left = Counter((int(i), bytes(d)) for i, d in sent)
        out = set()
        for f in self:
            key = (f.frame_id, f.data)
            if left[key] > 0:
                left[key] -= 1
                out.add(f.index)
        return frozenset(out)


def is_shutdown(f: Frame) -> bool:
    """A SimFault frame with code shutdown, active: the simulator's goodbye after its disable frames."""
    return f.frame_id == SIM_FAULT_ID and f["code"] == FAULT_SHUTDOWN and f["active"] == 1


@dataclass(frozen=True)
class Stop:
    """The simulator's MotorCommands after a moment, as counts (:meth:`Frames.stop_after`)."""

    commands: int  # MotorCommands after the moment (missed ones included)
    until_off: int  # ... up to and including the last enable=1 one: the reaction in frames
    before_first_off: int  # ... before the first enable=0 one (all of them if there is none)
    on_after_first_off: int  # enable=1 ones after the first enable=0 one
    last_on: Frame | None  # the last enable=1 one (None: none, or missed)
    disable: Frame | None  # the enable=0 one right after the last enable=1 one (None: none came)
    last_command: Frame | None  # the last one recorded (None if missed or none)
    shutdown: Frame | None  # the first SimFault shutdown after the moment

    @property
    def shutdown_follows(self) -> bool:
        """SimFault shutdown came, after the disable frame that ended the enable=1 commands."""
        return self.disable is not None and self.shutdown is not None and self.shutdown.index > self.disable.index

    def __str__(self) -> str:
        last = self.last_command.signals if self.last_command is not None else None
        shut = f"record #{self.shutdown.index}" if self.shutdown else "none"
        off = f"record #{self.disable.index}" if self.disable else "none"
        return (
            f"{self.commands} MotorCommands after it, the last enable=1 one #{self.until_off} of them, "
            f"{self.before_first_off} before the first enable=0 one, {self.on_after_first_off} enable=1 after "
            f"that; disable frame {off}, SimFault shutdown {shut}; the last {last}"
        )


#: enable=1 MotorCommands after a stop signal has been sent (its moment taken once kill() returned):
#: the simulator's handler only sets a flag, which its scheduler reads before every tick, so the
#: command of the tick running when the signal came may still leave with enable=1, no later one
SIGNAL_REACTION_FRAMES = 1


def send_signal(proc: subprocess.Popen, sig: int) -> tuple[float, float]:
    """Send ``sig`` to ``proc``; returns (epoch time just before the kill(), just after it).  Between the
    two the test may be descheduled on a loaded machine, and the simulator may meanwhile have reacted
    and even finished: its reaction is looked for after the first, counted after the second."""
    before = time.time()
    proc.send_signal(sig)
    return before, time.time()


def assert_stopped_by_signal(frames: Frames, sent: tuple[float, float], where: str) -> Stop:
    """A stop signal sent between ``sent`` = (before, after) (:func:`send_signal`): after ``before`` the
    disable frame, never enable=1 after it, SimFault shutdown after it, the last MotorCommand a disable
    frame; after ``after`` at most SIGNAL_REACTION_FRAMES enable=1 commands before the disable frame.
    Returns the :class:`Stop` of the commands after ``before``."""
    before, after = sent
    stop = frames.stop_after(frames.index_at(before))
    assert stop.before_first_off < stop.commands, f"{where}: no disable frame after the signal: {stop}"
    assert stop.on_after_first_off == 0, f"{where}: enable=1 after the first disable frame after the signal: {stop}"
    reaction = frames.stop_after(frames.index_at(after))
    assert reaction.before_first_off <= SIGNAL_REACTION_FRAMES, (
        f"{where}: more than {SIGNAL_REACTION_FRAMES} enable=1 MotorCommands after the signal: {reaction}"
    )
    assert stop.shutdown_follows, f"{where}: no SimFault shutdown after the disable frame: {stop}"
    last = stop.last_command
    assert last is not None and last["enable"] == 0 and last["torque_nm"] == 0.0, (
        f"{where}: the last MotorCommand is no disable frame: {stop}"
    )
    return stop


class Listener:
    """The independent listener in its own process on the bus; :meth:`stop` returns its record."""

    def __init__(self, rig: Path, out: Path, max_s: float = RECORD_MAX_S) -> None:
        self.out = out
        self.proc = subprocess.Popen(
            on_bus(sys.executable, "-c", LISTENER, str(rig), str(out), str(max_s), str(RCVBUF_BYTES)),
            cwd=REPO_ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        line = self.proc.stdout.readline().strip()
        if line != "ready":
            self.proc.kill()
            raise AssertionError(f"the listener did not start: {line!r} {self.proc.communicate()[1]}")

    def stop(self) -> Frames:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            _, err = self.proc.communicate(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            _, err = self.proc.communicate()
        assert self.out.exists(), f"the listener wrote nothing: {err}"
        return Frames(
            Frame(i, t, fid, bytes.fromhex(d)) for i, (t, fid, d) in enumerate(json.loads(self.out.read_text()))
        )

    def __enter__(self) -> Listener:
        return self

    def __exit__(self, *exc) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate()


def iter_decoded(frames: Frames, frame_id: int) -> Iterator[tuple[Frame, dict]]:
    for f in frames.of(frame_id):
        s = f.signals
        if s is not None:
            yield f, s
