"""``bbw-sim replay PATH --can CONFIG``: a real-time trial's raw CAN frames played back onto a bus.

A real-time trial logs every frame it sent and received in ``trial.blf`` (``io/rtlog.py``:
received frames stamped with the bus's (kernel) receive time, sent frames with their send
time, both on the epoch clock, in the order the loop handled them).  This plays them back, in
that order, onto the bus a rig config names (``open_bus``), with their original spacing divided
by ``speed`` -- so that ``candump``, ``cantools monitor`` or any other bus tool can watch a past
trial as it happened.  python-can keeps *which reader* apart from *when to send*: the frames come
from :class:`can.BLFReader` and their timing from :class:`can.MessageSync` (``timestamps=True``:
absolute wake-ups on ``time.perf_counter``, a monotonic clock, so a late frame never delays the
ones after it).  ``MessageSync`` has no speed factor: the timestamps are scaled here; a silence
longer than :data:`MAX_SILENCE_S` (after scaling: a stall, say) is shortened to that
(``MessageSync``'s ``skip``) and reported.

Safety.  A MotorCommand frame commands the pedal motor's torque: replayed onto a bus where a
real rig is powered, it would drive the motor against whoever has a foot on the pedal.  So,
**by default, no frame on the MotorCommand ID is sent** -- neither the simulator's own nor any
foreign frame the loop logged on that ID -- whatever the bus; the ID is the MotorCommand of the
DBC the *target* rig config names (the ID that rig obeys).  Every other frame is sent; none of
them can make a rig apply torque (a rig that sees another node's PedalState or a SimFault latches
torque *off*).  ``with_motor_commands=True`` (the CLI's explicit option) sends the MotorCommand
frames too, and only onto a bus that cannot reach a motor (:func:`bus_is_virtual`: python-can's
``virtual`` interface, ``udp_multicast`` -- which :func:`~bbw_sim.rig.bus.open_bus` allows only in a
loopback-only network namespace -- or a SocketCAN ``vcan`` device); anything else is refused with
one line before the bus is opened.

Replaying onto a bus where a live trial runs makes that trial's simulator (rightly) see a second
sender on its IDs and stop with torque off: replay onto a bus of its own.

A trial without ``trial.blf`` (simulated time logs no frames) is one UserError line naming the file.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import UserError

__all__ = ["CanReplay", "bus_is_virtual", "play", "play_frames", "read_frames", "TRIAL_BLF"]

TRIAL_BLF = "trial.blf"
MOTOR_COMMAND = "MotorCommand"  # the DBC frame that commands the motor's torque
MAX_SILENCE_S = 1.0  # s of wall time: a longer silence between two frames (after --speed) is shortened to this
PROGRESS_PERIOD_S = 5.0  # s of wall time between two progress lines
#: python-can interfaces that never reach hardware (udp_multicast: open_bus allows it only in a
#: network namespace with nothing but loopback)
VIRTUAL_INTERFACES = frozenset({"virtual", "udp_multicast"})
SOCKETCAN_INTERFACE = "socketcan"
VCAN_CHANNEL = re.compile(r"vcan[0-9]*")  # a SocketCAN virtual CAN device's name ...
SYS_CLASS_NET = Path("/sys/class/net")  # ... with no hardware behind it (no 'device' link here)


def bus_is_virtual(bus: Any) -> bool:
    """True if the bus (a BusConfig) cannot reach a motor: python-can's ``virtual`` or ``udp_multicast``
    interface, or SocketCAN on a ``vcan`` device with no hardware behind it."""
    if bus.interface in VIRTUAL_INTERFACES:
        return True
    if bus.interface == SOCKETCAN_INTERFACE and VCAN_CHANNEL.fullmatch(str(bus.channel or "")):
        return not (SYS_CLASS_NET / str(bus.channel) / "device").exists()
    return False


@dataclass
class CanReplay:
    """What :func:`play_frames` did."""

    folder: Path
    target: str  # "rig 'name' (interface ..., channel ...)"
    sent: int = 0
    total: int = 0  # frames in trial.blf
    skipped_motor_commands: int = 0
    motor_command_id: int = 0
    logged_span_s: float = 0.0  # s, first to last frame in trial.blf
    wall_s: float = 0.0
    speed: float = 1.0
    silences_shortened: int = 0
    silence_removed_s: float = 0.0  # s of wall time the shortened silences lost
    notes: list[str] = field(default_factory=list)

    def line(self) -> str:
        text = (
            f"can replay {self.folder}: {self.sent} frames sent on {self.target} in {self.wall_s:.2f} s "
            f"({self.logged_span_s:.2f} s of log at {self.speed:g}x)"
        )
        if self.skipped_motor_commands:
            text += (
                f"; {self.skipped_motor_commands} MotorCommand frames (ID 0x{self.motor_command_id:03X}) "
                f"not sent (they drive the motor)"
            )
        if self.silences_shortened:
            text += (
                f"; {self.silences_shortened} silences over {MAX_SILENCE_S:g} s shortened "
                f"({self.silence_removed_s:.2f} s)"
            )
        return text


def read_frames(path: Path, notes: list[str] | None = None) -> list[Any]:
    """Every frame of a BLF file, in file order (error frames and non-CAN objects left out).

    A file cut by a crash (its last container torn) keeps the frames read before the cut, said in
    ``notes``; a file with no readable frame is one UserError line naming it."""
    import can

    if not path.is_file():
        raise UserError(
            f"{path}: missing; only a real-time trial (--rig) logs its CAN frames (a simulated-time trial has none)"
        )
    frames: list[Any] = []
    objects = 0  # every object read, error frames too (what the header counts)
    header_count = header_bytes = None
    try:
        with can.BLFReader(str(path)) as reader:
            header_count, header_bytes = reader.object_count, reader.file_size
            for msg in reader:
                objects += 1
                if not msg.is_error_frame:
                    frames.append(msg)
    except Exception as exc:  # noqa: BLE001 - BLFParseError, struct.error, zlib.error: a torn or foreign file
        why = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        if not frames:
            raise UserError(f"{path}: not a readable BLF log ({why})") from None
        _note(
            notes,
            f"{path.name}: unreadable after frame {len(frames)} ({why}; cut by a crash?): "
            f"playing the {len(frames)} frames before it",
        )
    else:
        # python-can's reader stops quietly where a file ends: the header, written when the file is
        # closed, says how many frames and bytes there should be (0 frames: never closed, a crash)
        size = path.stat().st_size
        if header_count and objects < header_count:
            _note(
                notes,
                f"{path.name}: {objects} of the {header_count} frames its header counts "
                f"(the file is cut): playing those",
            )
        elif header_count == 0 and frames:
            _note(
                notes,
                f"{path.name}: its header was never written (the trial's writer did not close it: "
                f"a crash?): playing the {len(frames)} frames it holds",
            )
        elif header_bytes and header_bytes != size:
            _note(notes, f"{path.name}: {size} bytes, its header says {header_bytes}")
    if not frames:
        raise UserError(f"{path}: holds no CAN frames")
    return frames


def _note(notes: list[str] | None, text: str) -> None:
    if notes is not None:
        notes.append(text)


def _check_speed(speed: float) -> float:
    try:
        v = float(speed)
    except (TypeError, ValueError):
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        raise UserError(f"--speed {speed!r}: a positive number (1 = real time, 2 = twice as fast)")
    return v


def _scaled(frames: list[Any], speed: float) -> Iterator[Any]:
    """Fresh frames to send (no receive flags or channel of the log), timestamps divided by ``speed``
    about the first frame's."""
    import can

    t0 = frames[0].timestamp
    for m in frames:
        yield can.Message(
            timestamp=t0 + (m.timestamp - t0) / speed,
            arbitration_id=m.arbitration_id,
            is_extended_id=m.is_extended_id,
            is_remote_frame=m.is_remote_frame,
            dlc=m.dlc,
            data=bytes(m.data),
            is_fd=m.is_fd,
            bitrate_switch=m.bitrate_switch,
            error_state_indicator=m.error_state_indicator,
        )


def play_frames(
    folder: Path, cfg: Any, speed: float = 1.0, *, with_motor_commands: bool = False, quiet: bool = False
) -> CanReplay:
    """Play ``folder``/trial.blf onto the bus of ``cfg``'s rig config (``load_config(None, None, rig)``);
    see the module's docstring for the timing and the safety rule.  Progress lines every
    PROGRESS_PERIOD_S and the last line (:meth:`CanReplay.line`) unless ``quiet``."""
    import can

    from .. import console
    from ..rig.bus import open_bus
    from ..rig.protocol import RigProtocol

    folder = Path(folder)
    speed = _check_speed(speed)
    if cfg is None or cfg.rig is None or "rig" not in cfg.files:
        raise UserError("replaying CAN frames needs a rig config naming the bus (--can CONFIG)")
    rig_file = cfg.files["rig"]
    bus_cfg = cfg.rig.bus
    target = f"rig '{cfg.rig.name}' ({rig_file}: interface {bus_cfg.interface}, channel {bus_cfg.channel})"
    if with_motor_commands and not bus_is_virtual(bus_cfg):
        raise UserError(
            f"MotorCommand frames drive a powered rig's motor: they are replayed onto a virtual bus only "
            f"(virtual, udp_multicast, vcan), and {target} is not one; replay without them"
        )
    notes: list[str] = []
    frames = read_frames(folder / TRIAL_BLF, notes)  # before the bus is opened: a bad file sends nothing
    mc_id = RigProtocol.from_dbc(cfg.files["dbc"]).frame_id(MOTOR_COMMAND)
    res = CanReplay(
        folder,
        target,
        total=len(frames),
        motor_command_id=mc_id,
        speed=speed,
        notes=notes,
        logged_span_s=max(0.0, frames[-1].timestamp - frames[0].timestamp),
    )
    if not with_motor_commands:
        kept = [m for m in frames if m.arbitration_id != mc_id or m.is_extended_id]
        res.skipped_motor_commands = len(frames) - len(kept)
        frames = kept
    for note in notes:
        console.warn(note)
    if not frames:
        raise UserError(f"{folder / TRIAL_BLF}: holds no frame but MotorCommand ones (which are not sent)")
    last = frames[0].timestamp
    for m in frames:  # the silences MessageSync will shorten (wall time, after scaling)
        gap = (m.timestamp - last) / speed
        if gap > MAX_SILENCE_S:
            res.silences_shortened += 1
            res.silence_removed_s += gap - MAX_SILENCE_S
        last = max(last, m.timestamp)
    bus = open_bus(cfg.rig, source=rig_file)
    t0 = time.monotonic()
    next_progress = t0 + PROGRESS_PERIOD_S
    log_t0 = frames[0].timestamp
    try:
        for msg in can.MessageSync(_scaled(frames, speed), timestamps=True, skip=MAX_SILENCE_S):
            try:
                bus.send(msg)
            except can.CanError as exc:
                raise UserError(
                    f"cannot send on {target} after {res.sent} frames: {str(exc).strip() or type(exc).__name__}"
                ) from None
            res.sent += 1
            if not quiet and time.monotonic() >= next_progress:
                next_progress += PROGRESS_PERIOD_S
                console.info(
                    f"  can replay: {res.sent}/{len(frames)} frames sent, "
                    f"{(msg.timestamp - log_t0) * speed:.1f} of {res.logged_span_s:.1f} s of log"
                )
    except KeyboardInterrupt:
        console.notice(f"can replay interrupted after {res.sent} of {len(frames)} frames")
        raise
    finally:
        res.wall_s = time.monotonic() - t0
        bus.shutdown()
    if not quiet:
        console.info(res.line())
    return res


def play(folder: Path, cfg: Any, speed: float = 1.0, *, with_motor_commands: bool = False, quiet: bool = False) -> int:
    """:func:`play_frames` for the CLI: 0 once every frame is sent (errors are UserError lines, exit 2)."""
    play_frames(folder, cfg, speed, with_motor_commands=with_motor_commands, quiet=quiet)
    return 0
