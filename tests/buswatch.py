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
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Callable, Iterator

from conftest import CI_BUS, DBC_PATH, REPO_ROOT

RECORD_MAX_S = 300.0  # s, the listener's own limit (it is stopped with SIGTERM long before)
STOP_TIMEOUT_S = 60.0  # s, for the listener to write its record after SIGTERM
RCVBUF_BYTES = 16 << 20  # the listener's socket buffer: a listener the machine stalls must not drop frames
COUNTER_MODULO = 16  # every frame's rolling counter (the DBC's 4-bit `counter`)

MOTOR_COMMAND_ID, PEDAL_STATE_ID, MOTOR_FEEDBACK_ID = 0x010, 0x011, 0x012
SIM_FAULT_ID, RIG_FAULT_ID, VISUAL_CUE_ID, RIG_STATUS_ID = 0x020, 0x021, 0x030, 0x040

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

    def commands_after(self, index: int, keep: Callable[[Frame], bool] | None = None) -> list[bool]:
        """The enable bit of every MotorCommand after record position ``index``, in order: frames
        recorded, plus one ``True`` for each command a gap in their counter says the listener missed.
        ``keep`` selects which MotorCommands are the simulator's (default: all of them)."""
        out: list[bool] = []
        prev = None
        for f in self.of(MOTOR_COMMAND_ID, index + 1):
            if keep is not None and not keep(f):
                continue
            s = f.signals
            if s is None:
                out.append(True)  # undecodable on the simulator's ID: count it as the worst case
                continue
            if prev is not None:
                missed = (s["counter"] - prev - 1) % COUNTER_MODULO
                out.extend([True] * missed)
            prev = s["counter"]
            out.append(bool(s["enable"]))
        return out

    def enabled_until_off(self, index: int, keep: Callable[[Frame], bool] | None = None) -> tuple[int, int]:
        """(commands after ``index`` up to and including the last one with enable=1, commands after it):
        the first number is the reaction in frames; after those, every command is enable=0."""
        en = self.commands_after(index, keep)
        last_on = max((i for i, e in enumerate(en) if e), default=-1)
        return last_on + 1, len(en) - last_on - 1


class Listener:
    """The independent listener in its own process on the bus; :meth:`stop` returns its record."""

    def __init__(self, rig: Path, out: Path, max_s: float = RECORD_MAX_S) -> None:
        self.out = out
        self.proc = subprocess.Popen(on_bus(sys.executable, "-c", LISTENER, str(rig), str(out), str(max_s),
                                            str(RCVBUF_BYTES)),
                                     cwd=REPO_ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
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
        return Frames(Frame(i, t, fid, bytes.fromhex(d)) for i, (t, fid, d) in enumerate(json.loads(self.out.read_text())))

    def __enter__(self) -> "Listener":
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
