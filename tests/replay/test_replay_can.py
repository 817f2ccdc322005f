"""``bbw-sim replay --can``: a real-time trial's raw frames played back onto the CI bus.

A short real-time trial against the virtual plant gives a real ``trial.blf``; it is played onto the
test bus of tools/ci-bus (vcan0 where the kernel has it, else udp_multicast in the bbw-ci namespace)
while an independent listener -- another process with its own bus -- records what arrives.  The
frames must be the BLF's (ids, data, order; MotorCommand left out unless asked for) and their
spacing kept: a lower bound only (a busy machine is slow, never fast).  Under CI=true the tests that
need the bus never skip.  Every assertion message names the bus used.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import CI_BUS, CONFIG_DIR, DBC_PATH, REPO_ROOT

from bbw_sim.config import BusConfig, load_config
from bbw_sim.errors import UserError
from bbw_sim.replay import can as replay_can
from bbw_sim.replay.can import TRIAL_BLF, bus_is_virtual, play, play_frames, read_frames
from bbw_sim.rig.protocol import RigProtocol

PROTO = RigProtocol.from_dbc(DBC_PATH)
MOTOR_COMMAND_ID = PROTO.frame_id("MotorCommand")
VISUAL_CUE_ID = PROTO.frame_id("VisualCue")
TRIAL_TIMEOUT_S = 120.0  # s, for the real-time trial (about 12 s of trial, plus start-up)
PLAY_TIMEOUT_S = 120.0  # s, for one playback (6 s at 2x, plus start-up)
READY_TIMEOUT_S = 30.0  # s, for the listener to open its bus
LISTEN_IDLE_S = 3.0  # s without a frame (after the first) that ends the listener
SPEED = 2.0  # -, the playback speed of the default-mode test
SPEED_ALL = 3.0  # -, the playback speed of the with-motor-commands test
#: s, how much earlier than its (scaled) log time a frame may arrive: MessageSync does not sleep a
#: wait under 0.1 ms, and the listener's kernel receive stamps (epoch clock) and the player's
#: perf_counter may drift apart by up to NTP's slew limit, 500 ppm, over the playback
EARLY_MARGIN_S = 0.005
LISTEN_RCVBUF_BYTES = 16 << 20  # the listener's socket buffer: a stalled listener must not drop frames

LISTENER = textwrap.dedent("""\
    import json, socket, sys, time
    from bbw_sim.config import load_config
    from bbw_sim.rig.bus import open_bus
    rig, out = sys.argv[1], sys.argv[2]
    idle_s, timeout_s, rcvbuf = float(sys.argv[3]), float(sys.argv[4]), int(sys.argv[5])
    bus = open_bus(load_config(None, None, rig).rig, source=rig)
    SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)  # Linux's option number (asm-generic/socket.h)
    # a big receive buffer: a listener the machine stalls for a moment must not lose frames
    sock = getattr(getattr(bus, "_multicast", None), "_socket", None) or getattr(bus, "socket", None)
    if sock is not None:
        try:
            sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, rcvbuf)
        except OSError:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    print("READY", flush=True)
    got, last, end = [], None, time.monotonic() + timeout_s
    while time.monotonic() < end:
        m = bus.recv(0.1)
        if m is None:
            if last is not None and time.monotonic() - last > idle_s:
                break
            continue
        last = time.monotonic()
        got.append([m.timestamp, m.arbitration_id, bytes(m.data).hex()])
    bus.shutdown()
    with open(out, "w") as f:
        json.dump(got, f)
    print("DONE", len(got), flush=True)
""")

PLAYER = textwrap.dedent("""\
    import json, sys
    from pathlib import Path
    from bbw_sim.config import load_config
    from bbw_sim.replay.can import play_frames
    folder, rig, speed, with_mc = Path(sys.argv[1]), sys.argv[2], float(sys.argv[3]), sys.argv[4] == "1"
    r = play_frames(folder, load_config(None, None, rig), speed, with_motor_commands=with_mc)
    print("RESULT " + json.dumps({"sent": r.sent, "total": r.total, "skipped": r.skipped_motor_commands,
                                  "wall_s": r.wall_s}), flush=True)
""")


def on_bus(*cmd: str) -> list[str]:
    return [str(CI_BUS), "run", "--", *cmd]


@pytest.fixture(scope="module")
def live_trial(bus, tmp_path_factory):
    """(bus description, rig config, folder) of one real-time trial against the virtual plant."""
    which, rig = bus
    out = tmp_path_factory.mktemp("live") / "trial"
    p = subprocess.run(
        on_bus(
            sys.executable,
            "-m",
            "bbw_sim.cli",
            "trial",
            "--model",
            "2",
            "--situation",
            "emergency-dry",
            "--seed",
            "1",
            "--rig",
            str(rig),
            "--with-plant",
            "--out",
            str(out),
            "--quiet",
            "--display",
            "off",
        ),
        capture_output=True,
        text=True,
        timeout=TRIAL_TIMEOUT_S,
        cwd=REPO_ROOT,
    )
    assert p.returncode == 0, f"[{which}] the real-time trial failed: {p.stderr}"
    assert (out / TRIAL_BLF).stat().st_size > 0, f"[{which}]"
    return which, rig, out


def _play_and_listen(which: str, rig: Path, folder: Path, tmp: Path, speed: float, with_mc: bool):
    """Play ``folder``'s BLF in one process while another records the bus: (received, player's result)."""
    listener_py, player_py, got = tmp / "listen.py", tmp / "play.py", tmp / "got.json"
    listener_py.write_text(LISTENER)
    player_py.write_text(PLAYER)
    listener = subprocess.Popen(
        on_bus(
            sys.executable,
            str(listener_py),
            str(rig),
            str(got),
            str(LISTEN_IDLE_S),
            str(PLAY_TIMEOUT_S),
            str(LISTEN_RCVBUF_BYTES),
        ),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=REPO_ROOT,
    )
    try:
        end = time.monotonic() + READY_TIMEOUT_S
        line = ""
        while time.monotonic() < end and "READY" not in line:
            line = listener.stdout.readline()
            if not line and listener.poll() is not None:
                break
        assert "READY" in line, f"[{which}] the listener did not start: {listener.stderr.read()}"
        p = subprocess.run(
            on_bus(sys.executable, str(player_py), str(folder), str(rig), str(speed), "1" if with_mc else "0"),
            capture_output=True,
            text=True,
            timeout=PLAY_TIMEOUT_S,
            cwd=REPO_ROOT,
        )
        assert p.returncode == 0, f"[{which}] the player failed: {p.stderr}"
        result = json.loads(next(ln for ln in p.stdout.splitlines() if ln.startswith("RESULT "))[len("RESULT ") :])
        out, err = listener.communicate(timeout=PLAY_TIMEOUT_S)
        assert listener.returncode == 0, f"[{which}] the listener failed: {err}"
    finally:
        if listener.poll() is None:
            listener.kill()
            listener.communicate()
    return json.loads(got.read_text()), result, p.stdout


def _check_played(which: str, logged: list, received: list, speed: float) -> None:
    want = [(m.arbitration_id, bytes(m.data).hex()) for m in logged]
    have = [(fid, data) for _, fid, data in received]
    assert len(have) == len(want), f"[{which}] {len(have)} frames received, the BLF has {len(want)} to send"
    first_bad = next((i for i, (a, b) in enumerate(zip(want, have)) if a != b), None)
    assert first_bad is None, f"[{which}] frame {first_bad}: received {have[first_bad]}, the BLF has {want[first_bad]}"
    t_log = np.array([m.timestamp for m in logged]) - logged[0].timestamp
    t_rx = np.array([t for t, _, _ in received]) - received[0][0]
    # never early: each frame at or after its own (scaled) log time, counted from the first frame
    early = t_log / speed - t_rx
    i = int(np.argmax(early))
    assert early[i] <= EARLY_MARGIN_S, (
        f"[{which}] frame {i} arrived {early[i] * 1e3:.2f} ms before its time "
        f"({t_log[i]:.4f} s of log at {speed}x, received after {t_rx[i]:.4f} s)"
    )
    span_log, span_rx = t_log.max(), t_rx[-1]
    assert span_rx >= span_log / speed - EARLY_MARGIN_S, (
        f"[{which}] played in {span_rx:.3f} s, the log spans {span_log:.3f} s: at {speed}x "
        f"at least {span_log / speed:.3f} s"
    )
    print(
        f"\n[{which}] {len(have)} frames in {span_rx:.2f} s (log {span_log:.2f} s at {speed}x: "
        f"{span_log / speed:.2f} s)"
    )


def test_the_frames_arrive_in_order_with_their_spacing_and_no_motor_command(live_trial, tmp_path):
    which, rig, folder = live_trial
    frames = read_frames(folder / TRIAL_BLF)
    kept = [m for m in frames if m.arbitration_id != MOTOR_COMMAND_ID]
    assert len(kept) < len(frames), f"[{which}] the trial logged no MotorCommand: nothing tests the skipping"
    received, result, stdout = _play_and_listen(which, rig, folder, tmp_path, SPEED, with_mc=False)
    assert result == {
        "sent": len(kept),
        "total": len(frames),
        "skipped": len(frames) - len(kept),
        "wall_s": result["wall_s"],
    }, f"[{which}] {result}"
    assert all(fid != MOTOR_COMMAND_ID for _, fid, _ in received), f"[{which}] a MotorCommand frame was sent"
    _check_played(which, kept, received, SPEED)
    assert f"{len(frames) - len(kept)} MotorCommand frames (ID 0x{MOTOR_COMMAND_ID:03X}) not sent" in stdout


def test_with_motor_commands_every_frame_is_sent_on_a_virtual_bus(live_trial, tmp_path):
    which, rig, folder = live_trial
    frames = read_frames(folder / TRIAL_BLF)
    received, result, _ = _play_and_listen(which, rig, folder, tmp_path, SPEED_ALL, with_mc=True)
    assert result["sent"] == len(frames) and result["skipped"] == 0, f"[{which}] {result}"
    _check_played(which, frames, received, SPEED_ALL)


def test_the_live_replay_shows_what_the_visual_cue_carried(live_trial):
    """The live loop publishes the display's snapshot after the tick, with the VisualCue frame of that
    tick: the replay's frames (row k + 1 of a real-time log) must be the cues the loop sent, to the
    DBC's resolution, and the same rows without that shift (row k) must not be."""
    from bbw_sim.io.triallog import read_rows
    from bbw_sim.replay.view import load_frames

    which, _, folder = live_trial
    frames = load_frames(folder)
    cues = [
        PROTO.db.decode_message(VISUAL_CUE_ID, bytes(m.data), decode_choices=False)
        for m in read_frames(folder / TRIAL_BLF)
        if m.arbitration_id == VISUAL_CUE_ID and not m.is_rx
    ]
    n = len(frames.snapshots)
    rows = read_rows(folder / "trial.csv")
    assert n == -(-len(rows["t_s"]) // frames.every), f"[{which}] one frame per display tick"
    assert len(cues) >= n and all(c["phase"] == 0 and c["speed_m_s"] == 0 for c in cues[:-n]), (
        f"[{which}] {len(cues)} VisualCue frames, {n} display ticks (the ones before the trial are idle)"
    )
    cues = cues[-n:]
    if frames.rows[-1] == (n - 1) * frames.every:
        cues, snaps = cues[:-1], frames.snapshots[:-1]  # the trial's last tick was a display tick: no row k + 1
    else:
        snaps = frames.snapshots
    sig = PROTO.db.get_message_by_frame_id(VISUAL_CUE_ID).get_signal_by_name
    half_angle, half_speed = sig("visual_angle_rad").scale / 2, sig("speed_m_s").scale / 2
    cue_angle = np.array([c["visual_angle_rad"] for c in cues])
    cue_speed = np.array([c["speed_m_s"] for c in cues])
    angle = np.array([s.lead_visual_angle_rad for s in snaps])
    speed = np.array([s.speed_m_s for s in snaps])
    tol = 1e-9
    assert np.abs(angle - cue_angle).max() <= half_angle + tol, f"[{which}] {np.abs(angle - cue_angle).max()}"
    assert np.abs(speed - cue_speed).max() <= half_speed + tol, f"[{which}] {np.abs(speed - cue_speed).max()}"
    assert [int(s.phase) for s in snaps] == [int(c["phase"]) for c in cues], f"[{which}]"
    unshifted = rows["visual_angle_rad"][np.arange(len(snaps)) * frames.every]
    assert np.abs(unshifted - cue_angle).max() > half_angle, f"[{which}] the test cannot tell row k from k + 1"


# --------------------------------------------------------------------------- no bus needed
def test_motor_commands_are_refused_onto_a_bus_that_can_reach_a_motor(tmp_path):
    cfg = load_config(None, None, CONFIG_DIR / "rig.yaml")  # socketcan can0: a real rig
    with pytest.raises(UserError, match="virtual bus only") as e:
        play(tmp_path, cfg, 1.0, with_motor_commands=True)  # refused before the folder is even read
    assert "\n" not in str(e.value) and "can0" in str(e.value)


@pytest.mark.parametrize(
    "interface, channel, virtual",
    [
        ("virtual", "x", True),
        ("udp_multicast", "239.74.163.2", True),
        ("socketcan", "can0", False),
        ("pcan", "PCAN_USBBUS1", False),
        ("kvaser", "0", False),
        ("socketcan", "vcan9", True),
        ("socketcan", "vcanny", False),
    ],
)
def test_which_buses_count_as_virtual(interface, channel, virtual, tmp_path, monkeypatch):
    monkeypatch.setattr(replay_can, "SYS_CLASS_NET", tmp_path)  # no /sys entry: a vcan has no device link
    bus = BusConfig(interface=interface, channel=channel)
    assert bus_is_virtual(bus) is virtual


def test_a_vcan_name_on_real_hardware_is_not_virtual(tmp_path, monkeypatch):
    (tmp_path / "vcan0" / "device").mkdir(parents=True)  # a USB adapter renamed vcan0
    monkeypatch.setattr(replay_can, "SYS_CLASS_NET", tmp_path)
    assert not bus_is_virtual(BusConfig(interface="socketcan", channel="vcan0"))


def test_a_trial_without_trial_blf_is_one_line_naming_the_file(tmp_path):
    from bbw_sim.timebase.simulated import run_logged_trial
    from bbw_sim.trial import TrialSpec

    cfg = load_config()
    run_logged_trial(cfg, TrialSpec(2, "gentle-dry", 0), tmp_path / "sim")
    rig_cfg = load_config(None, None, CONFIG_DIR / "rig-ci.yaml")
    with pytest.raises(UserError) as e:
        play(tmp_path / "sim", rig_cfg, 1.0)
    msg = str(e.value)
    assert str(tmp_path / "sim" / TRIAL_BLF) in msg and "simulated-time" in msg and "\n" not in msg


def test_a_torn_blf_plays_what_was_written_and_says_so(live_trial, tmp_path):
    which, _, folder = live_trial
    whole = read_frames(folder / TRIAL_BLF)
    torn = tmp_path / TRIAL_BLF
    data = (folder / TRIAL_BLF).read_bytes()
    torn.write_bytes(data[: len(data) // 2])
    notes: list[str] = []
    part = read_frames(torn, notes)
    assert 0 < len(part) < len(whole), f"[{which}]"
    assert [(m.arbitration_id, bytes(m.data)) for m in part] == [
        (m.arbitration_id, bytes(m.data)) for m in whole[: len(part)]
    ], f"[{which}]"
    assert len(notes) == 1 and "trial.blf" in notes[0], notes


def test_a_file_that_is_not_blf_is_one_line(tmp_path):
    bad = tmp_path / TRIAL_BLF
    bad.write_bytes(b"not a binary logging file at all" * 10)
    with pytest.raises(UserError, match="not a readable BLF log") as e:
        read_frames(bad)
    assert str(bad) in str(e.value)


@pytest.mark.parametrize("speed", [0.0, -1.0, float("nan"), float("inf")])
def test_a_bad_speed_is_refused(speed, tmp_path):
    with pytest.raises(UserError, match="--speed"):
        play_frames(tmp_path, load_config(None, None, CONFIG_DIR / "rig-ci.yaml"), speed)


def test_a_config_without_a_rig_is_refused(tmp_path):
    with pytest.raises(UserError, match="--can CONFIG"):
        play(tmp_path, load_config(), 1.0)
